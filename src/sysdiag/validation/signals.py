"""Signal-level validation: fit of the simulated and predicted output, PSD peaks, coherence.

* Fit: the NRMSE fit ``100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` and the RMS error in output
  units, of the free-run simulation and of the k-step prediction, each scored from its first
  valid sample (:mod:`sysdiag.model.simulate`), with ``validate.initial_state`` (by default
  the initial state estimated from the record's output). Beside them, always, the benchmark
  protocol's free-run figures (``benchmark``): simulated from a zero initial state and scored
  after the model's transient (until its slowest mode has decayed by ``DISCARD_DECAY``, at most
  ``MAX_TRANSIENT_SHARE`` of the record, as the automatic mode scores held-out data). The two
  can differ by far: an initial state fitted to the output absorbs a slow error (on a
  closed-loop record it turned a 227 mm free-run error into 5.8 mm).
* PSD: Welch estimates (Hann window, segments of ``N / PSD_SEGMENT_DIVISOR`` samples at 50 %
  overlap, about four averages) of the measured and the simulated output. Peaks are local maxima
  at least ``PEAK_PROMINENCE_DB`` above their surroundings (about three standard deviations of
  a four-average Welch estimate in dB, so that its random ripple is not taken for modes) and
  within ``PEAK_RANGE_DB`` of the largest value; the ``psd_peaks`` most prominent of the data
  (listed most prominent first) are matched with the model's when their frequencies differ by
  at most ``peak_match_tolerance`` relative (never less than one frequency bin, the resolution
  of the estimate).
* Coherence: :func:`sysdiag.frequency.spectral_estimate` (H1, Welch with its default
  segments) gives the input-output coherence; it is judged over the excited band, the
  frequencies where the input's auto-spectrum is within ``INPUT_BAND_DB`` of its peak
  (elsewhere a low coherence only says there was no excitation). The ranges where it drops
  below the threshold are listed, in the excited band and over the whole axis.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from sysdiag.data import IOData
from sysdiag.identify.auto_score import MAX_TRANSIENT_SHARE
from sysdiag.identify.criteria import nrmse_fit
from sysdiag.model.simulate import (
    DISCARD_DECAY,
    evaluation_start,
    predict,
    prediction_start,
    simulate,
    transient_length,
)
from sysdiag.model.types import Model

#: What each ``initial_state`` means, as the table and the artifact label the figures.
INITIAL_STATE_LABELS = {
    "estimate": "initial state estimated from the output",
    "zero": "zero initial state",
    "discard": "zero initial state, transient discarded",
}
BENCHMARK_LABEL = "benchmark: zero initial state, transient discarded"

PSD_SEGMENT_DIVISOR = 2.5
MIN_PSD_SEGMENT = 16
PEAK_PROMINENCE_DB = 6.0
PEAK_RANGE_DB = 30.0
INPUT_BAND_DB = 20.0
#: Smallest number of samples the spectral checks need.
MIN_SPECTRAL_SAMPLES = 32
#: A simulation whose RMS about the record's mean exceeds this many times the record's own has
#: diverged (an unstable model: its fit is meaningless, however large and negative).
DIVERGENCE_RATIO = 1e3


def fit_metrics(model: Model, data: IOData, cfg) -> dict:
    """Simulation and k-step prediction fit of every output.

    Returns
    -------
    dict
        ``horizon``, ``initial_state`` and its ``simulation_label``, ``simulation_start``,
        ``prediction_start``, per output lists ``simulation_diverged`` (see
        ``DIVERGENCE_RATIO``), ``simulation_percent``, ``prediction_percent``,
        ``rms_simulation``, ``rms_prediction`` (None where not finite), ``output_units``,
        ``output_names``; ``benchmark`` (:func:`benchmark_metrics`); and the (non-serialised)
        series ``y_sim`` and ``y_pred`` under ``"_series"``.
    """
    n = data.n_samples
    with np.errstate(all="ignore"):  # an unstable model overflows: judged below, not warned
        y_sim = simulate(model, data, initial_state=cfg.initial_state)
        s0 = evaluation_start(model, cfg.initial_state, cfg.discard_samples, n)
        y_pred = predict(model, data, cfg.horizon, cfg.initial_state, cfg.discard_samples)
        p0 = prediction_start(model, cfg.initial_state, cfg.discard_samples, n)
        sim_fit = nrmse_fit(data.y[s0:], y_sim[s0:])
        pred_fit = nrmse_fit(data.y[p0:], y_pred[p0:])
        rms_sim = np.sqrt(np.mean((data.y[s0:] - y_sim[s0:]) ** 2, axis=0))
        rms_pred = np.sqrt(np.mean((data.y[p0:] - y_pred[p0:]) ** 2, axis=0))
        diverged = _diverged(data.y[s0:], y_sim[s0:])
    return {
        "horizon": int(cfg.horizon),
        "initial_state": cfg.initial_state,
        "simulation_label": INITIAL_STATE_LABELS[cfg.initial_state],
        "benchmark": benchmark_metrics(model, data, cfg.discard_samples),
        "simulation_start": s0,
        "prediction_start": p0,
        "simulation_diverged": diverged,
        "simulation_percent": [_finite(v) for v in sim_fit],
        "prediction_percent": [_finite(v) for v in pred_fit],
        "rms_simulation": [_finite(v) for v in rms_sim],
        "rms_prediction": [_finite(v) for v in rms_pred],
        "output_units": [c.unit for c in data.outputs],
        "output_names": [c.name for c in data.outputs],
        "_series": {"y_sim": y_sim, "y_pred": y_pred},
    }


def benchmark_metrics(model: Model, data: IOData, discard_samples: int = 0) -> dict:
    """Free-run RMS and fit from a zero initial state, the model's transient discarded.

    Parameters
    ----------
    model : Model
        The model (its offsets applied).
    data : IOData
        The record.
    discard_samples : int
        Least number of samples dropped.

    Returns
    -------
    dict
        ``label``, ``initial_state`` (``"zero"``), ``discarded_samples`` (the transient: until
        the slowest mode has decayed by ``DISCARD_DECAY``, at most ``MAX_TRANSIENT_SHARE`` of
        the record), per output ``rms_simulation`` and ``simulation_percent`` (None where not
        finite).
    """
    n = data.n_samples
    with np.errstate(all="ignore"):
        y_sim = simulate(model, data.u, initial_state="zero")
        k = min(transient_length(model, n, predictor=False, decay=DISCARD_DECAY),
                int(MAX_TRANSIENT_SHARE * n))  # fmt: skip
        k = min(max(k, discard_samples), n - 1)
        rms = np.sqrt(np.mean((data.y[k:] - y_sim[k:]) ** 2, axis=0))
        fit = nrmse_fit(data.y[k:], y_sim[k:])
    return {
        "label": BENCHMARK_LABEL,
        "initial_state": "zero",
        "discarded_samples": int(k),
        "rms_simulation": [_finite(v) for v in rms],
        "simulation_percent": [_finite(v) for v in np.atleast_1d(fit)],
    }


def _finite(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def _diverged(y: np.ndarray, y_sim: np.ndarray) -> list[bool]:
    """Per output: the simulation is not finite, or its RMS about the record's mean exceeds
    ``DIVERGENCE_RATIO`` times the record's own."""
    mean = np.mean(y, axis=0)
    rms_y = np.sqrt(np.mean((y - mean) ** 2, axis=0))
    rms_sim = np.sqrt(np.mean((y_sim - mean) ** 2, axis=0))
    finite = np.all(np.isfinite(y_sim), axis=0) & np.isfinite(rms_sim)
    grown = rms_sim > DIVERGENCE_RATIO * rms_y
    return [bool(not f or g) for f, g in zip(finite, grown, strict=True)]


def psd_comparison(y: np.ndarray, y_sim: np.ndarray, ts: float, cfg) -> dict:
    """Welch PSD of one measured and simulated output, their peaks and the matching.

    Returns
    -------
    dict
        ``data_peaks_hz``, ``model_peaks_hz``, ``matched`` (pairs ``[f_data, f_model]``),
        ``unmatched_hz`` (data peaks without a model peak), ``match_fraction`` (1 when the data
        have no peak), ``resolution_hz``, ``mean_abs_db_difference`` (over the bins within
        ``PEAK_RANGE_DB`` of the data's peak); ``"_series"``: ``freq_hz``, ``psd_data``,
        ``psd_model``.
    """
    ok = np.isfinite(y) & np.isfinite(y_sim)
    y, y_sim = y[ok], y_sim[ok]
    if y.size < MIN_SPECTRAL_SAMPLES:
        return {"skipped": f"{y.size} samples are too few for a PSD"}
    nperseg = psd_segment(y.size)
    f, p_data = signal.welch(y, fs=1.0 / ts, nperseg=nperseg)
    _, p_model = signal.welch(y_sim, fs=1.0 / ts, nperseg=nperseg)
    return psd_match(f[1:], p_data[1:], p_model[1:], cfg)


def psd_segment(n: int) -> int:
    """Welch segment of the PSD comparison: ``N / PSD_SEGMENT_DIVISOR`` samples."""
    return min(n, max(MIN_PSD_SEGMENT, int(n // PSD_SEGMENT_DIVISOR)))


def psd_match(f: np.ndarray, p_data: np.ndarray, p_model: np.ndarray, cfg) -> dict:
    """The peaks of the measured and simulated PSDs (0 Hz dropped) and their matching: the
    result of :func:`psd_comparison`."""
    df = float(f[1] - f[0]) if f.size > 1 else float(f[0])
    data_db, model_db = _db(p_data), _db(p_model)
    peaks_d = _peaks(f, data_db, cfg.psd_peaks)
    peaks_m = _peaks(f, model_db, max(cfg.psd_peaks, 2 * len(peaks_d)))
    matched, unmatched = [], []
    for fd in peaks_d:
        tol = max(cfg.peak_match_tolerance * fd, df)
        close = [fm for fm in peaks_m if abs(fm - fd) <= tol]
        if close:
            matched.append([fd, min(close, key=lambda fm: abs(fm - fd))])
        else:
            unmatched.append(fd)
    band = data_db >= np.max(data_db) - PEAK_RANGE_DB
    return {
        "data_peaks_hz": peaks_d,
        "model_peaks_hz": peaks_m[: cfg.psd_peaks],
        "matched": matched,
        "unmatched_hz": unmatched,
        "match_fraction": len(matched) / len(peaks_d) if peaks_d else 1.0,
        "resolution_hz": df,
        "mean_abs_db_difference": float(np.mean(np.abs(data_db[band] - model_db[band]))),
        "_series": {"freq_hz": f, "psd_data": p_data, "psd_model": p_model},
    }


def _db(p: np.ndarray) -> np.ndarray:
    floor = np.max(p) * 1e-30 if np.max(p) > 0 else 1e-300
    return 10.0 * np.log10(np.maximum(p, floor))


def _peaks(f: np.ndarray, p_db: np.ndarray, count: int) -> list[float]:
    """The ``count`` most prominent peaks (most prominent first)."""
    idx, props = signal.find_peaks(p_db, prominence=PEAK_PROMINENCE_DB)
    top = np.max(p_db) - PEAK_RANGE_DB
    keep = [(i, pr) for i, pr in zip(idx, props["prominences"], strict=True) if p_db[i] >= top]
    keep.sort(key=lambda ip: -ip[1])
    return [float(f[i]) for i, _ in keep[:count]]


def coherence_check(data: IOData, threshold: float) -> dict:
    """Input-output coherence of every pair, judged over the excited band.

    Returns
    -------
    dict
        ``pairs``: per ``"output/input"`` the ``min_in_band``, ``excited_band_hz`` (ranges),
        ``below_in_band_hz`` and ``below_hz`` (ranges where the coherence is below the
        threshold); ``"_series"``: ``freq_hz`` and the coherence ``(n, ny, nu)``.
    """
    if data.n_samples < MIN_SPECTRAL_SAMPLES:
        return {"skipped": f"{data.n_samples} samples are too few for a coherence estimate"}
    from sysdiag.frequency import spectral_estimate

    fr = spectral_estimate(data, "h1")
    f = fr.freq_hz
    nperseg = int(fr.info.get("nperseg", max(MIN_PSD_SEGMENT, data.n_samples // 4)))
    puus = []
    for j in range(len(data.inputs)):
        fu, puu = signal.welch(data.u[:, j], fs=1.0 / data.ts, nperseg=nperseg)
        puus.append(np.interp(f, fu, puu))
    return coherence_summary(fr, puus, data.inputs, data.outputs, threshold)


def coherence_summary(fr, puus: list[np.ndarray], inputs, outputs, threshold: float) -> dict:
    """:func:`coherence_check`'s result from the H1 estimate ``fr`` and each input's PSD on
    its frequencies (``puus``)."""
    coh = fr.coherence
    f = fr.freq_hz
    pairs = {}
    for j, cin in enumerate(inputs):
        puu = puus[j]
        excited = puu >= np.max(puu) * 10 ** (-INPUT_BAND_DB / 10.0) if np.max(puu) > 0 else f < 0
        for i, cout in enumerate(outputs):
            c = coh[:, i, j]
            below = c < threshold
            pairs[f"{cout.name}/{cin.name}"] = {
                "min_in_band": float(np.min(c[excited])) if np.any(excited) else None,
                "mean_in_band": float(np.mean(c[excited])) if np.any(excited) else None,
                "excited_band_hz": ranges(f, excited),
                "below_in_band_hz": ranges(f, below & excited),
                "below_hz": ranges(f, below),
            }
    return {"threshold": threshold, "pairs": pairs, "_series": {"freq_hz": f, "coherence": coh}}


def ranges(f: np.ndarray, mask: np.ndarray) -> list[list[float]]:
    """``[f_first, f_last]`` of each run of consecutive True values of ``mask``."""
    out, start = [], None
    for i, m in enumerate(mask):
        if m and start is None:
            start = i
        if not m and start is not None:
            out.append([float(f[start]), float(f[i - 1])])
            start = None
    if start is not None:
        out.append([float(f[start]), float(f[len(mask) - 1])])
    return out
