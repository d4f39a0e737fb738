"""Long records diagnosed in windows: bounded memory, the configured false-alarm rate kept.

A record of at least ``(1 + MERGE_BELOW) WINDOW_SAMPLES`` samples (327 680: more than one
window in its plan, :func:`is_windowed`; shorter records are diagnosed whole, as they always
were, with the same thresholds) is cut into consecutive windows of :data:`WINDOW_SAMPLES`
samples (:func:`window_plan`; a last window shorter than :data:`MERGE_BELOW` of a window is
merged into the one before), read one at a time (:class:`~sysdiag.artifacts.stream.RecordStream`
for a file, views for an in-memory record), and each window is diagnosed by the in-memory
detectors (:func:`~sysdiag.diagnosis.diagnose.diagnose_dataset`) against the baseline, so the
working memory is that of one window whatever the record's length.

False alarms. With ``K`` windows each window's verdict gets the rate
``alpha_w = 1 - (1 - alpha)^(1/K)`` (:func:`window_alpha`: the Sidak split of
``diagnose.false_alarm_rate``, or ``alpha / K`` with ``diagnose.split: bonferroni``), which the
window then splits over its detectors as a whole record would; the record raises a false alarm
with probability at most ``alpha`` (exactly for independent windows: the windows share only the
baseline's own error, which the detectors' nulls carry).

Combination (:func:`combine_windows`). The record is faulty when any window is. Its detectors,
faults, alarm and change times are those of the first alarmed window (times from the record's
start, not the window's); a healthy record reports the window closest to an alarm (the smallest
p-value). ``info["windowed"]`` lists every window (first and last sample, verdict, alarms,
smallest p-value of its voting detectors) with the window length, the rate each window was given
and the reported window. The detectors are self-referenced within a window (CUSUM and GLR
compare the window with itself): a change is timed in the window where it happens, and the
windows after it see it from their first sample through the whole-window tests (parameters,
levels).

Initial state (:func:`window_record`). The detectors start the baseline's filters at rest, as
a record starts; a window cut from a running record does not, and the free response from the
state the data before it leave (seconds for a lightly damped mode) would read as a change in
every window. Each window after the first has that free response removed from its output, so
that its prediction errors are those of the whole record.

Levels. With ``diagnose.offsets: model`` (the default) every window is judged against the
baseline's offsets, as a whole record is. With ``record`` the record's own means are removed from
every window (one streamed pass), not each window's: a level that moves between windows still
shows; a detrended baseline (``identify.preprocess.detrend``) has each window's trend removed.
A decimating or prefiltering baseline filters each window separately (the windows' edges see
the filters' start-up transients, a few hundred samples of a window of a quarter million,
and keeps the free response of its start).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from sysdiag.data import IOData
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.diagnose import diagnose, diagnose_dataset
from sysdiag.diagnosis.param_change import refit_config
from sysdiag.diagnosis.types import DatasetDiagnosis, Diagnosis
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.preprocess import deviations, prepare_record
from sysdiag.model.simulate import residuals, transient_length
from sysdiag.model.types import Model
from sysdiag.stats.multiple import alpha_split

#: Samples of a window (2^18: 2 MB of float64 per channel). The in-memory detectors hold about
#: 300 bytes a sample at their peak for a SISO second-order baseline (residuals, Jacobians, the
#: CUSUM paths, the refit): ``sysdiag diagnose`` on a 1e6-sample record peaked at 430 MB read
#: whole, at 306 MB in four windows (the interpreter and its libraries take 130 MB).
WINDOW_SAMPLES = 1 << 18
#: A last window shorter than this fraction of a window is merged into the one before.
MERGE_BELOW = 0.25
#: The note of ``info["offsets"]`` with ``offsets: record``.
RECORD_LEVELS_NOTE = "the record's means removed from every window"
#: The baseline's predictor runs over the samples before a window until its slowest free
#: response has decayed by this factor (at most a window), so that the window starts from the
#: state the data leave, not from rest (see :func:`window_record`).
LEAD_DECAY = 1e-9


@dataclass(frozen=True)
class Window:
    """Samples ``start:stop`` of a record, diagnosed as one."""

    index: int
    start: int
    stop: int


def window_plan(n: int, window: int = WINDOW_SAMPLES) -> list[Window]:
    """Consecutive windows of ``window`` samples covering ``n`` samples.

    Parameters
    ----------
    n : int
        Samples of the record.
    window : int
        Samples per window.

    Returns
    -------
    list of Window
        ``max(1, n // window)`` windows, and one more for the rest when it holds at least
        :data:`MERGE_BELOW` of a window (a shorter rest is merged into the last window, which
        then holds fewer than ``(1 + MERGE_BELOW) window`` samples).
    """
    window = max(int(window), 1)
    full, rest = divmod(int(n), window)
    if full == 0:
        return [Window(0, 0, int(n))]
    edges = [i * window for i in range(full)]
    if rest >= MERGE_BELOW * window:
        edges.append(full * window)
    edges.append(int(n))
    return [Window(i, a, b) for i, (a, b) in enumerate(zip(edges[:-1], edges[1:], strict=True))]


def is_windowed(n: int, window: int = WINDOW_SAMPLES) -> bool:
    """Whether a record of ``n`` samples is diagnosed in windows (more than one in its plan)."""
    return len(window_plan(n, window)) > 1


def window_alpha(alpha: float, k: int, split: str = "sidak") -> float:
    """The rate of each of ``k`` windows: ``1 - (1 - alpha)^(1/k)`` (``alpha / k`` with
    ``split="bonferroni"``), so that ``k`` independent windows false-alarm with rate ``alpha``."""
    return alpha_split(alpha, k, split)


def smallest_p(dd: DatasetDiagnosis) -> float | None:
    """Smallest p-value of a diagnosis's voting detectors (None when none has one)."""
    ps = [r.p_value for r in dd.detectors.values() if r.votes and r.p_value is not None]
    return float(min(ps)) if ps else None


def _shift(x, dt: float):
    return None if x is None else float(x) + dt


def _shifted_series(series: dict, dt: float) -> dict:
    out = {}
    for name, s in series.items():
        if isinstance(s, dict):
            s = dict(s)
            for key in ("time", "warmup_time"):
                if key in s and s[key] is not None:
                    s[key] = np.asarray(s[key]) + dt if key == "time" else float(s[key]) + dt
        out[name] = s
    return out


def shifted(dd: DatasetDiagnosis, start: int, ts: float, decimate: int = 1) -> DatasetDiagnosis:
    """A window's diagnosis with its times (and change sample) counted from the record's start.

    Parameters
    ----------
    dd : DatasetDiagnosis
        The window's diagnosis (times from the window's start).
    start : int
        The window's first sample in the record.
    ts : float
        The record's sample time.
    decimate : int
        The baseline's decimation (the window's samples are ``decimate`` record samples).
    """
    dt = start * ts
    detectors = {
        n: replace(r, alarm_time=_shift(r.alarm_time, dt), change_time=_shift(r.change_time, dt))
        for n, r in dd.detectors.items()
    }
    faults = [replace(f, since=_shift(f.since, dt)) for f in dd.faults]
    info = dict(dd.info)
    inside = info.get("change_inside_record")
    if inside:
        info["change_inside_record"] = {"start_sample": int(inside["start_sample"])
                                        + start // max(decimate, 1),
                                        "time": float(inside["time"]) + dt}  # fmt: skip
    return replace(dd, detectors=detectors, faults=faults, info=info,
                   series=_shifted_series(dd.series, dt))  # fmt: skip


def _rank(dd: DatasetDiagnosis) -> float:
    p = smallest_p(dd)
    return math.inf if p is None else p


def combine_windows(
    source: str,
    windows: list[tuple[Window, DatasetDiagnosis]],
    n_samples: int,
    alpha: float,
    alpha_w: float,
    window: int,
    reported: DatasetDiagnosis | None = None,
) -> DatasetDiagnosis:
    """One record's diagnosis from its windows' (see the module docstring).

    Parameters
    ----------
    source : str
        The record's name.
    windows : list of (Window, DatasetDiagnosis)
        Every window with its diagnosis, times already from the record's start
        (:func:`shifted`); their ``series`` may have been dropped.
    n_samples : int
        Samples of the record.
    alpha, alpha_w : float
        The record's false-alarm rate and each window's.
    window : int
        The planned window length.
    reported : DatasetDiagnosis, optional
        The window diagnosis to report, with its series (default: the first alarmed window,
        else the one with the smallest p-value).

    Returns
    -------
    DatasetDiagnosis
        Verdict ``fault`` when any window has one.
    """
    alarmed = [(w, dd) for w, dd in windows if dd.verdict == "fault"]
    if reported is None:
        reported = alarmed[0][1] if alarmed else min((dd for _, dd in windows), key=_rank)
    listing = [{"index": w.index, "start": w.start, "stop": w.stop, "verdict": dd.verdict,
                "alarms": dd.alarms(), "smallest_p": smallest_p(dd)}
               for w, dd in windows]  # fmt: skip
    at = next(i for i, (_, dd) in enumerate(windows) if dd is reported)
    info = dict(reported.info)
    info["windowed"] = {
        "window_samples": int(window), "windows": len(windows), "alpha_record": float(alpha),
        "alpha_window": float(alpha_w), "reported_window": int(windows[at][0].index),
        "first_alarm_window": int(alarmed[0][0].index) if alarmed else None,
        "list": listing,
    }  # fmt: skip
    return DatasetDiagnosis(
        source, "fault" if alarmed else "healthy", dict(reported.detectors),
        list(reported.faults), reported.alpha_per_detector, int(n_samples), info,
        reported.series,
    )  # fmt: skip


def synthesized(model: Model, u: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The output a polynomial model gives from rest for inputs ``u`` and innovations ``e``:
    ``y_i = sum_j B_ij q^-nk / (A_i F_ij) u_j + C_i / (A_i D_i) e_i`` (offsets not applied)."""
    from scipy.signal import lfilter

    out = np.empty((u.shape[0], len(model.poly)))
    for i, b in enumerate(model.poly):
        y = lfilter(b.C, np.convolve(b.A, b.D), e[:, i])
        for j, (num, den, nk) in enumerate(zip(b.B, b.F, b.nk, strict=True)):
            if num.size:
                y += lfilter(np.concatenate([np.zeros(nk), num]), np.convolve(b.A, den), u[:, j])
        out[:, i] = y
    return out


def window_record(baseline: Model, read, w: Window, cfg: DiagnoseConfig, icfg: IdentifyConfig):
    """Window ``w`` of a record, its output's free response from the state at its start
    removed.

    The in-memory detectors start the baseline's filters at rest; a window cut from a running
    record starts elsewhere, and the free response from that state (seconds for a lightly
    damped mode) would read as a change. The baseline's prediction errors ``e`` are computed
    over the window with the samples before it (until the predictor's slowest free response has
    decayed by :data:`LEAD_DECAY`), and the window's output replaced by the one the baseline
    gives from rest for the window's inputs and those errors: its errors from rest are then
    ``e``, the errors of the whole record. Done in the coordinates the detectors use (the
    baseline's levels as in :func:`~sysdiag.diagnosis.diagnose.diagnose_dataset`); the first
    window, and baselines that decimate, prefilter or detrend, are used as read.

    Parameters
    ----------
    baseline : Model
        The baseline.
    read : callable
        ``read(start, stop) -> IOData``, raw samples of the record.
    w : Window
        The window.
    cfg : DiagnoseConfig
        ``offsets``.
    icfg : IdentifyConfig
        The baseline's preprocessing.

    Returns
    -------
    IOData
    """
    pre = icfg.preprocess
    data = read(w.start, w.stop)
    if w.start == 0 or pre.decimate > 1 or pre.prefilter is not None or pre.detrend:
        return data
    view, prepared, _ = prepare_record(baseline, data, pre, cfg.offsets)
    plain, dev, _ = deviations(view, prepared)
    lead = min(w.start, transient_length(plain, w.stop - w.start, True, decay=LEAD_DECAY))
    if lead <= 0:
        return data
    past = read(w.start - lead, w.start)
    su, sy = data.u[0] - dev.u[0], data.y[0] - dev.y[0]
    ext = IOData(np.concatenate([past.u, data.u]) - su, np.concatenate([past.y, data.y]) - sy,
                 data.ts, list(data.inputs), list(data.outputs))  # fmt: skip
    del past
    with np.errstate(all="ignore"):
        e = residuals(plain, ext, initial_state="zero")[lead:]
    del ext
    if not np.all(np.isfinite(e)):
        return data
    y_rest = synthesized(plain, dev.u, e)
    return IOData(data.u, data.y - (dev.y - y_rest), data.ts, list(data.inputs),
                  list(data.outputs), data.t0, dict(data.meta))  # fmt: skip


def record_levels(baseline: Model, cfg: DiagnoseConfig, icfg: IdentifyConfig, means):
    """The windows' config and baseline for ``offsets: record``: the record's own means
    removed from every window (``means()`` gives them, one pass), the windows then judged with
    ``offsets: none`` (see the module docstring). Other modes: unchanged, no means."""
    if cfg.offsets != "record" or icfg.preprocess.detrend:
        return cfg, None
    mu, my = means()
    return cfg.model_copy(update={"offsets": "none"}), (np.asarray(mu), np.asarray(my))


def diagnose_windowed(
    baseline: Model,
    record,
    cfg: DiagnoseConfig,
    icfg: IdentifyConfig,
    source: str = "dataset",
    window: int = WINDOW_SAMPLES,
) -> DatasetDiagnosis:
    """Diagnose a long record window by window.

    Parameters
    ----------
    baseline : Model
        Healthy polynomial model with covariance.
    record : IOData or RecordStream
        The raw record: in memory (windows are views) or a
        :class:`~sysdiag.artifacts.stream.RecordStream` (a window is read at a time).
    cfg : DiagnoseConfig
        Detectors and rates (``false_alarm_rate`` is the record's).
    icfg : IdentifyConfig
        How the baseline was identified.
    source : str
        Name of the record in the report.
    window : int
        Samples per window.

    Returns
    -------
    DatasetDiagnosis
        See :func:`combine_windows`.
    """
    in_memory = isinstance(record, IOData)
    n = record.n_samples
    plan = window_plan(n, window)
    alpha = float(cfg.false_alarm_rate)
    alpha_w = window_alpha(alpha, len(plan), cfg.split)
    wcfg, levels = record_levels(baseline, cfg, icfg, lambda: _means(record, in_memory))
    wcfg = wcfg.model_copy(update={"false_alarm_rate": alpha_w})
    decimate = icfg.preprocess.decimate
    done: list[tuple[Window, DatasetDiagnosis]] = []
    reported = None

    def read(start: int, stop: int) -> IOData:
        data = record.select(start, stop) if in_memory else record.read(start, stop)
        if levels is None:
            return data
        return IOData(data.u - levels[0], data.y - levels[1], data.ts, list(data.inputs),
                      list(data.outputs), data.t0, dict(data.meta))  # fmt: skip

    for w in plan:
        data = window_record(baseline, read, w, wcfg, icfg)
        dd = diagnose_dataset(baseline, data, wcfg, icfg, f"{source}[{w.start}:{w.stop}]")
        del data
        dd = shifted(dd, w.start, record.ts, decimate)
        if levels is not None:
            dd.info["offsets"] = {**(dd.info.get("offsets") or {}), "mode": "record",
                                  "u": levels[0].tolist(), "y": levels[1].tolist(),
                                  "note": RECORD_LEVELS_NOTE}  # fmt: skip
        if reported is None or _reports_better(dd, reported):
            # only the reported window keeps its series (the plots' arrays)
            done = [(ww, _without_series(d) if d is reported else d) for ww, d in done]
            reported = dd
            done.append((w, dd))
        else:
            done.append((w, _without_series(dd)))
    return combine_windows(source, done, n, alpha, alpha_w, window, reported)


def _reports_better(dd: DatasetDiagnosis, current: DatasetDiagnosis) -> bool:
    """Whether a later window replaces the reported one: the first alarmed window stays,
    else the smallest p-value."""
    if current.verdict == "fault":
        return False
    return dd.verdict == "fault" or _rank(dd) < _rank(current)


def _without_series(dd: DatasetDiagnosis) -> DatasetDiagnosis:
    return dd if not dd.series else replace(dd, series={})


def _means(record, in_memory: bool):
    if in_memory:
        return record.u.mean(axis=0), record.y.mean(axis=0)
    return record.means()


def diagnose_records(
    baseline: Model,
    records: list,
    cfg: DiagnoseConfig | None = None,
    envelope: dict | None = None,
    window: int = WINDOW_SAMPLES,
) -> Diagnosis:
    """Diagnose records of any length against one baseline.

    Records of one window (:func:`is_windowed` false) go to
    :func:`~sysdiag.diagnosis.diagnose.diagnose` together, as they always did; longer ones
    (in memory, or as a :class:`~sysdiag.artifacts.stream.RecordStream`) to
    :func:`diagnose_windowed`. The datasets keep the order of ``records``.

    Parameters
    ----------
    baseline : Model
        Healthy model with covariance.
    records : list of (str, IOData or RecordStream)
        ``(name, record)`` pairs (a stream must be longer than one window).
    cfg : DiagnoseConfig, optional
        Default :class:`DiagnoseConfig()`.
    envelope : dict, optional
        The baseline artifact's envelope.
    window : int
        Samples per window.

    Returns
    -------
    Diagnosis
    """
    cfg = cfg or DiagnoseConfig()
    short = [i for i, (_, r) in enumerate(records)
             if isinstance(r, IOData) and not is_windowed(r.n_samples, window)]  # fmt: skip
    diag = diagnose(baseline, [records[i] for i in short], cfg, envelope)
    out: list = [None] * len(records)
    for i, dd in zip(short, diag.datasets, strict=True):
        out[i] = dd
    icfg = refit_config(baseline, envelope)
    for i, (name, record) in enumerate(records):
        if out[i] is None:
            out[i] = diagnose_windowed(baseline, record, cfg, icfg, name, window)
    return Diagnosis(out, cfg.false_alarm_rate, diag.baseline)
