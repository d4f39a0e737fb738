"""How the tables print numbers: one formatter for every command."""

from __future__ import annotations

import math
import numbers

#: The cell text of a value that is not there (None, NaN).
MISSING = "-"


def number(x, spec: str = ".4g") -> str:
    """A table cell for a number, a flag or a list of numbers.

    Parameters
    ----------
    x : float, int, bool, list, tuple or None
        The value. None and NaN print as :data:`MISSING`, a bool as ``yes``/``no``, an integer
        (a count) in full with thousands separators (``20,000,000``), a list or tuple as its
        items joined by ``", "``; anything that is not a number prints as ``str(x)``.
    spec : str
        Format specification of a number (``".4g"``: four significant digits).

    Returns
    -------
    str
        The text of the cell.

    Examples
    --------
    >>> number(0.123456), number(None), number(float("nan")), number([1.0, 2.5], ".2f")
    ('0.1235', '-', '-', '1.00, 2.50')
    >>> number(20_000_000), number(2e7)
    ('20,000,000', '2e+07')
    """
    if x is None:
        return MISSING
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, list | tuple):
        return ", ".join(number(v, spec) for v in x)
    if isinstance(x, numbers.Integral):
        return count(x)
    try:
        value = float(x)
    except (TypeError, ValueError):
        return str(x)
    return MISSING if math.isnan(value) else format(value, spec)


def count(n) -> str:
    """A count in full with thousands separators: ``20,000,000``."""
    return f"{int(n):,}"


def duration(seconds: float) -> str:
    """A duration in seconds, in full up to a million seconds: ``40,000``, ``0.25``."""
    value = float(seconds)
    if value.is_integer() and abs(value) < 1e6:
        return count(value)
    return format(value, ".6g")
