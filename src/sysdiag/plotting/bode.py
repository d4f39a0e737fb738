"""Rendering of sysdiag results with matplotlib (Agg); no metric is computed here.

Figures are built with :class:`matplotlib.figure.Figure` directly (no pyplot, no global state)
and matplotlib is imported inside the functions, so importing this module is cheap.

:func:`bode_figure` draws one channel pair the way a test engineer prints it: magnitude in dB
and phase in degrees against frequency in Hz, the model over the data estimate with the model's
confidence band shaded, the coherence underneath when the estimate has one, and the model's
modes as labelled vertical lines. :func:`sysdiag.plotting.common.save_figure` writes it to a
file in an explicit format.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sysdiag.frequency import FrequencyResponse
from sysdiag.plotting.common import pretty_unit

#: Figure size in inches (landscape, fits an A4 / letter page).
FIGSIZE_3 = (10.0, 8.0)
FIGSIZE_2 = (10.0, 6.5)
#: Relative panel heights: magnitude, phase, coherence.
HEIGHT_RATIOS_3 = (3.0, 2.0, 1.4)
HEIGHT_RATIOS_2 = (3.0, 2.0)
#: Margin around the curves on the magnitude axis, and how far below them a band that reaches
#: zero magnitude (``-inf`` dB) is drawn.
MAG_MARGIN_DB = 3.0
BAND_FLOOR_DB = 40.0
MODEL_COLOR, DATA_COLOR, BAND_ALPHA = "C0", "0.45", 0.25
COHERENT_COLOR, COHERENT_ALPHA = "C2", 0.12
MODE_COLOR = "C3"
MODE_GID, MODE_LABEL_GID = "mode", "mode-label"
#: Minor ticks of a log frequency axis, and those that get a label.
MINOR_SUBS = (2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0)
LABELLED_MINOR = (2, 5)


def _channel_label(name: str, unit: str) -> str:
    return f"{name} [{pretty_unit(unit)}]" if unit else name


def _ratio_unit(out_unit: str, in_unit: str) -> str:
    if not out_unit and not in_unit:
        return "1"
    num = pretty_unit(out_unit) or "1"
    den = pretty_unit(in_unit)
    if not den:
        return num
    return f"({num})/{den}" if "/" in num else f"{num}/{den}"


def bode_figure(
    model: FrequencyResponse,
    i: int = 0,
    j: int = 0,
    data: FrequencyResponse | None = None,
    modes: Sequence[tuple[float, float]] = (),
    coherent_bands: Sequence[tuple[float, float]] = (),
    threshold: float | None = None,
    output_channel: tuple[str, str] = ("y", ""),
    input_channel: tuple[str, str] = ("u", ""),
    title: str | None = None,
    xscale: str = "log",
):
    """Bode plot of one channel pair: model, data estimate, band, coherence and modes.

    Parameters
    ----------
    model : FrequencyResponse
        The model's response (its band, if any, is shaded).
    i, j : int
        Output and input index of the pair.
    data : FrequencyResponse, optional
        Non-parametric estimate drawn under the model; its coherence, when present, gets a
        third panel.
    modes : sequence of (float, float)
        ``(fn_hz, zeta)`` of the model's modes, drawn as vertical lines labelled with fn.
    coherent_bands : sequence of (float, float)
        Frequency ranges shaded in the coherence panel.
    threshold : float, optional
        Coherence threshold drawn as a dashed line.
    output_channel, input_channel : (str, str)
        ``(name, unit)`` of the output and input channels, for the axis labels and title.
    title : str, optional
        Figure title; default ``"output [unit] / input [unit]"``.
    xscale : {"log", "linear"}
        Frequency axis scale.

    Returns
    -------
    matplotlib.figure.Figure
        Axes in order magnitude, phase and (with coherence) coherence; the mode lines carry
        ``gid`` :data:`MODE_GID`.
    """
    from matplotlib.figure import Figure

    coherence = None if data is None or data.coherence is None else data.coherence[:, i, j]
    three = coherence is not None
    fig = Figure(figsize=FIGSIZE_3 if three else FIGSIZE_2, layout="constrained")
    ratios = HEIGHT_RATIOS_3 if three else HEIGHT_RATIOS_2
    axes = fig.subplots(len(ratios), 1, sharex=True, gridspec_kw={"height_ratios": ratios})
    ax_mag, ax_phase = axes[0], axes[1]
    f = model.freq_hz
    _magnitude_panel(ax_mag, model, i, j, data)
    _phase_panel(ax_phase, model, i, j, data)
    if three:
        multiple = None
        if data.n_inputs > 1 and data.multiple_coherence is not None:
            multiple = data.multiple_coherence[:, i]
        _coherence_panel(axes[2], data.freq_hz, coherence, multiple, coherent_bands, threshold)
    for ax in axes:
        ax.set_xscale(xscale)
        ax.set_xlim(f[0], f[-1])
        if xscale == "log":
            _frequency_ticks(ax)
        ax.grid(True, which="major", color="0.8", linewidth=0.8)
        ax.grid(True, which="minor", color="0.92", linewidth=0.5)
    _mode_lines(axes, modes, (f[0], f[-1]))
    axes[-1].set_xlabel("Frequency [Hz]")
    out_label, in_label = _channel_label(*output_channel), _channel_label(*input_channel)
    unit = _ratio_unit(output_channel[1], input_channel[1])
    ax_mag.set_ylabel(f"Magnitude [dB re 1 {unit}]")
    fig.suptitle(title or f"{out_label} / {in_label}", fontsize=13)
    return fig


def _magnitude_panel(ax, model, i, j, data) -> None:
    f = model.freq_hz
    mag = model.magnitude_db()[:, i, j]
    curves = [mag]
    if data is not None:
        dmag = data.magnitude_db()[:, i, j]
        ax.plot(data.freq_hz, dmag, color=DATA_COLOR, lw=0.9, label=f"data {data.method.upper()}")
        curves.append(dmag)
    finite = np.concatenate([c[np.isfinite(c)] for c in curves])
    low_lim = (finite.min() if finite.size else -1.0) - MAG_MARGIN_DB
    high_lim = (finite.max() if finite.size else 1.0) + MAG_MARGIN_DB
    if model.has_band:
        low = model.mag_db_low[:, i, j]
        low = np.where(np.isneginf(low), low_lim - BAND_FLOOR_DB, low)
        level = f"{100 * model.confidence:g} %" if model.confidence else ""
        ax.fill_between(
            f,
            low,
            model.mag_db_high[:, i, j],
            color=MODEL_COLOR,
            alpha=BAND_ALPHA,
            lw=0,
            label=f"model {level} band ({model.band_method})",
        )
    structure = model.info.get("structure")
    label = f"model ({structure})" if structure else "model"
    ax.plot(f, mag, color=MODEL_COLOR, lw=1.8, label=label)
    ax.set_ylim(low_lim, high_lim)
    handles, labels = ax.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda k: not labels[k].startswith("model ("))
    ax.legend([handles[k] for k in order], [labels[k] for k in order], loc="best", fontsize=9)


def _phase_panel(ax, model, i, j, data) -> None:
    from matplotlib.ticker import MaxNLocator

    f = model.freq_hz
    phase = model.phase_deg()[:, i, j]
    if data is not None:
        dphase = data.phase_deg()[:, i, j]
        dphase = dphase - 360.0 * _turns_offset(data.freq_hz, dphase, f, phase)
        ax.plot(data.freq_hz, dphase, color=DATA_COLOR, lw=0.9)
    if model.phase_deg_low is not None and model.phase_deg_high is not None:
        ax.fill_between(
            f,
            model.phase_deg_low[:, i, j],
            model.phase_deg_high[:, i, j],
            color=MODEL_COLOR,
            alpha=BAND_ALPHA,
            lw=0,
        )
    ax.plot(f, phase, color=MODEL_COLOR, lw=1.8)
    ax.set_ylabel("Phase [deg]")
    ax.yaxis.set_major_locator(MaxNLocator(nbins=6, steps=[1, 2, 4.5, 9, 10]))


def _turns_offset(fd, phase_d, fm, phase_m) -> float:
    """Whole turns between the data and model phase curves, so both are drawn on one branch."""
    inside = (fd >= fm[0]) & (fd <= fm[-1]) & np.isfinite(phase_d)
    ok = np.isfinite(phase_m)
    if not np.any(inside) or not np.any(ok):
        return 0.0
    ref = np.interp(fd[inside], fm[ok], phase_m[ok])
    return float(np.round(np.median(phase_d[inside] - ref) / 360.0))


def _coherence_panel(ax, freq, coherence, multiple, bands, threshold) -> None:
    for k, (lo, hi) in enumerate(bands):
        label = "coherent band" if k == 0 else None
        ax.axvspan(lo, hi, color=COHERENT_COLOR, alpha=COHERENT_ALPHA, lw=0, label=label)
    ax.plot(
        freq,
        coherence,
        color=DATA_COLOR,
        lw=0.9,
        label="ordinary (pair)" if multiple is not None else None,
    )
    if multiple is not None:
        ax.plot(freq, multiple, color="k", lw=0.9, ls="-.", label="multiple (output)")
    if threshold is not None:
        ax.axhline(threshold, color="0.2", ls="--", lw=0.8, label=f"threshold {threshold:g}")
    ax.set_ylim(0.0, 1.05)
    ax.set_ylabel("Coherence [-]")
    if bands or threshold is not None:
        ax.legend(loc="best", fontsize=8, framealpha=0.9)


def _mode_lines(axes, modes, xlim) -> None:
    from matplotlib.transforms import blended_transform_factory

    top = axes[0]
    trans = blended_transform_factory(top.transData, top.transAxes)
    for fn, zeta in modes:
        if not (np.isfinite(fn) and xlim[0] <= fn <= xlim[1]):
            continue
        for ax in axes:
            ax.axvline(fn, color=MODE_COLOR, ls=":", lw=1.1, gid=MODE_GID)
        text = f"fn {fn:.4g} Hz" + (f", ζ {zeta:.3g}" if np.isfinite(zeta) else "")
        # At the foot of the magnitude panel: below a resonance peak the plot is empty.
        top.text(
            fn,
            0.03,
            text,
            transform=trans,
            rotation=90,
            ha="right",
            va="bottom",
            fontsize=8,
            color=MODE_COLOR,
            gid=MODE_LABEL_GID,
            bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1.0},
        )


def _frequency_ticks(ax) -> None:
    """Plain-number frequency labels (0.5, 1, 2, 5, 10 ...) instead of powers of ten."""
    from matplotlib.ticker import FuncFormatter, LogLocator

    ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x:g}"))
    ax.xaxis.set_minor_locator(LogLocator(base=10, subs=MINOR_SUBS, numticks=100))
    ax.xaxis.set_minor_formatter(
        FuncFormatter(lambda x, _: f"{x:g}" if _leading_digit(x) in LABELLED_MINOR else "")
    )


def _leading_digit(x: float) -> int:
    return int(round(x / 10.0 ** np.floor(np.log10(x) + 1e-9)))
