"""Render a report context (:func:`sysdiag.report.collect.collect_run`) into one HTML page.

The page is self-contained: CSS and the plotting script are inlined, figure specs are embedded
as JSON, PNGs as data URLs; it loads nothing from anywhere.
"""

from __future__ import annotations

import json
import math
from importlib import resources

#: Significant digits of a number in the tables unless a column asks for others.
DIGITS = 4
#: Significant digits of the physical parameters (value, interval, truth).
PARAM_DIGITS = 5


def num(x, digits: int = DIGITS, unit: str = "") -> str:
    """A number as the tables print it: ``digits`` significant digits, thousands separators
    for large values, an en dash for a missing one, ``unit`` after a thin space.

    Examples
    --------
    >>> num(5997.66113473, 5, "N/m"), num(27487.94), num(0.0228433884047), num(None)
    ('5997.7 N/m', '27,488', '0.02284', '–')
    """
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, list):
        return ", ".join(num(v, digits) for v in x) + (f" {unit}" if unit else "")
    if isinstance(x, str):
        return x
    if isinstance(x, int):
        text = f"{x:,}"
    elif abs(x) >= 10**digits:
        text = f"{x:,.0f}"
    else:
        text = f"{x:.{digits}g}"
        if "e" in text:
            mantissa, exp = text.split("e")
            text = f"{mantissa}e{int(exp)}"
    return f"{text} {unit}" if unit else text


def _spec_json(spec: dict) -> str:
    from markupsafe import Markup

    # "</" would end the script element early; JSON allows the escaped form.
    return Markup(json.dumps(spec, separators=(",", ":"), allow_nan=False).replace("</", "<\\/"))


def render_report(ctx: dict) -> str:
    """The HTML page of a report context.

    Parameters
    ----------
    ctx : dict
        From :func:`sysdiag.report.collect.collect_run`.

    Returns
    -------
    str
        The complete page.
    """
    import jinja2
    from markupsafe import Markup

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("sysdiag.report", "templates"),
        autoescape=jinja2.select_autoescape(["html", "j2"]),
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["num"] = num
    env.filters["spec_json"] = _spec_json
    env.globals["PARAM_DIGITS"] = PARAM_DIGITS
    script = resources.files("sysdiag.report").joinpath("templates/plot.js").read_text("utf-8")
    template = env.get_template("report.html.j2")
    return template.render(**ctx, script=Markup(script))
