"""Online detection: recursive estimation over the record and change detection on the trajectory.

Detection trajectory
    The recursive Gauss-Newton estimate of the parameter change from the baseline with
    exponential forgetting ``lambda`` (memory ``1 / (1 - lambda)`` samples)::

        R(t) = lambda R(t-1) + J_t^T J_t / s^2,   g(t) = lambda g(t-1) - J_t^T e_t / s^2,
        delta(t) = R(t)^-1 g(t),                  theta(t) = theta_0 + delta(t),

    with ``e`` the baseline's prediction errors, ``J = de/dtheta`` at the baseline and ``s^2``
    the record's residual variance: recursive least squares of the model linearised at the
    baseline. It is linear in the residuals, so for white Gaussian residuals ``delta(t)`` is
    Gaussian with the exact covariance ``R^-1 R_2 R^-1 + P_0`` (``R_2`` the same sum with
    ``lambda^2``, ``P_0`` the baseline's covariance for its own error), and the statistic
    ``chi2(t) = delta^T Cov^-1 delta`` is ``chi^2(d)`` at every sample.
Threshold
    The record maximum of ``chi2(t)`` after the warm-up, simulated under the null with the
    record's own ``J`` (``ONLINE_NULL_RUNS`` white Gaussian residual records and baseline
    errors, fixed seed) and extrapolated with the chi-square tail ``C x^(d/2) exp(-x/2)``.
Alarm, change time, before and after
    The alarm is the first sample above the threshold; the change time the last sample before
    it at which ``chi2`` was at its null mean ``d``. With ``online.track`` the record also runs
    through the recursive estimator of the baseline's structure (RPEM for an output-error
    baseline, which tracks the natural frequency without the bias RLS has under white output
    noise; RLS for ARX) started at the baseline: that trajectory (and its SDOF parameters) is
    the one plotted, and its means before the change and after the alarm are the parameters
    before and after. Without it the detection trajectory is used.
Memory
    Nothing of size ``(N, d, d)`` or ``(runs, N)`` is held: the trajectory, its null and the
    change-time search walk the record in blocks of :data:`ONLINE_BLOCK_SAMPLES` samples,
    carrying the filter states, running sums and record maxima from block to block (the sums
    continue the cumulative sums of a one-block pass in the same order, so the data trajectory
    is the one of a single pass to the last bit). What the output needs is kept: the record
    maxima of the null, the statistic's maximum, and the plotted series decimated to at most
    :data:`ONLINE_SERIES_POINTS` points (every sample for records below twice that); the alarm,
    change time and the means before and after come from further block passes over the record.
    A record of up to one block draws the null's random numbers in the order of earlier
    versions (identical thresholds); a longer one draws them block by block from the same
    seeded stream (a different, equally valid Monte Carlo draw; the same seed gives the same
    threshold).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from sysdiag.diagnosis.param_change import sdof_arrays
from sysdiag.diagnosis.residuals import (
    error_jacobian,
    prediction_errors,
    psd_sqrt,
    tail_threshold,
)
from sysdiag.diagnosis.types import DetectorResult
from sysdiag.errors import ConfigError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.model.types import Model

#: Shortest warm-up, in memories.
WARMUP_MEMORIES = 3
#: Memories after the alarm before the "after" mean starts.
SETTLE_MEMORIES = 3
#: Null simulations of the threshold (simulated ONLINE_CHUNK runs at a time, a block of samples
#: at a time), over which the tail law is fitted.
ONLINE_NULL_RUNS = 200
ONLINE_CHUNK = 25
SDOF_FEATURES = ("m", "k", "c", "fn_hz", "zeta")
#: Samples of a block of the trajectory and null passes: bounds the ``(block, d, d)`` arrays of
#: the trajectory and the ``(ONLINE_CHUNK, block, d)`` ones of the null (about 8 MB each for
#: five parameters; a 2^18-sample window with tracking peaked at 350 MB RSS with 2^14).
ONLINE_BLOCK_SAMPLES = 1 << 13
#: Points kept of the plotted series (the plots draw at most as many).
ONLINE_SERIES_POINTS = 20_000


def recursive_config(model: Model, forgetting: float) -> IdentifyConfig:
    """The recursive estimator matching the baseline's structure (for the tracked trajectory)."""
    o = model.poly[0].orders if model.poly is not None else None
    if o is not None and model.structure == "oe":
        return IdentifyConfig(
            structure="rls", rls_method="rpem", nb=o["nb"], nf=o["nf"], nk=o["nk"],
            forgetting=forgetting,
        )  # fmt: skip
    if o is not None and model.structure == "arx":
        return IdentifyConfig(
            structure="rls", rls_method="rls", na=o["na"], nb=o["nb"], nk=o["nk"],
            forgetting=forgetting,
        )  # fmt: skip
    raise ConfigError(
        f"online tracking needs an output-error or ARX baseline, not '{model.structure}'",
        hint="set diagnose.online.track: false to detect on the linearised trajectory only",
    )


def sdof_trajectory(theta: np.ndarray, model: Model, quantity: str) -> dict[str, np.ndarray]:
    """SDOF parameters along a trajectory of a one-input second-order model (rows = samples)."""
    block = model.poly[0]
    nb, nk = len(block.B[0]), block.nk[0]
    na = len(block.A) - 1
    rows = theta.shape[0]
    if na:  # ARX: theta = a, b; denominator A
        den = np.column_stack([np.ones(rows), theta[:, :na]])
        b = theta[:, na : na + nb]
    else:  # OE: theta = b, f
        b = theta[:, :nb]
        den = np.column_stack([np.ones(rows), theta[:, nb : nb + 2]])
    num = np.column_stack([np.zeros((rows, nk)), b])
    width = max(num.shape[1], 3)
    num = np.pad(num, ((0, 0), (0, width - num.shape[1])))
    den = np.pad(den, ((0, 0), (0, width - den.shape[1])))
    return sdof_arrays(num, den[:, :3], model.ts, quantity)


def _cumsum_from(carry: np.ndarray, x: np.ndarray, axis: int) -> np.ndarray:
    """Cumulative sum of ``x`` along ``axis`` continued from ``carry`` (the sum before ``x``):
    added in the order of one cumulative sum of the whole record, so the same to the last bit."""
    return np.cumsum(np.concatenate([np.expand_dims(carry, axis), x], axis=axis), axis=axis)[
        (slice(None),) * (axis % x.ndim) + (slice(1, None),)
    ]


def _information(jacs: list[np.ndarray], e: np.ndarray, s2w: np.ndarray, lo: int, hi: int):
    """Per-sample information ``J^T J / s^2`` (m, d, d) and score ``-J^T e / s^2`` (m, d) of
    rows ``lo:hi``."""
    d = jacs[0].shape[1]
    a = np.zeros((hi - lo, d, d))
    b = np.zeros((hi - lo, d))
    for i, jac in enumerate(jacs):
        rows = jac[lo:hi]
        a += rows[:, :, None] * rows[:, None, :] / s2w[i]
        b -= rows * (e[lo:hi, i] / s2w[i])[:, None]
    return a, b


def trajectory_blocks(
    model: Model, e: np.ndarray, jacs: list[np.ndarray], lam: float, warm: int,
    block: int = ONLINE_BLOCK_SAMPLES,
):  # fmt: skip
    """The detection trajectory from sample ``warm`` on, a block at a time.

    The residuals are scaled by their warm-up variance ``s_w^2``; the statistic's covariance
    is ``c(t) R^-1 R_2 R^-1 + P_0`` with ``c(t)`` the running mean square of the residuals
    relative to the warm-up's (self-starting: a change raises it only after it happened).

    Parameters
    ----------
    model : Model
        Baseline (its ``covariance`` is ``P_0``).
    e : ndarray, shape (n, ny)
        Baseline prediction errors.
    jacs : list of ndarray, shape (n, d)
        Their Jacobians, one per output.
    lam : float
        Forgetting factor.
    warm : int
        Warm-up samples (no trajectory before).
    block : int
        Samples per block.

    Yields
    ------
    dict
        ``index`` (trajectory index of the block's first row, sample ``warm + index``),
        ``delta`` (m, d), ``rinv`` (m, d, d), ``prec`` (m, d, d), ``chi2`` (m,), ``ratio``
        ``c(t)`` (m,); ``lo``, ``hi`` (the block's samples, warm-up included) and ``skip``
        (its warm-up rows, before ``index``).
    """
    n, d = e.shape[0], model.parameter_vector().size
    s2w = np.mean(e[:warm] ** 2, axis=0)
    zr, zr2 = np.zeros((1, d, d)), np.zeros((1, d, d))
    zg, e2 = np.zeros((1, d)), np.zeros(e.shape[1])
    for lo in range(0, n, block):
        hi = min(lo + block, n)
        a, b = _information(jacs, e, s2w, lo, hi)
        r, zr = lfilter([1.0], [1.0, -lam], a, axis=0, zi=zr)
        r2, zr2 = lfilter([1.0], [1.0, -lam * lam], a, axis=0, zi=zr2)
        g, zg = lfilter([1.0], [1.0, -lam], b, axis=0, zi=zg)
        csum = _cumsum_from(e2, e[lo:hi] ** 2, 0)
        e2 = csum[-1]
        skip = min(max(warm - lo, 0), hi - lo)
        if skip == hi - lo:  # all warm-up: only the states move on
            yield {
                "index": 0,
                "lo": lo,
                "hi": hi,
                "skip": skip,
                "delta": np.zeros((0, d)),
                "rinv": None,
                "prec": None,
                "chi2": np.zeros(0),
                "ratio": np.zeros(0),
            }
            continue
        count = np.arange(lo + 1, hi + 1)[:, None]
        ratio = np.mean((csum / count)[skip:] / s2w, axis=-1)
        rinv = np.linalg.inv(r[skip:])
        delta = np.einsum("tij,tj->ti", rinv, g[skip:])
        cov = ratio[:, None, None] * (rinv @ r2[skip:] @ np.swapaxes(rinv, 1, 2))
        prec = np.linalg.inv(cov + model.covariance)
        chi2 = np.einsum("ti,tij,tj->t", delta, prec, delta)
        yield {"index": lo + skip - warm, "lo": lo, "hi": hi, "skip": skip, "delta": delta,
               "rinv": rinv, "prec": prec, "chi2": chi2, "ratio": ratio}  # fmt: skip


def null_and_series(
    model: Model, e: np.ndarray, jacs: list[np.ndarray], lam: float, warm: int, runs: int,
    seed: int, step: int, block: int = ONLINE_BLOCK_SAMPLES,
) -> dict:  # fmt: skip
    """One pass: the null's record maxima, the statistic's maximum and the decimated series.

    The null maxima are those of ``chi2(t)`` for white Gaussian residuals and baseline errors:
    with ``Cov^-1 = L L^T`` the statistic is ``|L^T R^-1 g + L^T beta|^2``, ``g`` the filtered
    score of the simulated residuals and ``beta ~ N(0, P_0)`` the baseline's error. The runs go
    in groups of :data:`ONLINE_CHUNK`, each carrying its filter state, running mean square and
    maximum from block to block.

    Returns
    -------
    dict
        ``null`` (sorted maxima, ``runs``), ``max`` (the statistic's record maximum),
        ``chi2`` and ``delta`` at every ``step``-th trajectory sample, ``size`` (trajectory
        samples).
    """
    rng = np.random.default_rng(seed)
    d, ny = model.parameter_vector().size, len(jacs)
    chol0 = psd_sqrt(model.covariance)
    scale_w = np.sqrt(np.mean(e[:warm] ** 2, axis=0))
    groups = [min(ONLINE_CHUNK, runs - s) for s in range(0, runs, ONLINE_CHUNK)]
    state = [{"zi": np.zeros((k, 1, d)), "e2": np.zeros((k, ny)), "max": np.full(k, -np.inf),
              "xi": None} for k in groups]  # fmt: skip
    top, chi2_kept, delta_kept, size = -np.inf, [], [], 0
    for tb in trajectory_blocks(model, e, jacs, lam, warm, block):
        lo, hi, skip, m = tb["lo"], tb["hi"], tb["skip"], tb["chi2"].size
        if m:
            top = max(top, float(tb["chi2"].max()))
            keep = np.flatnonzero((tb["index"] + np.arange(m)) % step == 0)
            chi2_kept.append(tb["chi2"][keep])
            delta_kept.append(tb["delta"][keep])
            size = tb["index"] + m
            lt = np.swapaxes(np.linalg.cholesky(tb["prec"]), 1, 2)
            w, v = lt @ tb["rinv"], lt @ chol0
        count = np.arange(lo + 1, hi + 1)[:, None]
        for k, st in zip(groups, state, strict=True):
            eps = rng.standard_normal((k, hi - lo, ny))
            if st["xi"] is None:
                st["xi"] = rng.standard_normal((k, d))
            b = np.zeros((k, hi - lo, d))
            tmp = np.empty_like(b)
            for i, jac in enumerate(jacs):
                np.multiply(jac[None, lo:hi, :], eps[:, :, i : i + 1] / scale_w[i], out=tmp)
                b -= tmp
            del tmp
            g, st["zi"] = lfilter([1.0], [1.0, -lam], b, axis=1, zi=st["zi"])
            csum = _cumsum_from(st["e2"], eps**2, 1)
            st["e2"] = csum[:, -1]
            if not m:
                continue
            g = g[:, skip:, :]
            chi2 = np.zeros(g.shape[:2])
            prod = np.empty_like(chi2)
            for i in range(d):  # z_i = sum_j w_ij g_j + (v xi)_i, small d: plain vector ops
                z = (v[None, :, i, :] @ st["xi"][:, :, None])[..., 0]
                for j in range(d):
                    z += np.multiply(w[None, :, i, j], g[:, :, j], out=prod)
                chi2 += np.multiply(z, z, out=prod)
            del g, prod
            scale = np.mean((csum / count)[:, skip:, :] / 1.0, axis=-1) / tb["ratio"]
            st["max"] = np.maximum(st["max"], (chi2 / scale).max(axis=1))
    null = np.sort(np.concatenate([st["max"] for st in state]))
    return {"null": null, "max": top, "chi2": np.concatenate(chi2_kept),
            "delta": np.concatenate(delta_kept), "size": size}  # fmt: skip


def first_crossing(model, e, jacs, lam, warm, h, block=ONLINE_BLOCK_SAMPLES):
    """Trajectory index of the first ``chi2 > h`` and ``c(t)`` there (None when none)."""
    for tb in trajectory_blocks(model, e, jacs, lam, warm, block):
        above = np.flatnonzero(tb["chi2"] > h)
        if above.size:
            return tb["index"] + int(above[0]), float(tb["ratio"][above[0]])
    return None


def change_time_index(
    jacs: list[np.ndarray], e: np.ndarray, s2w: np.ndarray, k: int, ridge: np.ndarray,
    block: int = ONLINE_BLOCK_SAMPLES,
) -> int:  # fmt: skip
    """Maximum-likelihood sample of a parameter step before ``k`` (linearised model).

    With the information ``I`` and score ``S`` summed over ``[j, k)`` the log-likelihood
    gain of a step at ``j`` is ``S^T I^-1 S / 2``; ``ridge`` (the baseline's inverse covariance)
    keeps short segments regular. Two block passes: the sums over ``[0, k)``, then the gain of
    every ``j`` from the running sums.
    """
    d = jacs[0].shape[1]
    ci, cs = np.zeros((d, d)), np.zeros(d)
    for lo in range(0, k, block):
        a, b = _information(jacs, e, s2w, lo, min(lo + block, k))
        ci, cs = _cumsum_from(ci, a, 0)[-1], _cumsum_from(cs, b, 0)[-1]
    total_i, total_s = ci, cs
    best, arg = -np.inf, 0
    ci, cs = np.zeros((d, d)), np.zeros(d)
    for lo in range(0, k, block):
        a, b = _information(jacs, e, s2w, lo, min(lo + block, k))
        pi = np.concatenate([ci[None], _cumsum_from(ci, a, 0)])
        ps = np.concatenate([cs[None], _cumsum_from(cs, b, 0)])
        ci, cs = pi[-1], ps[-1]
        info = total_i[None] - pi[:-1] + ridge[None]
        score = total_s[None] - ps[:-1]
        gain = np.einsum("ji,ji->j", score, np.linalg.solve(info, score[..., None])[..., 0])
        j = int(np.argmax(gain))
        if gain[j] > best:
            best, arg = float(gain[j]), lo + j
    return arg


def online_test(model, data, cfg, alpha, quantity, phys0) -> tuple[DetectorResult, dict]:
    """Recursive estimate over the record and change detection on its trajectory.

    Parameters
    ----------
    model : Model
        Baseline.
    data : IOData
        The (preprocessed) record.
    cfg : DiagnoseConfig
        ``online`` options and ``monte_carlo_seed``.
    alpha : float
        This detector's false-alarm rate.
    quantity : str or None
        SDOF output quantity (None: no physical trajectory).
    phys0 : Physical or None
        The baseline's SDOF parameters.

    Returns
    -------
    DetectorResult
    dict
        Series for the plot: ``time``, ``chi2``, ``threshold``, ``features`` (trajectories of
        the tracked or detection estimate), ``reference``, ``warmup_time``, ``step`` (the
        series hold every ``step``-th sample of the trajectory: at most
        :data:`ONLINE_SERIES_POINTS` of them).
    """
    ocfg = cfg.online
    lam = float(ocfg.forgetting)
    memory = 1.0 / (1.0 - lam)
    n0 = max(len(b.A) - 1 + len(b.D) - 1 for b in model.poly)
    n = data.n_samples - n0
    warm = int(max(round(ocfg.warmup / data.ts), math.ceil(WARMUP_MEMORIES * memory)))
    block = int(ONLINE_BLOCK_SAMPLES)
    d = model.parameter_vector().size
    if warm >= n - memory:
        raise ConfigError(
            f"online detection: the record ({data.n_samples} samples) is too short for the "
            f"warm-up of {warm} samples plus one memory of {memory:.0f} samples",
            hint="lower diagnose.online.warmup or forgetting, or use a longer record",
        )
    res = prediction_errors(model, data)
    jacs = error_jacobian(model, data)
    e, t_res = res.e, res.time
    step = max(1, (e.shape[0] - warm) // ONLINE_SERIES_POINTS)
    run = null_and_series(model, e, jacs, lam, warm, ONLINE_NULL_RUNS, cfg.monte_carlo_seed + 2,
                          step, block)  # fmt: skip
    null = run["null"]
    h = tail_threshold(null, alpha, ("chi2", d + 2))
    stat = run["max"]
    alarm = stat > h
    t_dec = t_res[warm::step]
    theta0 = model.parameter_vector()
    fmap, ref = _feature_map(model, quantity, phys0)
    tracked = bool(ocfg.track)
    theta = None
    if tracked:
        theta = _tracked_theta(model, data, ocfg)[n0 + warm :]
        feats = fmap(theta[::step])
    else:
        feats = fmap(theta0 + run["delta"])
    details = {
        "forgetting": lam, "memory_samples": memory, "warmup_samples": warm, "dof": d,
        "null_runs": int(null.size), "null_mean": float(null.mean()),
        "trajectory": "rpem/rls tracked" if tracked else "linearised", "reference": ref,
    }  # fmt: skip
    alarm_time = change_time = None
    if alarm:
        k, ratio_k = first_crossing(model, e, jacs, lam, warm, h, block)
        end = min(warm + k + int(SETTLE_MEMORIES * memory), e.shape[0])
        ridge = np.linalg.inv(model.covariance) / ratio_k
        s2w = np.mean(e[:warm] ** 2, axis=0)
        j = change_time_index(jacs, e, s2w, end, ridge, block)
        k0 = max(j - warm, 0)
        alarm_time, change_time = float(t_res[warm + k]), float(t_res[warm] + (j - warm) * data.ts)
        if tracked:
            starts = range(0, theta.shape[0], block)
            chunks = (fmap(theta[lo : lo + block]) for lo in starts)
        else:
            blocks = trajectory_blocks(model, e, jacs, lam, warm, block)
            chunks = (fmap(theta0 + tb["delta"]) for tb in blocks if tb["chi2"].size)
        details["before_after"] = _before_after(chunks, run["size"], k0, k, memory)
    result = DetectorResult(
        "online", stat, h, alarm, alpha, None,
        method=f"recursive Gauss-Newton (lambda {lam:g}); Monte Carlo null, chi2({d}) tail",
        alarm_time=alarm_time, change_time=change_time, details=details,
    )  # fmt: skip
    series = {"time": t_dec, "chi2": run["chi2"], "threshold": h, "features": feats,
              "reference": ref, "warmup_time": float(t_res[warm]), "step": step}  # fmt: skip
    return result, series


def _tracked_theta(model, data, ocfg) -> np.ndarray:
    """The recursive estimator of the baseline's structure over the record, started at it."""
    from sysdiag.identify.recursive.estimators import fit_recursive

    icfg = recursive_config(model, float(ocfg.forgetting))
    _, tr = fit_recursive(data, icfg, theta0=model.parameter_vector(), p0=ocfg.p0)
    return np.asarray(tr.theta)


def _feature_map(model, quantity, phys0):
    """Map from parameter rows to the shown trajectories (SDOF parameters, else the model's),
    and their baseline values."""
    if quantity is not None and phys0 is not None:
        ref = {k: float(phys0.values[k]) for k in SDOF_FEATURES}
        return (lambda theta: sdof_trajectory(theta, model, quantity)), ref
    names = model.parameter_names()
    ref = dict(zip(names, map(float, model.parameter_vector()), strict=True))
    return (lambda theta: {nm: theta[:, i] for i, nm in enumerate(names)}), ref


def _before_after(chunks, size: int, k0: int, k: int, memory: float) -> dict:
    """Mean of each trajectory before the change and after the alarm (settled), from the
    trajectory in consecutive chunks (dicts of arrays) of ``size`` samples in all."""
    settle = int(SETTLE_MEMORIES * memory)
    before = (0, max(k0 - int(memory), 1))
    after = (k + settle, size) if size - (k + settle) >= memory else (k, size)
    sums: dict = {}
    pos = 0
    for feats in chunks:
        m = len(next(iter(feats.values())))
        for name, x in feats.items():
            acc = sums.setdefault(name, [0.0, 0.0])
            for slot, (lo, hi) in enumerate((before, after)):
                a, b = max(lo - pos, 0), min(hi - pos, m)
                if b > a:
                    acc[slot] += float(np.sum(x[a:b]))
        pos += m
    out = {}
    for name, (sb, sa) in sums.items():
        b, a = sb / (before[1] - before[0]), sa / (after[1] - after[0])
        out[name] = {"before": b, "after": a,
                     "change_percent": 100.0 * (a - b) / b if b else None}  # fmt: skip
    return out
