"""Figure specs for the report's line plots: the series as short JSON lists, drawn as SVG in the
page by the inline script (``templates/plot.js``), which zooms and switches dB/linear.

Only thinning (every k-th sample) and rounding to :data:`DIGITS` significant digits happen
here, to keep the page small; every value drawn comes from an artifact.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

#: Significant digits kept of a plotted value (the plot resolves ~1 part in 1000).
DIGITS = 5
#: Most points drawn per time series (thinned by a stride above this).
MAX_TIME_POINTS = 2000
#: Most points drawn per frequency series.
MAX_FREQ_POINTS = 3000

#: Colours of the series, in order (model, data, third ...).
PALETTE = ("#1f5fbf", "#d9730d", "#2b9348", "#7b2cbf", "#6c757d", "#c9184a")
BAND_COLOR = "#1f5fbf"
LIMIT_COLOR = "#c1121f"


def rounded(values) -> list:
    """``values`` as a JSON-ready list rounded to :data:`DIGITS` digits, ``None`` for NaN/inf."""
    a = np.asarray(values, dtype=float).ravel()
    out = []
    for v in a.tolist():
        if not math.isfinite(v):
            out.append(None)
        elif v == 0.0:
            out.append(0.0)
        else:
            out.append(float(f"{v:.{DIGITS}g}"))
    return out


def stride(n: int, max_points: int) -> int:
    """Step that keeps at most ``max_points`` of ``n`` samples."""
    return max(1, -(-n // max_points))


def series(
    name: str, x, y, *, color: str | None = None, kind: str = "line", y2=None, dash: bool = False
) -> dict:
    """One series of a figure.

    Parameters
    ----------
    name : str
        Legend text (empty: not in the legend).
    x, y : array_like
        Abscissae and values (same length).
    color : str, optional
        CSS colour.
    kind : {"line", "band", "stem"}
        A line; a filled band between ``y`` and ``y2``; vertical stems from zero.
    y2 : array_like, optional
        Upper limits of a band.
    dash : bool
        Dashed line.
    """
    s = {"name": name, "kind": kind, "x": rounded(x), "y": rounded(y), "dash": dash}
    s["color"] = color or PALETTE[0]
    if y2 is not None:
        s["y2"] = rounded(y2)
    return s


def figure(
    fid: str,
    title: str,
    xlabel: str,
    ylabel: str,
    items: Sequence[dict],
    *,
    xlog: bool = False,
    magnitude: bool = False,
    ylabel_linear: str = "",
    group: str | None = None,
    hlines: Sequence[dict] = (),
    vlines: Sequence[dict] = (),
    height: int = 240,
    ylim: Sequence[float] | None = None,
) -> dict:
    """A figure spec for the page's script.

    Parameters
    ----------
    fid : str
        Unique id in the page.
    title, xlabel, ylabel : str
        Texts.
    items : sequence of dict
        :func:`series` results.
    xlog : bool
        Logarithmic abscissa.
    magnitude : bool
        Values are dB; the page's dB/linear switch redraws them as ``10^(dB/20)`` with
        ``ylabel_linear``.
    group : str, optional
        Figures of one group zoom their abscissae together (a Bode plot's panels).
    hlines, vlines : sequence of dict
        ``{"at": value, "label": text, "color": css}`` lines across the plot.
    height : int
        Drawing height in px (width follows the page).
    ylim : (low, high), optional
        Fixed value range (coherence 0..1).
    """
    return {
        "id": fid,
        "title": title,
        "xlabel": xlabel,
        "ylabel": ylabel,
        "ylabel_linear": ylabel_linear or ylabel,
        "xlog": xlog,
        "magnitude": magnitude,
        "group": group,
        "series": list(items),
        "hlines": [_line(h) for h in hlines],
        "vlines": [_line(v) for v in vlines],
        "height": height,
        "ylim": list(ylim) if ylim is not None else None,
    }


def _line(spec: dict) -> dict:
    return {
        "at": rounded([spec["at"]])[0],
        "label": spec.get("label", ""),
        "color": spec.get("color", LIMIT_COLOR),
    }


def bode_figures(
    fid: str,
    pair: str,
    units: str,
    model: dict | None,
    data: dict | None,
    coherence_threshold: float | None = None,
) -> list[dict]:
    """Magnitude, phase and coherence figures of one channel pair.

    Parameters
    ----------
    fid : str
        Id prefix.
    pair : str
        ``"output/input"``, for the titles.
    units : str
        Unit of the ratio, e.g. ``"m/s^2/N"``.
    model, data : dict or None
        ``freq``, ``mag_db``, ``phase``, optional ``low``/``high`` (dB band), ``coherence``
        arrays of the model response and of the data estimate.
    coherence_threshold : float, optional
        Drawn as a line on the coherence panel.
    """
    mag, phase, coh = [], [], []
    for label, fr, color in (("data", data, PALETTE[1]), ("model", model, PALETTE[0])):
        if fr is None:
            continue
        k = stride(len(fr["freq"]), MAX_FREQ_POINTS)
        f = np.asarray(fr["freq"])[::k]
        if fr.get("low") is not None:
            mag.append(
                series(
                    f"{label} {fr.get('band_label', '95 % band')}",
                    f,
                    np.asarray(fr["low"])[::k],
                    y2=np.asarray(fr["high"])[::k],
                    kind="band",
                    color=color,
                )
            )
        mag.append(series(label, f, np.asarray(fr["mag_db"])[::k], color=color))
        phase.append(series(label, f, np.asarray(fr["phase"])[::k], color=color))
        if fr.get("coherence") is not None and np.isfinite(fr["coherence"]).any():
            coh.append(
                series(f"{label} coherence", f, np.asarray(fr["coherence"])[::k], color=color)
            )
    group = f"{fid}-x"
    figs = [
        figure(
            f"{fid}-mag",
            f"Bode magnitude {pair}",
            "frequency (Hz)",
            f"magnitude (dB re 1 {units})",
            mag,
            xlog=True,
            magnitude=True,
            ylabel_linear=f"magnitude ({units})",
            group=group,
        ),
        figure(
            f"{fid}-phase",
            f"Bode phase {pair}",
            "frequency (Hz)",
            "phase (deg)",
            phase,
            xlog=True,
            group=group,
            height=200,
        ),
    ]
    if coh:
        lines = (
            []
            if coherence_threshold is None
            else [{"at": coherence_threshold, "label": f"threshold {coherence_threshold:g}"}]
        )
        figs.append(
            figure(
                f"{fid}-coh",
                f"Coherence {pair}",
                "frequency (Hz)",
                "coherence",
                coh,
                xlog=True,
                group=group,
                height=160,
                ylim=(0.0, 1.05),
                hlines=lines,
            )
        )
    return figs


def time_figure(
    fid: str, title: str, t, channels: Sequence[tuple[str, np.ndarray]], ylabel: str = "value"
) -> dict:
    """Channels of a record against time (thinned to :data:`MAX_TIME_POINTS`)."""
    t = np.asarray(t)
    k = stride(len(t), MAX_TIME_POINTS)
    items = [
        series(name, t[::k], np.asarray(v)[::k], color=PALETTE[n % len(PALETTE)])
        for n, (name, v) in enumerate(channels)
    ]
    return figure(fid, title, "time (s)", ylabel, items, height=170)


def correlation_figure(
    fid: str, title: str, lags, values, band: float | None, xlabel: str = "lag (samples)"
) -> dict:
    """Residual correlations as stems with the +/- band."""
    lines = []
    if band is not None:
        lines = [{"at": band, "label": f"+{band:.3g}"}, {"at": -band, "label": f"-{band:.3g}"}]
    return figure(
        fid,
        title,
        xlabel,
        "correlation",
        [series("", lags, values, kind="stem")],
        hlines=lines,
        height=200,
    )
