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
    maxima of log-likelihood-ratio CUSUMs (Wald's identity), ``C h^2 exp(-h)`` for the GLR of a
    two-parameter change; ``C`` is fitted at the empirical ``1 - TAIL_FRACTION`` quantile. The
    simulations are cached per record length within a process, drawn a block of records at a
    time from one seeded stream (the same values as one draw of all of them, so the same seed
    gives the same threshold, and memory stays at :data:`MC_BLOCK_SAMPLES` samples). Each
    simulated record's maximum comes from a compiled one-pass loop
    (:mod:`~sysdiag.diagnosis.null_kernels`, bit for bit the numpy forms' value): a null of 600
    records costs about its random draws (0.1-0.3 s where the numpy forms took 1-2.3 s). The
    nulls are also kept on disk (:mod:`~sysdiag.diagnosis.null_cache`), so that a new process
    (each ``sysdiag diagnose``, each fleet worker) reads them instead of simulating them.

    Records longer than :data:`NULL_MAX_SAMPLES` use the null of that length, scaled: the
    CUSUM's maximum over ``m`` post-warm-up samples has ``P(M > h) ~ m K exp(-h)`` (its excursions
    above a high level are rare and independent), so the threshold and the p-value move by
    ``log(m / m_sim)``; the GLR runs on a grid of :data:`GLR_MAX_BLOCKS` blocks with a shortest
    segment that is the same fraction of the record, so in block units the long record's
    statistic is the simulated one's (Gaussian block sums; the finite-sample bias of a segment
    variance is below a percent at a hundred samples per block) and its null is used as it is.
    The null's memory and time then do not grow with the record. The GLR's ``h^2`` (not the
    ``h`` of a scan over the change time alone) is that of a scan over two free times, the
    change ``j`` and the end ``k``: ``G(j, k)`` is a two-parameter likelihood ratio over a
    two-dimensional index set. With ``h exp(-h)`` the 0.17 % threshold of 146- and 296-sample
    records was exceeded by 0.29 and 0.35 % of 20 000 white records; with ``h^2 exp(-h)`` by
    0.20 and 0.18 %.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from sysdiag.diagnosis.null_cache import cached_null
from sysdiag.diagnosis.null_kernels import null_kernels
from sysdiag.diagnosis.residuals import Residuals, tail_p, tail_threshold
from sysdiag.diagnosis.types import DetectorResult
from sysdiag.stats.multiple import alpha_split

#: Largest number of blocks of the GLR grid.
GLR_MAX_BLOCKS = 200
#: Smallest warm-up / segment in samples, whatever the fraction.
MIN_SEGMENT_SAMPLES = 20
#: Simulated records processed at once (at most).
MC_CHUNK = 20
#: Samples of simulated records held at once: fewer records per block for long ones.
MC_BLOCK_SAMPLES = 1_000_000
#: Longest simulated null record; longer records scale its null (see the module docstring).
NULL_MAX_SAMPLES = 20_000
#: Simulated records per GLR batch (the surface is blocks x blocks per record).
GLR_CHUNK = 8
#: Name in the report of each tail law of :func:`~sysdiag.diagnosis.residuals.tail_threshold`.
TAIL_NAMES = {"exp": "exponential", "xexp": "x exp(-x)", "x2exp": "x^2 exp(-x)"}
#: Tail law of the GLR's record maximum (see the module docstring).
GLR_TAIL = "x2exp"


def min_segment(n: int, fraction: float) -> int:
    """Warm-up and shortest segment in samples."""
    return int(max(MIN_SEGMENT_SAMPLES, math.ceil(fraction * n)))


def _monte_carlo_result(
    name: str, stat: float, thr: float, alpha: float, null_s: np.ndarray, shape: str, ny: int,
    times: tuple[float | None, float | None], details: dict, shift: float = 0.0,
) -> DetectorResult:  # fmt: skip
    """A change detector's result against its simulated null: the p-value from the tail law,
    times the outputs (the largest statistic over ``ny`` of them was taken); ``times`` are the
    alarm and change times; ``shift`` carries a shorter simulated null to the record's length."""
    p = tail_p(stat - shift, null_s, shape) * ny
    null_mean = float(null_s.mean()) + shift
    details = {**details, "null_runs": int(null_s.size), "null_mean": null_mean}
    return DetectorResult(
        name, stat, thr, bool(stat > thr), alpha, min(1.0, p),
        method=f"Monte Carlo null (white Gaussian residuals), {TAIL_NAMES[shape]} tail",
        alarm_time=times[0], change_time=times[1], details=details,
    )  # fmt: skip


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


def white_records(seed: int, runs: int, n: int, rows: int):
    """``runs`` white Gaussian records of ``n`` samples from one seeded stream, ``rows`` at a
    time (together the same values as ``default_rng(seed).standard_normal((runs, n))``)."""
    rng = np.random.default_rng(seed)
    rows = max(1, min(rows, MC_BLOCK_SAMPLES // max(n, 1)))
    for start in range(0, runs, rows):
        yield rng.standard_normal((min(rows, runs - start), n))


def null_length(n: int) -> int:
    """Length of the simulated null records for a record of ``n`` samples."""
    return min(n, NULL_MAX_SAMPLES)


def _record_maxima(kernel, blocks, *args) -> np.ndarray:
    """The compiled ``kernel``'s record maxima over every block of simulated records."""
    out = []
    for block in blocks:
        m = np.empty(block.shape[0])
        kernel(block, *args, m)
        out.append(m)
    return np.concatenate(out)


@lru_cache(maxsize=32)
def _cusum_null(n: int, warm: int, rho: float, nu: float, runs: int, seed: int) -> np.ndarray:
    key = (n, warm, float(rho), float(nu), runs, seed)
    return cached_null("cusum", key, runs, lambda: _simulate_cusum_null(*key))


def _simulate_cusum_null(n: int, warm: int, rho: float, nu: float, runs: int, seed: int):
    kernels = null_kernels()
    if kernels is not None:
        blocks = white_records(seed, runs, n, runs)
        return np.sort(_record_maxima(kernels[0], blocks, warm, rho, nu))
    out = [cusum_paths(block, warm, rho, nu).max(axis=(0, 2))
           for block in white_records(seed, runs, n, MC_CHUNK)]  # fmt: skip
    return np.sort(np.concatenate(out))


def cusum_null(n: int, fraction: float, rho: float, nu: float, runs: int, seed: int):
    """The CUSUM's null maxima for a record of ``n`` samples and the log-shift that carries them
    to that length (0 up to :data:`NULL_MAX_SAMPLES`; see the module docstring)."""
    n_sim = null_length(n)
    warm, warm_sim = min_segment(n, fraction), min_segment(n_sim, fraction)
    null_s = _cusum_null(n_sim, warm_sim, rho, nu, runs, seed)
    return null_s, math.log((n - warm) / (n_sim - warm_sim))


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
    null_s, shift = cusum_null(
        n, cfg.change_min_segment, rho, nu, cfg.monte_carlo_runs, cfg.monte_carlo_seed
    )
    thr = tail_threshold(null_s, alpha_split(alpha, ny), "exp") + shift
    per_output = [cusum_paths(res.e[:, i][None, :], warm, rho, nu)[:, 0, :] for i in range(ny)]
    out = int(np.argmax([p.max() for p in per_output]))  # same null for every output
    paths = per_output[out]
    g = paths.max(axis=0)
    stat = float(g.max())
    alarm_time = change_time = None
    kind = None
    if stat > thr:
        k = int(np.argmax(g > thr))
        which = int(np.argmax(paths[:, k]))
        kind = ("variance increase", "mean increase", "mean decrease")[which]
        path = paths[which, : k + 1]
        zero = np.flatnonzero(path == 0.0)
        k0 = int(zero[-1]) + 1 if zero.size else 0
        alarm_time, change_time = float(res.time[warm + k]), float(res.time[warm + min(k0, k)])
    details = {"output": out, "warmup_samples": warm, "rho": rho, "nu": nu, "change": kind,
               "null_samples": null_length(n), "null_shift": shift}  # fmt: skip
    result = _monte_carlo_result("cusum", stat, thr, alpha, null_s, "exp", ny,
                                 (alarm_time, change_time), details, shift)  # fmt: skip
    return result, {"time": res.time[warm:], "statistic": g, "threshold": thr}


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
    key = (n, seg, runs, seed, GLR_MAX_BLOCKS)
    return cached_null("glr", key, runs, lambda: _simulate_glr_null(n, seg, runs, seed))


def _simulate_glr_null(n: int, seg: int, runs: int, seed: int) -> np.ndarray:
    edges = _grid(n)
    kernels = null_kernels()
    if kernels is not None:
        blocks = white_records(seed + 1, runs, n, runs)
        return np.sort(_record_maxima(kernels[1], blocks, edges, float(seg)))
    out = [glr_surface(block, edges, seg).max(axis=(1, 2))
           for block in white_records(seed + 1, runs, n, GLR_CHUNK)]  # fmt: skip
    return np.sort(np.concatenate(out))


def glr_null(n: int, fraction: float, runs: int, seed: int) -> np.ndarray:
    """The GLR's null maxima for a record of ``n`` samples (simulated at
    :func:`null_length`, used as they are: see the module docstring)."""
    n_sim = null_length(n)
    return _glr_null(n_sim, min_segment(n_sim, fraction), runs, seed)


def glr_test(res: Residuals, alpha: float, cfg) -> tuple[DetectorResult, dict]:
    """Sequential GLR of a change in residual mean and variance at an unknown time.

    Parameters and returns as :func:`cusum_test` (the series is per block edge).
    """
    n, ny = res.e.shape
    seg = min_segment(n, cfg.change_min_segment)
    edges = _grid(n)
    null_s = glr_null(n, cfg.change_min_segment, cfg.monte_carlo_runs, cfg.monte_carlo_seed)
    thr = tail_threshold(null_s, alpha_split(alpha, ny), GLR_TAIL)
    surfaces = [glr_surface(res.e[:, i][None, :], edges, seg)[0] for i in range(ny)]
    out = int(np.argmax([s.max() for s in surfaces]))  # same null for every output
    g = surfaces[out]
    per_k = g.max(axis=0)
    stat = float(per_k.max())
    alarm_time = change_time = None
    if stat > thr:
        k = int(np.argmax(per_k > thr))
        alarm_time = float(res.time[edges[k] - 1])
        j = int(np.argmax(g[:, -1]))
        change_time = float(res.time[min(edges[j], n - 1)])
    stat_series = np.where(np.isfinite(per_k), per_k, 0.0)
    details = {"output": out, "min_segment_samples": seg, "blocks": int(edges.size - 1),
               "null_samples": null_length(n)}  # fmt: skip
    result = _monte_carlo_result("glr", stat, thr, alpha, null_s, GLR_TAIL, ny,
                                 (alarm_time, change_time), details)  # fmt: skip
    t_edges = res.time[np.clip(edges - 1, 0, n - 1)]
    return result, {"time": t_edges, "statistic": stat_series, "threshold": thr}
