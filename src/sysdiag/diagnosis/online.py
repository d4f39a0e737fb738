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
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter

from sysdiag.data import IOData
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
#: Null simulations of the threshold, simulated at once, and where the tail law is fitted.
ONLINE_NULL_RUNS = 200
ONLINE_CHUNK = 25
SDOF_FEATURES = ("m", "k", "c", "fn_hz", "zeta")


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


def _running_ratio(e2: np.ndarray, s2w: np.ndarray, warm: int) -> np.ndarray:
    """Mean over outputs of the running mean square up to each sample (from ``warm`` on)
    relative to the warm-up's, ``e2`` of shape (..., n, ny)."""
    count = np.arange(1, e2.shape[-2] + 1)[:, None]
    running = np.cumsum(e2, axis=-2) / count
    return np.mean(running[..., warm:, :] / s2w, axis=-1)


def linearised_trajectory(model: Model, data: IOData, lam: float, warm: int):
    """The detection trajectory from sample ``warm`` on (after the first ``n0`` samples).

    The residuals are scaled by their warm-up variance ``s_w^2``; the statistic's covariance
    is ``c(t) R^-1 R_2 R^-1 + P_0`` with ``c(t)`` the running mean square of the residuals
    relative to the warm-up's (self-starting: a change raises it only after it happened).

    Returns
    -------
    dict
        ``delta`` (n, d), ``rinv`` (n, d, d), ``prec`` (n, d, d), ``chi2`` (n,), ``ratio``
        ``c(t)``, ``jacs``, ``s2w`` (per output), ``time``.
    """
    res = prediction_errors(model, data)
    jacs = error_jacobian(model, data)
    s2w = np.mean(res.e[:warm] ** 2, axis=0)
    d = model.parameter_vector().size
    a = np.zeros((res.e.shape[0], d, d))
    b = np.zeros((res.e.shape[0], d))
    for i, jac in enumerate(jacs):
        a += jac[:, :, None] * jac[:, None, :] / s2w[i]
        b -= jac * (res.e[:, i] / s2w[i])[:, None]
    r = lfilter([1.0], [1.0, -lam], a, axis=0)[warm:]
    r2 = lfilter([1.0], [1.0, -lam * lam], a, axis=0)[warm:]
    g = lfilter([1.0], [1.0, -lam], b, axis=0)[warm:]
    rinv = np.linalg.inv(r)
    delta = np.einsum("tij,tj->ti", rinv, g)
    ratio = _running_ratio(res.e**2, s2w, warm)
    cov = ratio[:, None, None] * (rinv @ r2 @ np.swapaxes(rinv, 1, 2)) + model.covariance
    prec = np.linalg.inv(cov)
    chi2 = np.einsum("ti,tij,tj->t", delta, prec, delta)
    return {"delta": delta, "rinv": rinv, "prec": prec, "chi2": chi2, "jacs": jacs,
            "s2w": s2w, "ratio": ratio, "time": res.time[warm:], "a": a, "b": b}  # fmt: skip


def change_time_index(a: np.ndarray, b: np.ndarray, k: int, ridge: np.ndarray) -> int:
    """Maximum-likelihood sample of a parameter step before ``k`` (linearised model).

    With the information ``I`` and score ``S`` summed over ``[j, k)`` the log-likelihood
    gain of a step at ``j`` is ``S^T I^-1 S / 2``; ``ridge`` (the baseline's inverse covariance)
    keeps short segments regular.
    """
    ci = np.concatenate([np.zeros((1, *a.shape[1:])), np.cumsum(a[:k], axis=0)])
    cs = np.concatenate([np.zeros((1, b.shape[1])), np.cumsum(b[:k], axis=0)])
    info = ci[-1][None] - ci[:-1] + ridge[None]
    score = cs[-1][None] - cs[:-1]
    gain = np.einsum("ji,ji->j", score, np.linalg.solve(info, score[..., None])[..., 0])
    return int(np.argmax(gain))


def null_maxima(traj: dict, model: Model, lam: float, warm: int, runs: int, seed: int):
    """Record maxima of ``chi2(t)`` for white Gaussian residuals and baseline errors.

    With ``Cov^-1 = L L^T`` the statistic is ``|L^T R^-1 g + L^T beta|^2``, ``g`` the filtered
    score of the simulated residuals and ``beta ~ N(0, P_0)`` the baseline's error.
    """
    rng = np.random.default_rng(seed)
    d = model.parameter_vector().size
    chol0 = psd_sqrt(model.covariance)
    lt = np.swapaxes(np.linalg.cholesky(traj["prec"]), 1, 2)
    w = lt @ traj["rinv"]
    v = lt @ chol0
    out = []
    for start in range(0, runs, ONLINE_CHUNK):
        k = min(ONLINE_CHUNK, runs - start)
        n = traj["jacs"][0].shape[0]
        b = np.zeros((k, n, d))
        eps = rng.standard_normal((k, n, len(traj["jacs"])))
        for i, jac in enumerate(traj["jacs"]):
            b -= jac[None, :, :] * (eps[:, :, i : i + 1] / math.sqrt(traj["s2w"][i]))
        g = lfilter([1.0], [1.0, -lam], b, axis=1)[:, warm:, :]
        xi = rng.standard_normal((k, d))
        chi2 = np.zeros(g.shape[:2])
        for i in range(d):  # z_i = sum_j w_ij g_j + (v xi)_i, small d: plain vector ops
            z = v[None, :, i, :] @ xi[:, :, None]
            z = z[..., 0]
            for j in range(d):
                z += w[None, :, i, j] * g[:, :, j]
            chi2 += z * z
        scale = _running_ratio(eps**2, 1.0, warm) / traj["ratio"]
        out.append((chi2 / scale).max(axis=1))
    return np.sort(np.concatenate(out))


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
        the tracked or detection estimate), ``reference``, ``warmup_time``.
    """
    ocfg = cfg.online
    lam = float(ocfg.forgetting)
    memory = 1.0 / (1.0 - lam)
    n0 = max(len(b.A) - 1 + len(b.D) - 1 for b in model.poly)
    n = data.n_samples - n0
    warm = int(max(round(ocfg.warmup / data.ts), math.ceil(WARMUP_MEMORIES * memory)))
    d = model.parameter_vector().size
    if warm >= n - memory:
        raise ConfigError(
            f"online detection: the record ({data.n_samples} samples) is too short for the "
            f"warm-up of {warm} samples plus one memory of {memory:.0f} samples",
            hint="lower diagnose.online.warmup or forgetting, or use a longer record",
        )
    traj = linearised_trajectory(model, data, lam, warm)
    null = null_maxima(traj, model, lam, warm, ONLINE_NULL_RUNS, cfg.monte_carlo_seed + 2)
    h = tail_threshold(null, alpha, ("chi2", d + 2))
    chi2 = traj["chi2"]
    stat = float(chi2.max())
    alarm = stat > h
    t = traj["time"]
    theta_lin = model.parameter_vector() + traj["delta"]
    feats, ref, tracked = _display_trajectory(model, data, ocfg, quantity, phys0, theta_lin, n0)
    feats = {k: v[n0 + warm :] if tracked else v for k, v in feats.items()}
    details = {
        "forgetting": lam, "memory_samples": memory, "warmup_samples": warm, "dof": d,
        "null_runs": int(null.size), "null_mean": float(null.mean()),
        "trajectory": "rpem/rls tracked" if tracked else "linearised", "reference": ref,
    }  # fmt: skip
    alarm_time = change_time = None
    if alarm:
        k = int(np.argmax(chi2 > h))
        end = min(warm + k + int(SETTLE_MEMORIES * memory), traj["a"].shape[0])
        ridge = np.linalg.inv(model.covariance) / traj["ratio"][k]
        j = change_time_index(traj["a"], traj["b"], end, ridge)
        k0 = max(j - warm, 0)
        alarm_time, change_time = float(t[k]), float(traj["time"][0] + (j - warm) * data.ts)
        details["before_after"] = _before_after(feats, k0, k, memory)
    result = DetectorResult(
        "online", stat, h, alarm, alpha, None,
        method=f"recursive Gauss-Newton (lambda {lam:g}); Monte Carlo null, chi2({d}) tail",
        alarm_time=alarm_time, change_time=change_time, details=details,
    )  # fmt: skip
    series = {"time": t, "chi2": chi2, "threshold": h, "features": feats, "reference": ref,
              "warmup_time": float(t[0])}  # fmt: skip
    return result, series


def _display_trajectory(model, data, ocfg, quantity, phys0, theta_lin, n0):
    """Trajectories shown and summarised: the tracked recursive estimate, or the linearised."""
    tracked = False
    theta = theta_lin
    if ocfg.track:
        from sysdiag.identify.recursive.estimators import fit_recursive

        icfg = recursive_config(model, float(ocfg.forgetting))
        _, tr = fit_recursive(data, icfg, theta0=model.parameter_vector(), p0=ocfg.p0)
        theta, tracked = np.asarray(tr.theta), True
    if quantity is not None and phys0 is not None:
        feats = sdof_trajectory(theta, model, quantity)
        return feats, {k: float(phys0.values[k]) for k in SDOF_FEATURES}, tracked
    names = model.parameter_names()
    feats = {nm: theta[:, i] for i, nm in enumerate(names)}
    return feats, dict(zip(names, map(float, model.parameter_vector()), strict=True)), tracked


def _before_after(feats: dict, k0: int, k: int, memory: float) -> dict:
    """Mean of each trajectory before the change and after the alarm (settled)."""
    settle = int(SETTLE_MEMORIES * memory)
    out = {}
    for name, x in feats.items():
        before = x[: max(k0 - int(memory), 1)]
        after = x[k + settle :] if x.size - (k + settle) >= memory else x[k:]
        b, a = float(np.mean(before)), float(np.mean(after))
        out[name] = {"before": b, "after": a,
                     "change_percent": 100.0 * (a - b) / b if b else None}  # fmt: skip
    return out
