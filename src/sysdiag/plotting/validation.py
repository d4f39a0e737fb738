"""Rendering of a :class:`~sysdiag.validation.validate.ValidationReport` with matplotlib (Agg).

Everything drawn comes from the report (no metric is computed here):

* ``residual_acf.png`` -- the residual autocorrelation the whiteness test used, with its band;
* ``residual_ccf.png`` -- the residual-input cross-correlation, negative lags (residual leads
  the input: feedback) shaded, with its band;
* ``output_<dataset>.png`` -- measured, simulated (free run) and k-step predicted output;
* ``psd_<dataset>.png`` -- Welch PSD of the measured and the simulated output, peaks marked;
* ``pole_zero.png`` -- poles and zeros of every channel pair with the unit circle.

Figures are :class:`matplotlib.figure.Figure` objects (no pyplot state), each written
atomically through :func:`sysdiag.plotting.common.write_figure`.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from sysdiag.plotting.common import pretty_unit

FIGSIZE = (9.0, 5.5)
BAND_STYLE = {"color": "C3", "ls": "--", "lw": 1.0}
FEEDBACK_SHADE = {"color": "0.9", "zorder": 0}
DATA_COLOR, SIM_COLOR, PRED_COLOR = "0.25", "C0", "C1"
UNIT_CIRCLE_POINTS = 361


def _figure(n_rows: int = 1):
    from matplotlib.figure import Figure

    fig = Figure(
        figsize=(FIGSIZE[0], FIGSIZE[1] * max(1, n_rows) / 1.6 + 1.5), layout="constrained"
    )
    axes = fig.subplots(max(1, n_rows), 1, squeeze=False)[:, 0]
    return fig, axes


def acf_figure(report):
    """Autocorrelation of the residuals (lags 1..M) per output, with the band."""
    white = report.series["pooled"]["whiteness"]
    fig, axes = _figure(len(white))
    for ax, (name, w) in zip(axes, white.items(), strict=True):
        acf = np.asarray(w["acf"])
        lags = np.arange(1, acf.size + 1)
        ax.vlines(lags, 0, acf, color=SIM_COLOR)
        ax.plot(lags, acf, "o", color=SIM_COLOR, ms=3)
        for s in (-1, 1):
            ax.axhline(s * w["band"], **BAND_STYLE)
        ax.axhline(0, color="k", lw=0.6)
        verdict = "white" if w["passed"] else "not white"
        ax.set_title(
            f"{name}: residual autocorrelation ({verdict}; Ljung-Box Q = {w['ljung_box']:.3g}, "
            f"p = {w['p_value']:.3g})",
            fontsize=10,
        )
        ax.set_ylabel("r_ee(k)")
    axes[-1].set_xlabel("lag k [samples]  (records: " + ", ".join(report.residual_datasets) + ")")
    return fig


def ccf_figure(report):
    """Cross-correlation residual-input per pair (lags -M..M), with the band."""
    indep = report.series["pooled"]["independence"]
    fig, axes = _figure(len(indep))
    for ax, (pair, d) in zip(axes, indep.items(), strict=True):
        lags, ccf = np.asarray(d["lags"]), np.asarray(d["ccf"])
        ax.axvspan(lags[0] - 0.5, -0.5, **FEEDBACK_SHADE)
        ax.vlines(lags, 0, ccf, color=SIM_COLOR)
        ax.plot(lags, ccf, "o", color=SIM_COLOR, ms=3)
        for s in (-1, 1):
            ax.axhline(s * d["band"], **BAND_STYLE)
        ax.axhline(0, color="k", lw=0.6)
        fb = " - feedback suspected" if d["feedback"]["suspected"] else ""
        ax.set_title(
            f"{pair}: residual-input cross-correlation (p = {d['p_value']:.3g}){fb}", fontsize=10
        )
        ax.set_ylabel("r_eu(k)")
    axes[-1].set_xlabel("lag k [samples]  (k < 0, shaded: the residual leads the input)")
    return fig


def output_figure(result, horizon: int):
    """Measured, simulated and k-step predicted output of one dataset."""
    s = result.series
    y = np.asarray(s["y"])
    fig, axes = _figure(y.shape[1])
    t = np.asarray(s["time"])
    for i, ax in enumerate(axes):
        fit_s = result.fit["simulation_percent"][i]
        fit_p = result.fit["prediction_percent"][i]
        ax.plot(t, y[:, i], color=DATA_COLOR, lw=1.0, label="measured")
        # a diverging series would only squash the axes (and overflow them): named, not drawn
        if result.fit.get("simulation_diverged", [False] * y.shape[1])[i]:
            ax.plot([], [], color=SIM_COLOR, label="simulated (diverges)")
        else:
            sim_label = f"simulated ({_pct(fit_s)})"
            ax.plot(t, s["y_sim"][:, i], color=SIM_COLOR, lw=1.0, label=sim_label)
        label = f"{horizon}-step predicted ({_pct(fit_p)})"
        if getattr(result, "predictor_diverged", False):
            ax.plot([], [], color=PRED_COLOR, ls="--", label=f"{horizon}-step predicted (diverges)")
        else:
            ax.plot(t, s["y_pred"][:, i], color=PRED_COLOR, lw=0.8, ls="--", label=label)
        unit = result.fit["output_units"][i]
        names = result.fit.get("output_names") or []
        name = names[i] if i < len(names) else f"output {i + 1}"
        ax.set_ylabel(name + (f" [{unit}]" if unit else ""))
        ax.legend(loc="best", fontsize=8)
    axes[0].set_title(f"{result.name} ({result.role}): measured vs model output", fontsize=10)
    axes[-1].set_xlabel("time [s]")
    return fig


def _pct(v) -> str:
    return "fit n/a" if v is None else f"fit {v:.1f} %"


def psd_figure(result):
    """PSD of the measured and simulated output of one dataset, peaks marked."""
    items = [(k, v) for k, v in result.psd.items() if "_series" in v]
    names, units = result.fit.get("output_names") or [], result.fit.get("output_units") or []
    units = dict(zip(names, units, strict=False))
    fig, axes = _figure(len(items))
    for ax, (name, p) in zip(axes, items, strict=True):
        s = p["_series"]
        ax.semilogy(s["freq_hz"], s["psd_data"], color=DATA_COLOR, label="measured")
        ax.semilogy(s["freq_hz"], s["psd_model"], color=SIM_COLOR, label="simulated")
        for f in p["data_peaks_hz"]:
            ax.axvline(f, color=DATA_COLOR, ls=":", lw=0.8)
        for f in p["model_peaks_hz"]:
            ax.axvline(f, color=SIM_COLOR, ls=":", lw=0.8)
        ax.set_title(
            f"{result.name}: {name} PSD, {len(p['matched'])}/{len(p['data_peaks_hz'])} data "
            "peaks matched",
            fontsize=10,
        )
        unit = units.get(name, "")
        ax.set_ylabel(f"PSD [({pretty_unit(unit)})^2/Hz]" if unit else "PSD [1/Hz]")
        ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("frequency [Hz]")
    return fig


def pole_zero_figure(report):
    """Poles (x) and zeros (o) of every channel pair with the unit circle."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.0, 6.0), layout="constrained")
    ax = fig.subplots()
    th = np.linspace(0, 2 * np.pi, UNIT_CIRCLE_POINTS)
    ax.plot(np.cos(th), np.sin(th), color="0.5", lw=0.8)
    for k, (pair, pz) in enumerate(report.model["channel_pairs"].items()):
        color = f"C{k % 10}"
        p = np.asarray(pz["poles"], dtype=float).reshape(-1, 2)
        z = np.asarray(pz["zeros"], dtype=float).reshape(-1, 2)
        ax.plot(p[:, 0], p[:, 1], "x", color=color, ms=8, label=f"{pair} poles")
        ax.plot(z[:, 0], z[:, 1], "o", mfc="none", color=color, ms=7, label=f"{pair} zeros")
    ax.axhline(0, color="0.8", lw=0.6)
    ax.axvline(0, color="0.8", lw=0.6)
    ax.set_aspect("equal", adjustable="datalim")
    diag = report.sampling.get("diagnosis", "")
    ax.set_title(f"pole-zero map (sampling: {diag.replace('_', ' ')})", fontsize=10)
    ax.set_xlabel("Re z")
    ax.set_ylabel("Im z")
    ax.legend(loc="best", fontsize=8)
    return fig


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name) or "dataset"


def write_validation_plots(report, folder: str | os.PathLike) -> list[Path]:
    """Render every figure of the report into ``folder`` (PNG, atomic writes).

    Returns
    -------
    list of Path
        The files written.
    """
    from sysdiag.plotting.common import write_figure

    folder = Path(folder)
    horizon = report.tests["fit"].details.get("horizon", 1)
    figures = []
    if report.series["pooled"]["whiteness"]:  # empty when the predictor diverged
        figures.append(("residual_acf.png", acf_figure(report)))
        figures.append(("residual_ccf.png", ccf_figure(report)))
    for r in report.datasets:
        figures.append((f"output_{_safe(r.name)}.png", output_figure(r, horizon)))
        if any("_series" in v for v in r.psd.values()):
            figures.append((f"psd_{_safe(r.name)}.png", psd_figure(r)))
    figures.append(("pole_zero.png", pole_zero_figure(report)))
    return [write_figure(fig, folder / name) for name, fig in figures]
