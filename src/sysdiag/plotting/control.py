"""Plots of ``shape`` and ``pid`` results (matplotlib, Agg); no metric is computed here.

Figures are :class:`matplotlib.figure.Figure` objects (no pyplot, no global state) rendered by
the Agg canvas and written atomically as PNG into the plot folder. matplotlib is imported
inside the functions so importing this module is cheap.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sysdiag.plotting.common import write_figure

FIGSIZE = (10.0, 6.5)
PNG_DPI = 120
UNSHAPED_COLOR = "0.4"


def _figure(rows: int = 1):
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGSIZE, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, axes


def _save(fig, folder, name: str) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    return write_figure(fig, Path(folder) / name, dpi=PNG_DPI).as_posix()


def _runs_figure(runs: dict, lower: str, title: str, lower_label: str):
    """Output (top) and ``lower`` (the run's attribute, below) of every run against time."""
    fig, (ax_y, ax_low) = _figure(2)
    for i, (name, r) in enumerate(runs.items()):
        ax_y.plot(r.t, r.y, color=f"C{i}", label=name)
        ax_low.plot(r.t, getattr(r, lower), color=f"C{i}")
    ax_y.set(ylabel="output", title=title)
    ax_low.set(xlabel="time [s]", ylabel=lower_label)
    for ax in (ax_y, ax_low):
        ax.grid(True, alpha=0.3)
    return fig, ax_y


def save_shape_plots(report: dict, plant, spectra: tuple, folder) -> list[str]:
    """Commands, responses, response spectra and robustness curves of a ``shape`` report.

    Parameters
    ----------
    report : dict
        :func:`sysdiag.shaping.evaluate.evaluate`'s result (with its ``runs``).
    plant : sysdiag.shaping.evaluate.Plant
        The model (for the sample time).
    spectra : (ndarray, list of ndarray)
        :func:`sysdiag.shaping.evaluate.response_spectra` of the runs.
    folder : path-like
        Existing folder.

    Returns
    -------
    list of str
        The files written: ``shape_commands.png``, ``shape_responses.png``,
        ``shape_spectra.png``, ``shape_robustness.png``.
    """
    runs, ts = report["runs"], plant.ts
    files = []
    for key, name, label in (
        ("u", "shape_commands.png", "command"),
        ("y", "shape_responses.png", "response"),
    ):
        fig, (ax,) = _figure()
        for i, r in enumerate(runs):
            v = getattr(r, key)
            t = np.arange(v.size) * ts
            ax.plot(
                t,
                v,
                color=UNSHAPED_COLOR if i == 0 else f"C{i - 1}",
                lw=2.0 if i == 0 else 1.2,
                label=r.label,
            )
        ax.set(xlabel="time [s]", ylabel=label, title=f"shaped {label}s")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
        files.append(_save(fig, folder, name))
    fig, (ax,) = _figure()
    f, magnitudes = spectra
    for i, (r, s) in enumerate(zip(runs, magnitudes, strict=True)):
        mag = 20 * np.log10(np.maximum(s, 1e-12))
        ax.plot(f, mag, color=UNSHAPED_COLOR if i == 0 else f"C{i - 1}", label=r.label)
    for fr in report["frequencies"]:
        ax.axvline(fr["freq_hz"], color="k", ls=":", lw=0.8)
        ax.annotate(
            fr["source"],
            (fr["freq_hz"], 1.0),
            xycoords=("data", "axes fraction"),
            rotation=90,
            va="top",
            ha="right",
            fontsize=8,
        )
    ax.set(
        xlabel="frequency [Hz]",
        ylabel="response spectrum [dB]",
        title="response spectra (first difference)",
    )
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    files.append(_save(fig, folder, "shape_spectra.png"))
    fig, (ax,) = _figure()
    for i, sh in enumerate(report["shapers"]):
        for rob in sh["robustness"]:
            e = 100 * np.asarray(rob["freq_error"])
            label = f"{sh['label']} mode {rob['mode']}"
            ax.plot(e, rob["residual_pct"], color=f"C{i}", label=label)
            if "theory_pct" in rob:
                ax.plot(e, rob["theory_pct"], color=f"C{i}", ls="--", lw=0.8)
    band = next((rob["band"] for sh in report["shapers"] for rob in sh["robustness"]), None)
    if band is not None:
        ax.axvspan(-100 * band, 100 * band, color="0.92", zorder=0)
    ax.set(
        xlabel="modal frequency error [%]",
        ylabel="residual vibration [% of unshaped]",
        title="robustness (dashed: continuous theory)",
    )
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    files.append(_save(fig, folder, "shape_robustness.png"))
    return files


def save_pid_plots(result: dict, folder) -> list[str]:
    """Setpoint and disturbance runs of every tuning, and the sensitivity magnitudes.

    Parameters
    ----------
    result : dict
        :func:`sysdiag.pid.design.tune_and_verify`'s result (with its ``runs``).
    folder : path-like
        Existing folder.

    Returns
    -------
    list of str
        ``pid_setpoint.png``, ``pid_disturbance.png``, ``pid_sensitivity.png`` and, with a
        shaped setpoint, ``pid_shaped.png``.
    """
    files = []
    runs = result["runs"]
    fig, ax_y = _runs_figure(
        runs["setpoint"], "v", "setpoint step (with actuator limits)", "actuator"
    )
    last = list(runs["setpoint"].values())[-1]
    ax_y.plot(last.t, last.r, color="k", ls=":", lw=0.8, label="setpoint")
    ax_y.legend(loc="best")
    files.append(_save(fig, folder, "pid_setpoint.png"))
    fig, (ax,) = _figure()
    for i, (name, r) in enumerate(runs["disturbance"].items()):
        ax.plot(r.t, r.y, color=f"C{i}", label=name)
    ax.set(xlabel="time [s]", ylabel="output", title="load disturbance step")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    files.append(_save(fig, folder, "pid_disturbance.png"))
    fig, (ax,) = _figure()
    for i, (name, s) in enumerate(result["sensitivity"].items()):
        ax.semilogx(s["w"] / (2 * np.pi), 20 * np.log10(s["mag"]), color=f"C{i}", label=name)
    ax.axhline(20 * np.log10(result["ms_max"]), color="k", ls=":", lw=0.8, label="Ms limit")
    ax.set(xlabel="frequency [Hz]", ylabel="|S| [dB]", title="sensitivity")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(loc="best")
    files.append(_save(fig, folder, "pid_sensitivity.png"))
    if runs.get("shaped"):
        fig, ax_y = _runs_figure(
            runs["shaped"], "r", "shaped setpoints into the closed loop", "setpoint"
        )
        ax_y.legend(loc="best")
        files.append(_save(fig, folder, "pid_shaped.png"))
    return files
