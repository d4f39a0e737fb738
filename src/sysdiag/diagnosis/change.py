"""Change detection inside a record: CUSUM and GLR on the baseline model's residuals.

Both are self-referenced: they compare the record with itself, so they do not depend on the
record's noise level (which differs between records) and do not react to a fault present from
the first sample (the whole-record tests see that one).

CUSUM
    Self-starting: each residual is divided by the RMS of all residuals before it,
    ``z_t = e_t / s_{t-1}`` (after a warm-up of ``change_min_segment`` of the record). Three
    Page CUSUMs of log-likelihood ratios run on ``z``: a variance increase to ``rho``
    (``l = ((1 - 1/rho) z^2 - log rho) / 2``) and a mean shift of ``+-nu``
    (``l = +-nu z - nu^2 / 2``); ``g_t = S_t - min_{s <= t} S_s`` with ``S`` the cumulative
    sum. The statistic is the largest ``g`` over the three and the record; the alarm time is
    the first crossing, the change time the last minimum of ``S`` before it.
GLR
    The generalised likelihood ratio of a change in mean and variance at an unknown time ``j``,
    evaluated sequentially: at every time ``k``
    ``G(j, k) = (k log v(0, k) - j log v(0, j) - (k - j) log v(j, k)) / 2`` (``v`` the
    maximum-likelihood variance of a segment about its own mean), maximised over ``j`` with
    both segments at least ``change_min_segment`` long. ``j`` and ``k`` run over a grid of at
    most ``GLR_MAX_BLOCKS`` blocks (the alarm time resolution is one block). The statistic is
    the largest ``G`` of the record, the alarm the first ``k`` above the threshold, the change
    time the maximising ``j`` of the whole record.

Thresholds
    Set from the null distribution of the statistic's record maximum for white Gaussian
    residuals of the same length, simulated (``monte_carlo_runs`` records, fixed seed) and
    extrapolated into the tail with the theoretical tail shape: ``P(M > h) = C exp(-h)`` for
    maxima of log-likelihood-ratio CUSUMs (Wald's identity), ``C h exp(-h)`` for the GLR of a
    two-parameter change; ``C`` is fitted at the empirical ``1 - TAIL_FRACTION`` quantile. The
    simulations are cached per record length within a process.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from sysdiag.diagnosis.residuals import Residuals, tail_p, tail_threshold
from sysdiag.diagnosis.types import DetectorResult

#: Largest number of blocks of the GLR grid.
GLR_MAX_BLOCKS = 200
#: Smallest warm-up / segment in samples, whatever the fraction.
MIN_SEGMENT_SAMPLES = 20
#: Simulated records processed at once.
MC_CHUNK = 50
#: Simulated records per GLR batch (the surface is blocks x blocks per record).
GLR_CHUNK = 8


def _split(alpha: float, parts: int) -> float:
    return 1.0 - (1.0 - alpha) ** (1.0 / max(parts, 1))


def min_segment(n: int, fraction: float) -> int:
    """Warm-up and shortest segment in samples."""
    return int(max(MIN_SEGMENT_SAMPLES, math.ceil(fraction * n)))


# --- CUSUM ----------------------------------------------------------------------------------


def cusum_paths(e: np.ndarray, warm: int, rho: float, nu: float) -> np.ndarray:
    """The three CUSUM paths of residual records.

    Parameters
    ----------
    e : ndarray, shape (R, n)
        Residual records (one per row).
    warm : int
        Samples used only to start the running scale.
    rho, nu : float
        Design variance ratio and mean shift.

    Returns
    -------
    ndarray, shape (3, R, n - warm)
        ``g`` of the variance, mean-up and mean-down CUSUMs from sample ``warm`` on.
    """
    e = np.atleast_2d(e)
    csum = np.cumsum(e * e, axis=1)
    count = np.arange(1, e.shape[1] + 1)
    prev = csum[:, warm - 1 : -1] / count[warm - 1 : -1]
    with np.errstate(divide="ignore", invalid="ignore"):
        z = e[:, warm:] / np.sqrt(prev)
    z = np.nan_to_num(z, nan=0.0, posinf=0.0, neginf=0.0)
    incs = (
        0.5 * ((1.0 - 1.0 / rho) * z * z - math.log(rho)),
        nu * z - 0.5 * nu * nu,
        -nu * z - 0.5 * nu * nu,
    )
    out = np.empty((3, *z.shape))
    for i, inc in enumerate(incs):
        s = np.cumsum(inc, axis=1)
        out[i] = s - np.minimum(np.minimum.accumulate(s, axis=1), 0.0)
    return out


@lru_cache(maxsize=32)
def _cusum_null(n: int, warm: int, rho: float, nu: float, runs: int, seed: int) -> np.ndarray:
    return _cusum_maxima(np.random.default_rng(seed).standard_normal((runs, n)), warm, rho, nu)


def _cusum_maxima(records: np.ndarray, warm: int, rho: float, nu: float) -> np.ndarray:
    out = [cusum_paths(records[i : i + MC_CHUNK], warm, rho, nu).max(axis=(0, 2))
           for i in range(0, records.shape[0], MC_CHUNK)]  # fmt: skip
    return np.sort(np.concatenate(out))


def cusum_test(res: Residuals, alpha: float, cfg) -> tuple[DetectorResult, dict]:
    """Self-starting CUSUM of the residuals (variance up, mean up and down).

    Parameters
    ----------
    res : Residuals
        Baseline prediction errors on the record.
    alpha : float
        This detector's false-alarm rate (split over the outputs).
    cfg : DiagnoseConfig
        ``cusum_variance_ratio``, ``cusum_mean_shift``, ``change_min_segment``,
        ``monte_carlo_runs``, ``monte_carlo_seed``.

    Returns
    -------
    DetectorResult
    dict
        Series for the plot: ``time`` and ``statistic`` (largest ``g`` over the CUSUMs).
    """
    n, ny = res.e.shape
    warm = min_segment(n, cfg.change_min_segment)
    rho, nu = float(cfg.cusum_variance_ratio), float(cfg.cusum_mean_shift)
    a = _split(alpha, ny)
    best, series = None, None
    for i in range(ny):
        sample = _cusum_null(n, warm, rho, nu, cfg.monte_carlo_runs, cfg.monte_carlo_seed)
        thr_i = tail_threshold(sample, a, "exp")
        paths = cusum_paths(res.e[:, i][None, :], warm, rho, nu)[:, 0, :]
        g = paths.max(axis=0)
        stat = float(g.max())
        if best is None or stat / thr_i > best[0] / best[4]:
            best = (stat, i, paths, g, thr_i, sample)
            series = {"time": res.time[warm:], "statistic": g}
    stat, out, paths, g, thr, null_s = best
    alarm = stat > thr
    alarm_time = change_time = None
    kind = None
    if alarm:
        k = int(np.argmax(g > thr))
        which = int(np.argmax(paths[:, k]))
        kind = ("variance increase", "mean increase", "mean decrease")[which]
        path = paths[which, : k + 1]
        zero = np.flatnonzero(path == 0.0)
        k0 = int(zero[-1]) + 1 if zero.size else 0
        alarm_time, change_time = float(res.time[warm + k]), float(res.time[warm + min(k0, k)])
    p = tail_p(stat, null_s, "exp") * ny
    details = {"output": out, "warmup_samples": warm, "rho": rho, "nu": nu, "change": kind,
               "null_runs": int(null_s.size), "null_mean": float(null_s.mean())}  # fmt: skip
    result = DetectorResult(
        "cusum", stat, thr, alarm, alpha, min(1.0, p),
        method="Monte Carlo null (white Gaussian residuals), exponential tail",
        alarm_time=alarm_time, change_time=change_time, details=details,
    )  # fmt: skip
    return result, {**series, "threshold": thr}


# --- GLR --------------------------------------------------------------------------------------


def _grid(n: int) -> np.ndarray:
    size = max(1, math.ceil(n / GLR_MAX_BLOCKS))
    return np.unique(np.concatenate([np.arange(0, n, size), [n]]))


def glr_surface(e: np.ndarray, edges: np.ndarray, seg: int) -> np.ndarray:
    """``G(j, k)`` over block edges for residual records.

    Parameters
    ----------
    e : ndarray, shape (R, n)
    edges : ndarray
        Block edges (sample counts, from 0 to n).
    seg : int
        Shortest segment in samples.

    Returns
    -------
    ndarray, shape (R, B + 1, B + 1)
        ``G[j, k]`` for edge indices ``j < k`` (``-inf`` where a segment is too short).
    """
    e = np.atleast_2d(e)
    zero = np.zeros((e.shape[0], 1))
    s1 = np.concatenate([zero, np.cumsum(e, axis=1)], axis=1)[:, edges]
    s2 = np.concatenate([zero, np.cumsum(e * e, axis=1)], axis=1)[:, edges]
    c = edges.astype(float)
    cj, ck = c[:, None], c[None, :]
    valid = (cj >= seg) & (ck - cj >= seg)
    with np.errstate(divide="ignore", invalid="ignore"):
        v0 = (s2 - s1 * s1 / np.where(c > 0, c, 1.0)) / np.where(c > 0, c, 1.0)
        l0 = c * np.log(np.maximum(v0, 1e-300))
        n_jk = np.where(valid, ck - cj, 1.0)
        d1 = s1[:, None, :] - s1[:, :, None]
        d2 = s2[:, None, :] - s2[:, :, None]
        vjk = (d2 - d1 * d1 / n_jk) / n_jk
        g = 0.5 * (l0[:, None, :] - l0[:, :, None] - n_jk * np.log(np.maximum(vjk, 1e-300)))
    return np.where(valid[None], g, -np.inf)


@lru_cache(maxsize=32)
def _glr_null(n: int, seg: int, runs: int, seed: int) -> np.ndarray:
    records = np.random.default_rng(seed + 1).standard_normal((runs, n))
    return _glr_maxima(records, _grid(n), seg)


def _glr_maxima(records: np.ndarray, edges: np.ndarray, seg: int) -> np.ndarray:
    out = [glr_surface(records[i : i + GLR_CHUNK], edges, seg).max(axis=(1, 2))
           for i in range(0, records.shape[0], GLR_CHUNK)]  # fmt: skip
    return np.sort(np.concatenate(out))


def glr_test(res: Residuals, alpha: float, cfg) -> tuple[DetectorResult, dict]:
    """Sequential GLR of a change in residual mean and variance at an unknown time.

    Parameters and returns as :func:`cusum_test` (the series is per block edge).
    """
    n, ny = res.e.shape
    seg = min_segment(n, cfg.change_min_segment)
    edges = _grid(n)
    a = _split(alpha, ny)
    best = None
    for i in range(ny):
        sample = _glr_null(n, seg, cfg.monte_carlo_runs, cfg.monte_carlo_seed)
        thr_i = tail_threshold(sample, a, "xexp")
        g = glr_surface(res.e[:, i][None, :], edges, seg)[0]
        per_k = g.max(axis=0)
        stat = float(per_k.max())
        if best is None or stat / thr_i > best[0] / best[4]:
            best = (stat, i, g, per_k, thr_i, sample)
    stat, out, g, per_k, thr, null_s = best
    alarm = bool(stat > thr)
    alarm_time = change_time = None
    if alarm:
        k = int(np.argmax(per_k > thr))
        alarm_time = float(res.time[edges[k] - 1])
        j = int(np.argmax(g[:, -1]))
        change_time = float(res.time[min(edges[j], n - 1)])
    stat_series = np.where(np.isfinite(per_k), per_k, 0.0)
    p = tail_p(stat, null_s, "xexp") * ny
    details = {"output": out, "min_segment_samples": seg, "blocks": int(edges.size - 1),
               "null_runs": int(null_s.size), "null_mean": float(null_s.mean())}  # fmt: skip
    result = DetectorResult(
        "glr", stat, thr, alarm, alpha, min(1.0, p),
        method="Monte Carlo null (white Gaussian residuals), x exp(-x) tail",
        alarm_time=alarm_time, change_time=change_time, details=details,
    )  # fmt: skip
    t_edges = res.time[np.clip(edges - 1, 0, n - 1)]
    return result, {"time": t_edges, "statistic": stat_series, "threshold": thr}
