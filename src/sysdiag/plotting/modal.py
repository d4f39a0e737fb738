"""Modal plots for ``extract-params``: the LSCF stabilization chart and the pole-zero map.

Rendering only: every number drawn comes from the core
(:func:`sysdiag.modal.analysis.stabilization_chart_data`,
:func:`sysdiag.params.modal.pole_zero_data`). The figures are built on matplotlib's object
API with the Agg canvas (no pyplot state, no display) and saved with an explicit ``format``
(:func:`sysdiag.plotting.common.save_figure`), so a temporary path without a ``.png`` suffix
(an atomic write) works.
"""

from __future__ import annotations

import os

import numpy as np

from sysdiag.plotting.common import save_figure

#: Figure size in inches and resolution of the saved images.
FIGSIZE = (8.0, 5.0)
PZ_FIGSIZE = (6.0, 6.0)
DPI = 110
#: Marker, colour and legend text of each stabilization label (o, f, d, v, s).
LABEL_STYLE = {
    "o": ("o", "none", "0.55", "new pole (unstable)"),
    "f": ("x", "tab:blue", "tab:blue", "stable frequency"),
    "d": ("^", "none", "tab:orange", "stable frequency and damping"),
    "v": ("s", "none", "tab:purple", "stable frequency and mode shape"),
    "s": ("o", "tab:green", "tab:green", "stable"),
}
#: The stabilization chart's frequency axis is logarithmic when the band spans this ratio.
LOG_AXIS_RATIO = 10.0
#: Margin around the outermost pole or zero of the pole-zero map (fraction of its radius).
PZ_MARGIN = 0.15


def _figure(size):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path, fmt: str) -> None:
    fig.tight_layout()
    save_figure(fig, path, fmt, dpi=DPI)


def plot_stabilization(
    chart: dict, path: str | os.PathLike, fmt: str = "png", title: str | None = None
) -> None:
    """Stabilization chart: model order against frequency, FRF magnitude on a second axis.

    Parameters
    ----------
    chart : dict
        :func:`sysdiag.modal.analysis.stabilization_chart_data` output (``order``, ``freq_hz``,
        ``label``, ``frf_freq_hz``, ``frf_magnitude``, ``selected_freq_hz``,
        ``selected_damping_ratio``, ``band_hz``).
    path : path-like
        Output file (any name; the format is ``fmt``).
    fmt : {"png", "svg"}, optional
        Image format.
    title : str, optional
        Figure title.
    """
    fig = _figure(FIGSIZE)
    ax = fig.add_subplot(1, 1, 1)
    order = np.asarray(chart["order"], dtype=float)
    freq = np.asarray(chart["freq_hz"], dtype=float)
    labels = np.asarray(chart["label"], dtype=object)
    for lab, (marker, face, edge, text) in LABEL_STYLE.items():
        sel = labels == lab
        if np.any(sel):
            colors = {"c": edge} if face == edge else {"facecolors": face, "edgecolors": edge}
            ax.scatter(
                freq[sel],
                order[sel],
                marker=marker,
                **colors,
                s=22,
                linewidths=0.9,
                label=text,
                zorder=3,
            )
    for k, (fn, zeta) in enumerate(
        zip(chart["selected_freq_hz"], chart["selected_damping_ratio"], strict=True), 1
    ):
        ax.axvline(fn, color="tab:red", linestyle="--", linewidth=1.0, zorder=2)
        ax.annotate(
            f"mode {k}: {fn:.4g} Hz, zeta {zeta:.3g}",
            (fn, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(4, -12),
            textcoords="offset points",
            fontsize=8,
            color="tab:red",
        )
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("model order")
    lo, hi = chart["band_hz"]
    if lo > 0 and hi / lo >= LOG_AXIS_RATIO:
        ax.set_xscale("log")
    ax.set_xlim(lo, hi)
    if order.size:
        ax.set_ylim(0, order.max() + 2)
    mag = np.asarray(chart.get("frf_magnitude") or [], dtype=float)
    if mag.size:
        ax2 = ax.twinx()
        with np.errstate(divide="ignore"):
            ax2.plot(
                chart["frf_freq_hz"],
                20 * np.log10(mag),
                color="0.3",
                linewidth=1.0,
                zorder=1,
            )
        ax2.set_ylabel("|FRF| [dB]")
        ax.set_zorder(ax2.get_zorder() + 1)  # the poles over the curve
        ax.patch.set_visible(False)
    handles, texts = ax.get_legend_handles_labels()
    if mag.size:
        handles += ax2.get_lines()
        texts += ["|FRF| (RMS over pairs)"]
    ax.legend(
        handles,
        texts,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.12),
        ncol=3,
        fontsize=7,
        frameon=False,
    )
    ax.set_title(title or "stabilization chart (LSCF / PolyMAX)")
    ax.grid(True, alpha=0.3)
    _save(fig, path, fmt)


def plot_pole_zero(
    pz: dict, path: str | os.PathLike, fmt: str = "png", title: str | None = None
) -> None:
    """Pole-zero map in the z-plane: unit circle, poles x, zeros o, non-minimum-phase zeros red.

    Parameters
    ----------
    pz : dict
        :func:`sysdiag.params.modal.pole_zero_data` output: ``ts`` and ``pairs`` mapping
        each ``"output/input"`` to ``poles`` and ``zeros`` (``[re, im]``) and
        ``non_minimum_phase`` (one bool per zero).
    path, fmt, title
        As for :func:`plot_stabilization`.
    """
    fig = _figure(PZ_FIGSIZE)
    ax = fig.add_subplot(1, 1, 1)
    theta = np.linspace(0.0, 2 * np.pi, 361)
    ax.plot(np.cos(theta), np.sin(theta), color="0.5", linewidth=0.8, label="unit circle")
    ax.axhline(0.0, color="0.8", linewidth=0.6)
    ax.axvline(0.0, color="0.8", linewidth=0.6)
    radius = 1.0
    colors = ["tab:blue", "tab:green", "tab:purple", "tab:brown", "tab:olive", "tab:cyan"]
    nmp_labelled = False
    for k, (name, pair) in enumerate(pz["pairs"].items()):
        color = colors[k % len(colors)]
        poles = np.array([complex(*p) for p in pair["poles"]], dtype=complex)
        zeros = np.array([complex(*z) for z in pair["zeros"]], dtype=complex)
        nmp = np.asarray(pair.get("non_minimum_phase") or [False] * zeros.size, dtype=bool)
        if poles.size:
            ax.scatter(
                poles.real,
                poles.imag,
                marker="x",
                color=color,
                s=60,
                linewidths=1.6,
                label=f"poles {name}",
                zorder=3,
            )
        mp = zeros[~nmp]
        if mp.size:
            ax.scatter(
                mp.real,
                mp.imag,
                marker="o",
                facecolors="none",
                edgecolors=color,
                s=60,
                linewidths=1.4,
                label=f"zeros {name}",
                zorder=3,
            )
        if np.any(nmp):
            ax.scatter(
                zeros[nmp].real,
                zeros[nmp].imag,
                marker="o",
                facecolors="tab:red",
                edgecolors="darkred",
                alpha=0.6,
                s=90,
                linewidths=1.6,
                zorder=4,
                label=None if nmp_labelled else "non-minimum-phase zero",
            )
            nmp_labelled = True
        for v in (*poles, *zeros):
            radius = max(radius, abs(v))
    lim = radius * (1 + PZ_MARGIN)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ts = pz.get("ts")
    ax.set_title(title or ("pole-zero map" + (f" (ts {ts:g} s)" if ts else "")))
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=7, framealpha=0.9)
    _save(fig, path, fmt)
