"""Plots of ``shape`` and ``pid`` results (matplotlib, Agg); no metric is computed here.

Figures are :class:`matplotlib.figure.Figure` objects (no pyplot, no global state) rendered by
the Agg canvas and written atomically as PNG into the plot folder. matplotlib is imported
inside the functions so importing this module is cheap.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

FIGSIZE = (10.0, 6.5)
PNG_DPI = 120
SPECTRUM_POINTS = 2000
UNSHAPED_COLOR = "0.4"


def _figure(rows: int = 1):
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGSIZE, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, axes


def _save(fig, folder, name: str) -> str:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from sysdiag.artifacts.atomic import atomic_output

    FigureCanvasAgg(fig)
    path = Path(folder) / name
    with atomic_output(path) as tmp:
        fig.savefig(tmp, format="png", dpi=PNG_DPI)
    return path.as_posix()


def save_shape_plots(report: dict, plant, folder) -> list[str]:
    """Commands, responses, response spectra and robustness curves of a ``shape`` report.

    Parameters
    ----------
    report : dict
        :func:`sysdiag.shaping.evaluate.evaluate`'s result (with its ``runs``).
    plant : sysdiag.shaping.evaluate.Plant
        The model (for the sample time).
    folder : path-like
        Existing folder.

    Returns
    -------
    list of str
        The files written: ``shape_commands.png``, ``shape_responses.png``,
        ``shape_spectra.png``, ``shape_robustness.png``.
    """
    from sysdiag.shaping.evaluate import spectrum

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
    f = np.linspace(0.0, 0.5 / ts, SPECTRUM_POINTS + 1)[1:]
    for i, r in enumerate(runs):
        mag = 20 * np.log10(np.maximum(spectrum(r.y, f, ts), 1e-12))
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
        :func:`sysdiag.pipeline.pid.tune_and_verify`'s result (with its ``runs``).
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
    fig, (ax_y, ax_u) = _figure(2)
    for i, (name, r) in enumerate(runs["setpoint"].items()):
        ax_y.plot(r.t, r.y, color=f"C{i}", label=name)
        ax_u.plot(r.t, r.v, color=f"C{i}")
    ax_y.plot(r.t, r.r, color="k", ls=":", lw=0.8, label="setpoint")
    ax_y.set(ylabel="output", title="setpoint step (with actuator limits)")
    ax_u.set(xlabel="time [s]", ylabel="actuator")
    for ax in (ax_y, ax_u):
        ax.grid(True, alpha=0.3)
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
        fig, (ax_y, ax_r) = _figure(2)
        for i, (name, r) in enumerate(runs["shaped"].items()):
            ax_y.plot(r.t, r.y, color=f"C{i}", label=name)
            ax_r.plot(r.t, r.r, color=f"C{i}")
        ax_y.set(ylabel="output", title="shaped setpoints into the closed loop")
        ax_r.set(xlabel="time [s]", ylabel="setpoint")
        for ax in (ax_y, ax_r):
            ax.grid(True, alpha=0.3)
        ax_y.legend(loc="best")
        files.append(_save(fig, folder, "pid_shaped.png"))
    return files
