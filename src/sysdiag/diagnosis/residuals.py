"""Residual tests: the baseline model's prediction errors on new data.

Residuals
---------
``e = D/C (A y - sum_j B_j/F_j q^-nk_j u_j)`` per output from rest, the first ``n0 = na + nd``
samples left out (:func:`sysdiag.model.predictor.one_step_errors`, the predictor the estimate
minimised); for an output-error model this is the simulation error ``y - B/F u``. Under the
healthy hypothesis they are the model's innovations: white, zero mean, variance ``sigma0^2``
(the baseline's ``noise_variance``).

Tests (each per output; with several outputs the detector's rate is split over them)
------------------------------------------------------------------------------------
* ``mean``: regression of ``e`` on ``[1, tau]`` (``tau`` the centred time). The statistic is
  ``t_mean^2 + t_slope^2``, ``2 F(2, n - 2)`` under the null (the residual variance is the
  record's own, so the test does not depend on the noise level). It sees a sensor bias (mean)
  and a drift (slope) and sizes both.
* ``whiteness``: Ljung-Box ``Q = n (n + 2) sum_k r_k^2 / (n - k)`` over ``whiteness_lags``
  lags, ``chi^2(lags)`` (:mod:`sysdiag.stats.whiteness`; nothing was fitted to these
  residuals, so no parameter is subtracted from the degrees of freedom).
* ``variance``: ``F = s^2 / sigma0^2`` with ``s^2`` the mean- and trend-free residual variance,
  ``F(n - 2, N0 - d)`` when the noise level is the same in every record (``N0 - d`` the
  baseline's degrees of freedom, so the baseline's own uncertainty is accounted for). A real
  rig's noise level differs from day to day by more than that; the calibration measures the
  spread of ``log F`` on healthy records and the test then compares ``log F`` with a Student
  prediction interval.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats

from sysdiag.data import IOData
from sysdiag.diagnosis.types import DetectorResult
from sysdiag.errors import InputDataError
from sysdiag.model.predictor import one_step_errors
from sysdiag.model.types import Model
from sysdiag.stats.multiple import alpha_split
from sysdiag.stats.whiteness import LjungBox, autocorrelation, ljung_box


@dataclass
class Residuals:
    """Prediction errors of a model on a record.

    Attributes
    ----------
    e : ndarray, shape (n, ny)
        Prediction errors from sample ``n_start`` on.
    time : ndarray, shape (n,)
        Their times in seconds from the record's start.
    y_sim : ndarray, shape (n, ny)
        The model's noise-free simulated output (the reference of relative bias sizes).
    n_start : int
        Samples left out at the start (``na + nd``).
    """

    e: np.ndarray
    time: np.ndarray
    y_sim: np.ndarray
    n_start: int


def prediction_errors(model: Model, data: IOData) -> Residuals:
    """One-step prediction errors and noise-free simulation of a polynomial model.

    Uses :func:`sysdiag.model.simulate.residuals` with ``initial_state="zero"`` (the
    estimators' own prediction errors, from the estimators' first sample) and
    :func:`sysdiag.model.simulate.simulate`.

    Parameters
    ----------
    model : Model
        Polynomial model (one block per output).
    data : IOData
        Record with the model's channels.

    Returns
    -------
    Residuals
    """
    if model.poly is None:
        raise InputDataError("the baseline is a state-space model: diagnose needs a polynomial one")
    from sysdiag.model.simulate import prediction_start, residuals, simulate

    n0 = prediction_start(model, "zero", 0, data.n_samples)
    with np.errstate(all="ignore"):
        e = residuals(model, data, initial_state="zero")[n0:]
        sim = simulate(model, data.u)[n0:]
    time = data.ts * np.arange(n0, data.n_samples)
    return Residuals(np.ascontiguousarray(e), time, sim, n0)


def trend_fit(e: np.ndarray, time: np.ndarray) -> dict:
    """Least-squares mean and slope of each residual column, with standard errors.

    Returns
    -------
    dict
        ``mean``, ``mean_std``, ``slope`` (per second), ``slope_std``, ``s2`` (variance of
        what is left), ``t_mean``, ``t_slope``: arrays over outputs.
    """
    n = e.shape[0]
    tau = time - time.mean()
    stt = float(np.dot(tau, tau)) or 1.0
    mean = e.mean(axis=0)
    slope = tau @ e / stt
    rest = e - mean - np.outer(tau, slope)
    s2 = np.sum(rest * rest, axis=0) / max(n - 2, 1)
    mean_std = np.sqrt(s2 / n)
    slope_std = np.sqrt(s2 / stt)
    with np.errstate(divide="ignore", invalid="ignore"):
        return {
            "mean": mean,
            "mean_std": mean_std,
            "slope": slope,
            "slope_std": slope_std,
            "s2": s2,
            "t_mean": mean / mean_std,
            "t_slope": slope / slope_std,
        }


def with_level_uncertainty(fit: dict, level_samples: int | None) -> dict:
    """A :func:`trend_fit` result whose mean also carries the error of the baseline's levels.

    A baseline whose offsets are the means of its ``N0`` estimation samples has in effect an
    estimated intercept; its error shows in the residual mean of every other record with the
    variance ``sigma^2 / N0`` (whatever the noise model: the intercept's error in the output is
    the mean of ``H e``, seen through ``1 / H`` in the residuals). Ignoring it would double the
    mean test's false alarms when ``N0`` is about the record's length. ``level_samples`` None
    (levels not estimated, or removed from the record itself): ``fit`` unchanged.
    """
    if not level_samples:
        return fit
    out = dict(fit)
    out["mean_std"] = np.sqrt(fit["mean_std"] ** 2 + fit["s2"] / float(level_samples))
    with np.errstate(divide="ignore", invalid="ignore"):
        out["t_mean"] = fit["mean"] / out["mean_std"]
    return out


def mean_test(
    res: Residuals, alpha: float, jacs=None, cov0=None, level_samples: int | None = None
) -> DetectorResult:
    """Residual mean and trend: ``t_mean^2 + t_slope^2`` against ``2 F(2, n - 2)``.

    With the error Jacobians ``jacs`` and the baseline's covariance ``cov0`` the baseline's own
    error ``J beta`` is part of the residual's null: its mean and slope add
    ``a P0 a^T`` (``a`` the column means of ``J``, resp. their regression on time) to the
    covariance of the pair, and the statistic is the quadratic form in that 2 x 2 covariance.
    ``level_samples`` (the baseline's estimation samples when its offsets are their means)
    adds the error of those levels (:func:`with_level_uncertainty`).
    """
    n, ny = res.e.shape
    fit = with_level_uncertainty(trend_fit(res.e, res.time), level_samples)
    stat = fit["t_mean"] ** 2 + fit["t_slope"] ** 2
    if jacs is not None and cov0 is not None:
        tau = res.time - res.time.mean()
        stt = float(np.dot(tau, tau)) or 1.0
        for i, jac in enumerate(jacs):
            a = np.vstack([jac.mean(axis=0), tau @ jac / stt])
            cov = a @ cov0 @ a.T + np.diag([fit["mean_std"][i] ** 2, fit["slope_std"][i] ** 2])
            v = np.array([fit["mean"][i], fit["slope"][i]])
            stat[i] = float(v @ np.linalg.solve(cov, v))
    a = alpha_split(alpha, ny)
    thr = 2.0 * stats.f.ppf(1.0 - a, 2, max(n - 2, 1))
    p = stats.f.sf(stat / 2.0, 2, max(n - 2, 1))
    worst = int(np.nanargmin(p))
    rms = np.sqrt(np.mean(res.y_sim**2, axis=0))
    details = {
        "output": worst,
        "mean": fit["mean"].tolist(),
        "mean_std": fit["mean_std"].tolist(),
        "slope_per_s": fit["slope"].tolist(),
        "slope_std": fit["slope_std"].tolist(),
        "t_mean": fit["t_mean"].tolist(),
        "t_slope": fit["t_slope"].tolist(),
        "output_rms": rms.tolist(),
        "distribution": f"2 F(2, {n - 2})",
    }
    return DetectorResult(
        "mean", float(stat[worst]), float(thr), bool(stat[worst] > thr), alpha,
        float(min(1.0, p[worst] * ny)), method="theory: 2 F(2, n-2)", details=details,
    )  # fmt: skip


def residual_whiteness(e: np.ndarray, lags: int, alpha: float) -> LjungBox:
    """Ljung-Box test of each residual column against ``chi^2(lags)``.

    No parameter is subtracted from the degrees of freedom: the baseline was fitted to other
    data, not to these residuals (:mod:`sysdiag.stats.whiteness`).

    Parameters
    ----------
    e : ndarray, shape (n, ny)
        Residuals of one record.
    lags : int
        Lags of the statistic.
    alpha : float
        Level of the threshold.

    Returns
    -------
    LjungBox
        Statistic and p-value arrays over the columns.
    """
    acf = np.array([autocorrelation(col, lags) for col in e.T])
    return ljung_box(acf, e.shape[0], alpha=alpha)


def whiteness_test(res: Residuals, lags: int, alpha: float) -> DetectorResult:
    """Ljung-Box test of the residuals against ``chi^2(lags)``."""
    n, ny = res.e.shape
    lags = int(min(lags, max(n // 4, 1)))
    test = residual_whiteness(res.e, lags, alpha_split(alpha, ny))
    q, thr = test.statistic, test.threshold
    worst = int(np.argmin(test.p_value))
    return DetectorResult(
        "whiteness", float(q[worst]), thr, bool(q[worst] > thr), alpha,
        float(min(1.0, test.p_value[worst] * ny)), method=f"theory: chi2({test.dof})",
        details={"output": worst, "lags": lags, "q": q.tolist()},
    )  # fmt: skip


def variance_test(
    res: Residuals,
    sigma2_0: np.ndarray,
    dof0: int,
    alpha: float,
    mode: str,
    calibration: dict | None = None,
) -> DetectorResult:
    """Residual variance against the baseline's innovation variance.

    Parameters
    ----------
    res : Residuals
        Baseline prediction errors on the new record.
    sigma2_0 : ndarray, shape (ny,)
        Baseline innovation variances.
    dof0 : int
        Their degrees of freedom (``N0 - d``).
    alpha : float
        This detector's false-alarm rate.
    mode : {"calibrated", "theory"}
        See :class:`~sysdiag.diagnosis.config.DiagnoseConfig` ``variance_test``.
    calibration : dict, optional
        ``log_ratio_mean``, ``log_ratio_std`` (lists over outputs) and ``n_records`` from the
        calibration.

    Returns
    -------
    DetectorResult
        Statistic ``F`` (largest over outputs); with a calibration, ``log F`` standardised by
        the healthy spread, against the Student quantile.
    """
    n, ny = res.e.shape
    s2 = trend_fit(res.e, res.time)["s2"]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = s2 / np.asarray(sigma2_0, dtype=float)
    a = alpha_split(alpha, ny)
    dof1 = max(n - 2, 1)
    details = {"ratio": ratio.tolist(), "s2": s2.tolist(), "sigma2_0": list(map(float, sigma2_0))}
    if calibration is not None:
        k = int(calibration["n_records"])
        mu = np.asarray(calibration["log_ratio_mean"], dtype=float)
        sd = np.asarray(calibration["log_ratio_std"], dtype=float)
        scale = np.maximum(sd, math.sqrt(2.0 / dof1 + 2.0 / max(dof0, 1))) * math.sqrt(1 + 1 / k)
        z = (np.log(ratio) - mu) / scale
        thr = stats.t.ppf(1.0 - a, k - 1)
        p = stats.t.sf(z, k - 1)
        worst = int(np.nanargmax(z))
        details.update(log_ratio_mean=mu.tolist(), log_ratio_scale=scale.tolist(), n_records=k)
        return DetectorResult(
            "variance", float(z[worst]), float(thr), bool(z[worst] > thr), alpha,
            float(min(1.0, p[worst] * ny)), votes=True,
            method=f"calibrated: log F over the spread of {k} healthy records, t({k - 1})",
            details={**details, "output": worst},
        )  # fmt: skip
    thr = stats.f.ppf(1.0 - a, dof1, max(dof0, 1))
    p = stats.f.sf(ratio, dof1, max(dof0, 1))
    worst = int(np.nanargmax(ratio))
    advisory = mode != "theory"
    if advisory:
        details["note"] = (
            "advisory until calibrated: the noise level differs between records by more than "
            "the F distribution allows; run 'sysdiag diagnose --calibrate' on healthy records"
        )
    return DetectorResult(
        "variance", float(ratio[worst]), float(thr), bool(ratio[worst] > thr), alpha,
        float(min(1.0, p[worst] * ny)), votes=not advisory,
        method=f"theory: F({dof1}, {dof0})", details={**details, "output": worst},
    )  # fmt: skip


def error_jacobian(model: Model, data: IOData) -> list[np.ndarray]:
    """``de_i / dtheta`` of each output's prediction errors (rows as in :class:`Residuals`).

    Parameters
    ----------
    model : Model
        Polynomial model.
    data : IOData
        The record.

    Returns
    -------
    list of ndarray, shape (n, d)
        One per output; columns over the model's whole parameter vector (an output's errors
        depend only on its own block).
    """
    from sysdiag.identify.pem.predictor import dense_jacobian, gradient_signals
    from sysdiag.model.simulate import prediction_start

    u_rows = np.ascontiguousarray(data.u.T, dtype=float)
    n0 = prediction_start(model, "zero", 0, data.n_samples)
    sizes = [b.parameter_vector().size for b in model.poly]
    d, out, pos = sum(sizes), [], 0
    for i, block in enumerate(model.poly):
        y = np.ascontiguousarray(data.y[:, i], dtype=float)
        with np.errstate(all="ignore"):
            e, ws, v = one_step_errors(block, u_rows, y)
            jac = dense_jacobian(gradient_signals(block, u_rows, y, e, ws, v), y.size)
        full = np.zeros((data.n_samples - n0, d))
        full[:, pos : pos + sizes[i]] = jac[n0 - block.poly_orders.n_start :]
        out.append(full)
        pos += sizes[i]
    return out


# --- null simulation and tail extrapolation (shared by the residual and change tests) ----------

#: Fraction of the simulated maxima above the point where the tail law is fitted.
TAIL_FRACTION = 0.1


def _log_tail(x: float, shape) -> float:
    x = max(x, 1e-12)
    if shape == "exp":
        return -x
    if shape == "xexp":
        return math.log(x) - x
    if shape == "x2exp":
        return 2.0 * math.log(x) - x
    return (0.5 * shape[1] - 1.0) * math.log(x) - 0.5 * x  # ("chi2", dof)


def tail_threshold(sample: np.ndarray, alpha: float, shape) -> float:
    """Threshold exceeded with probability ``alpha`` by a statistic whose simulated null values
    are ``sample``: the empirical quantile down to ``TAIL_FRACTION``, beyond it the tail law
    ``C g(x)`` (``shape``: ``"exp"`` for ``exp(-x)``, ``"xexp"`` for ``x exp(-x)``, ``"x2exp"``
    for ``x^2 exp(-x)``, ``("chi2", dof)`` for ``x^(dof/2-1) exp(-x/2)``) with ``C`` fitted at
    that quantile."""
    from scipy.optimize import brentq

    u = float(np.quantile(sample, 1.0 - TAIL_FRACTION))
    if alpha >= TAIL_FRACTION:
        return float(np.quantile(sample, 1.0 - alpha))
    log_c = math.log(TAIL_FRACTION) - _log_tail(u, shape)
    target = math.log(alpha)
    hi = u + 1.0
    while log_c + _log_tail(hi, shape) > target:
        hi = u + 2.0 * (hi - u)
    return float(brentq(lambda x: log_c + _log_tail(x, shape) - target, u, hi))


def tail_p(stat: float, sample: np.ndarray, shape) -> float:
    """Null probability of a value at least ``stat`` (same law as :func:`tail_threshold`)."""
    u = float(np.quantile(sample, 1.0 - TAIL_FRACTION))
    if stat <= u:
        return float(np.mean(sample >= stat))
    log_c = math.log(TAIL_FRACTION) - _log_tail(u, shape)
    return float(min(1.0, math.exp(log_c + _log_tail(stat, shape))))


def baseline_error_share(res: Residuals, jacs: list[np.ndarray], cov0: np.ndarray) -> float:
    """Largest over outputs of ``tr(J^T J P0) / (n s^2)``: the share of the residuals' power
    the baseline's own parameter error contributes under the healthy hypothesis."""
    n = res.e.shape[0]
    s2 = np.mean(res.e**2, axis=0)
    return max(float(np.trace(j.T @ j @ cov0)) / (n * s2[i]) for i, j in enumerate(jacs))


def project_out(res: Residuals, jacs: list[np.ndarray]) -> Residuals:
    """The residuals with their component in the span of the error Jacobian removed.

    Under the healthy hypothesis ``e = v + J beta`` with ``beta`` the baseline's own error; on a
    short baseline record (``baseline_error_share`` of a few percent) ``J beta`` is coloured and
    shows as a whiteness or change "fault" of the baseline. ``e - J (J^T J)^+ J^T e`` is the
    residual of the baseline corrected by one Gauss-Newton step on the new record: white up to
    ``d / n`` whatever ``beta`` is. (A parameter fault present from the first sample lies in that
    span too; the parameter-change tests are the ones that see it.)
    """
    cols = []
    for i, jac in enumerate(jacs):
        coef = np.linalg.lstsq(jac, res.e[:, i], rcond=None)[0]
        cols.append(res.e[:, i] - jac @ coef)
    return Residuals(np.column_stack(cols), res.time, res.y_sim, res.n_start)


def psd_sqrt(cov: np.ndarray) -> np.ndarray:
    """``S`` with ``S S^T = cov`` for a symmetric positive semi-definite ``cov``."""
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    return v * np.sqrt(np.clip(w, 0.0, None))
