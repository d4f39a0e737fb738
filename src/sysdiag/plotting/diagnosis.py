"""Diagnosis plots (matplotlib Agg); every number drawn comes from the diagnosis objects.

Per dataset, in the ``--plot`` folder:

* ``<stem>_residuals.png``: the baseline's prediction errors with the ``+-3 sigma0`` band of
  the baseline's innovations and, when a bias or drift was found, the fitted mean and trend;
* ``<stem>_change.png``: the CUSUM and GLR statistics over the record with their thresholds
  and alarm times;
* ``<stem>_online.png`` (online detector): the tracked natural frequency or parameters with
  the baseline value, and the detection statistic with its threshold and the alarm time.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from sysdiag.diagnosis.types import DatasetDiagnosis
from sysdiag.plotting.common import pretty_unit, write_figure

FIGSIZE = (10.0, 6.5)
PNG_DPI = 120
#: Half-width of the residual band in baseline innovation standard deviations.
BAND_SIGMAS = 3.0
ALARM_COLOR, THRESHOLD_COLOR = "C3", "0.3"
#: Largest number of points drawn per curve (longer series are decimated for drawing only).
MAX_POINTS = 20_000
#: Smallest statistic drawn on the log axes.
STAT_FLOOR = 1e-3


def _figure(rows: int):
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    fig = Figure(figsize=FIGSIZE, layout="constrained")
    return fig, [fig.add_subplot(rows, 1, i + 1) for i in range(rows)]


def _thin(*arrays):
    n = len(arrays[0])
    step = max(1, n // MAX_POINTS)
    return [np.asarray(a)[::step] for a in arrays]


def _alarm(ax, detector) -> None:
    if detector is not None and detector.alarm and detector.alarm_time is not None:
        ax.axvline(detector.alarm_time, color=ALARM_COLOR, lw=1.2,
                   label=f"alarm {detector.alarm_time:.3g} s")  # fmt: skip
    if detector is not None and detector.alarm and detector.change_time is not None:
        ax.axvline(detector.change_time, color=ALARM_COLOR, lw=0.8, ls="--",
                   label=f"change {detector.change_time:.3g} s")  # fmt: skip


def residual_figure(diag: DatasetDiagnosis, unit: str = ""):
    """The residuals with the baseline band (one panel per output)."""
    r = diag.series["residuals"]
    e, t = r["e"], r["time"]
    fig, axes = _figure(e.shape[1])
    for i, ax in enumerate(axes):
        tt, ee = _thin(t, e[:, i])
        ax.plot(tt, ee, lw=0.4, color="C0", label="prediction error")
        band = BAND_SIGMAS * float(np.atleast_1d(r["sigma0"])[i])
        ax.axhline(band, color=THRESHOLD_COLOR, ls=":", label=f"+-{BAND_SIGMAS:g} sigma0")
        ax.axhline(-band, color=THRESHOLD_COLOR, ls=":")
        mean = diag.detectors.get("mean")
        if mean is not None and mean.alarm:
            d = mean.details
            tau = t - t.mean()
            ax.plot(t, d["mean"][i] + d["slope_per_s"][i] * tau, color=ALARM_COLOR,
                    lw=1.2, label="mean and trend")  # fmt: skip
        ax.set_ylabel(f"residual [{pretty_unit(unit)}]" if unit else "residual")
        ax.legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"{diag.source}: {diag.verdict}")
    return fig


def change_figure(diag: DatasetDiagnosis):
    """CUSUM and GLR statistics with thresholds and alarms."""
    names = [n for n in ("cusum", "glr") if n in diag.series]
    fig, axes = _figure(max(len(names), 1))
    for ax, name in zip(axes, names, strict=False):
        s = diag.series[name]
        tt, ss = _thin(s["time"], s["statistic"])
        ax.semilogy(tt, np.maximum(ss, STAT_FLOOR), lw=0.8, color="C0", label=name.upper())
        ax.axhline(s["threshold"], color=THRESHOLD_COLOR, ls="--", label="threshold")
        _alarm(ax, diag.detectors.get(name))
        ax.set_ylabel(f"{name} statistic")
        ax.legend(loc="upper left", fontsize="small")
    axes[-1].set_xlabel("time [s]")
    return fig


def online_figure(diag: DatasetDiagnosis):
    """Tracked trajectory (natural frequency, or every parameter) and the detection statistic."""
    s = diag.series["online"]
    det = diag.detectors.get("online")
    fig, (top, bottom) = _figure(2)
    feats = s["features"]
    names = ["fn_hz"] if "fn_hz" in feats else list(feats)
    for name in names:
        tt, xx = _thin(s["time"], feats[name])
        top.plot(tt, xx, lw=0.8, label=name)
        top.axhline(s["reference"][name], color=THRESHOLD_COLOR, ls=":", lw=0.8)
    top.set_ylabel("natural frequency [Hz]" if names == ["fn_hz"] else "parameters")
    _alarm(top, det)
    top.legend(loc="upper right", fontsize="small")
    tt, cc = _thin(s["time"], s["chi2"])
    bottom.semilogy(tt, np.maximum(cc, STAT_FLOOR), lw=0.8, color="C0", label="chi2(t)")
    bottom.axhline(s["threshold"], color=THRESHOLD_COLOR, ls="--", label="threshold")
    _alarm(bottom, det)
    bottom.set_ylabel("detection statistic")
    bottom.set_xlabel("time [s]")
    bottom.legend(loc="upper left", fontsize="small")
    return fig


def plot_names(diag: DatasetDiagnosis, stem: str) -> list[str]:
    """File names the plots of one dataset get."""
    names = [f"{stem}_residuals.png"]
    if "cusum" in diag.series or "glr" in diag.series:
        names.append(f"{stem}_change.png")
    if "online" in diag.series:
        names.append(f"{stem}_online.png")
    return names


def save_diagnosis_plots(diag: DatasetDiagnosis, folder: str | os.PathLike, stem: str,
                         unit: str = "") -> list[Path]:  # fmt: skip
    """Render and write the plots of one dataset atomically; returns the paths."""
    figures = [residual_figure(diag, unit)]
    if "cusum" in diag.series or "glr" in diag.series:
        figures.append(change_figure(diag))
    if "online" in diag.series:
        figures.append(online_figure(diag))
    return [
        write_figure(fig, Path(folder) / name, dpi=PNG_DPI)
        for fig, name in zip(figures, plot_names(diag, stem), strict=True)
    ]
