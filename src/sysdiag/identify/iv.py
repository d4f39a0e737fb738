"""Instrumental-variable estimation of ``A, B``: Ljung's four-step IV4 method.

ARX least squares is biased when the equation error ``v = A y - B u`` is not white (output noise,
coloured noise). IV4 (Ljung, *System Identification*, 2nd ed., sec. 15.3) removes the bias:

1. ARX least squares gives ``A1, B1``.
2. Instruments from the noise-free simulated output ``x1 = B1 / A1 u`` (``A1`` reflected inside
   the unit circle if needed) in place of ``y`` in the regressor; the IV estimate ``A2, B2``.
3. An AR model ``L(q) w = e`` of order ``na + sum(nb)`` fitted to ``w = A2 y - B2 u``.
4. Instruments from ``x2 = B2 / A2 u``; data and instruments prefiltered by ``L`` (a FIR filter,
   so the first ``deg L`` samples are dropped); the final IV estimate ``A, B``.

The asymptotic covariance is ``sigma^2 (Z^T Phi)^-1 (Z^T Z) (Phi^T Z)^-1`` with the prefiltered
instruments ``Z``, regressor ``Phi`` and ``sigma^2`` the variance of the prefiltered residuals
(white when ``1 / (A L)`` describes the noise). The returned model has IV4's ARX form (``C = D =
F = 1``, as MATLAB's ``iv4``); its ``fit`` is computed from the one-step errors of that form.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal

from sysdiag.data import IOData
from sysdiag.errors import EstimationError, InputDataError
from sysdiag.identify.arx import (
    arx_residuals,
    assemble_model,
    block_from_theta,
    equation_errors,
    fit_arx_block,
    resolve_orders,
    stacked_target,
)
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.regressors import (
    Record,
    arx_columns,
    arx_regressor,
    as_records,
    contiguous_channels,
    gram_from_products,
    lag_products,
    max_lag,
    n_columns,
    output_records,
    per_input,
)
from sysdiag.model.types import Model

#: Poles of an intermediate ``A`` beyond this radius are reflected before simulating with it.
STABLE_RADIUS = 0.999
#: AR order of the residual-colour model in the covariance, as a multiple of ``na + sum(nb)``.
COLOUR_ORDER_FACTOR = 2


@dataclass
class IVResult:
    """IV4 estimate of one MISO block: ``theta`` (ARX layout), its covariance, the prefilter
    ``L`` (monic AR polynomial of the noise) and the prefiltered residual variance ``sigma2``."""

    theta: np.ndarray
    covariance: np.ndarray
    prefilter: np.ndarray
    sigma2: float
    condition: float


def stabilize(a: np.ndarray, radius: float = STABLE_RADIUS) -> np.ndarray:
    """Reflect the roots of a monic polynomial in ``q^-1`` outside `radius` to ``1 / conj(p)``."""
    a = np.asarray(a, dtype=float)
    if a.size <= 1:
        return a
    p = np.roots(a)
    big = np.abs(p) > radius
    if not np.any(big):
        return a
    p[big] = 1.0 / np.conj(p[big])
    p = np.where(np.abs(p) > radius, p * radius / np.abs(p), p)
    return np.real(np.poly(p))


def _split(theta, na, nb):
    return np.concatenate([[1.0], theta[:na]]), np.split(theta[na:], np.cumsum(nb)[:-1])


def _simulate(a, b_polys, nk, u) -> np.ndarray:
    a = stabilize(a)
    x = np.zeros(u.shape[0])
    for j, (b, k) in enumerate(zip(b_polys, nk, strict=True)):
        if len(b):
            x += signal.lfilter(np.concatenate([np.zeros(k), b]), a, u[:, j])
    return x


def _iv_solve(zphi: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """``theta = (Z^T Phi)^-1 Z^T y`` from ``Z^T [Phi | y]``, the matrix ``Z^T Phi`` and its
    condition number."""
    d = zphi.shape[0]
    g = zphi[:, :d]
    cond = np.linalg.cond(g / np.linalg.norm(g, axis=0)) if d else 1.0
    if not np.isfinite(cond) or cond > 1.0 / (np.sqrt(np.finfo(float).eps) * 1e-2):
        raise EstimationError(
            f"the instrumental-variable equations are singular (condition number {cond:.3g})",
            hint="IV needs orders that do not exceed the system's (over-parameterised "
            "models make the instruments linearly dependent) and a persistently exciting "
            "input; try lower orders, or select them first (identify.grid)",
        )
    theta = np.linalg.solve(g, zphi[:, d])
    return theta, g, cond


def _iv_products(records: Sequence[Record], x: Sequence[np.ndarray], na, nb, nk, n_start):
    """``Z^T [Phi | y]`` in one pass over each record's channels ``(y, x, u)`` (lagged
    products, :func:`~sysdiag.identify.regressors.lag_products`; no regressor matrices): the
    instruments ``Z`` are the regressor with the simulated output ``x`` in place of ``y``."""
    ch, lag, sign = arx_columns(na, nb, nk)
    right = (np.where(ch == 0, 0, ch + 1), lag, sign)  # channel 1 is x: inputs move up one
    left = (np.where(ch[:-1] == 0, 1, ch[:-1] + 1), lag[:-1], sign[:-1])
    chans = [contiguous_channels(y, u, xr) for (y, u), xr in zip(records, x, strict=True)]
    products = lag_products(
        chans, np.concatenate([left[0], right[0]]), np.concatenate([left[1], right[1]]), n_start
    )
    return gram_from_products(products, left, right)


def _ar_fit(segments: Sequence[np.ndarray], order: int) -> np.ndarray:
    """Monic AR polynomial ``L`` minimising ``sum (L(q) w)^2`` over the segments (QR LS)."""
    if order == 0:
        return np.ones(1)
    recs = [(w, np.zeros((w.shape[0], 0))) for w in segments]
    try:
        fit = fit_arx_block(recs, order, [], [], names=["residual"])
    except EstimationError:
        return np.ones(1)  # (near) noise-free data: no prefilter needed
    return np.concatenate([[1.0], fit.theta])


def iv4_block(records: Sequence[Record], na: int, nb: Sequence[int], nk: Sequence[int]):
    """IV4 estimate of one output (see the module docstring).

    Parameters
    ----------
    records : sequence of (y, u)
        Per record the output (N,) and inputs (N, nu).
    na : int
        Order of ``A``.
    nb, nk : sequence of int
        Per input: number of ``B`` coefficients and delay.

    Returns
    -------
    IVResult

    Raises
    ------
    EstimationError
        Too few samples or singular IV equations.
    """
    n0 = max_lag(na, nb, nk)
    d = n_columns(na, nb)
    arx = fit_arx_block(records, na, nb, nk, n_start=n0)
    if na == 0:  # a FIR model: least squares is already consistent
        return IVResult(arx.theta, arx.covariance, np.ones(1), arx.sigma2, arx.condition)
    a, bs = _split(arx.theta, na, nb)
    x = [_simulate(a, bs, nk, u) for _, u in records]
    theta, *_ = _iv_solve(_iv_products(records, x, na, nb, nk, n0))
    a, bs = _split(theta, na, nb)
    n_l = na + int(sum(nb))
    w = []
    for y, u in records:
        if y.shape[0] > n0:
            w.append(arx_residuals([(y, u)], a, bs, nk, n0))
    lpoly = _ar_fit(w, n_l) if sum(s.shape[0] for s in w) > 2 * n_l + 1 else np.ones(1)
    n1 = n0 + len(lpoly) - 1
    filt, inst = [], []
    for y, u in records:
        x = _simulate(a, bs, nk, u)
        uf = signal.lfilter(lpoly, [1.0], u, axis=0)
        filt.append((signal.lfilter(lpoly, [1.0], y), uf))
        inst.append((signal.lfilter(lpoly, [1.0], x), uf))
    if sum(max(y.shape[0] - n1, 0) for y, _ in records) <= d:
        raise EstimationError(
            f"IV4 needs more than {d} samples after its prefilter (the first {n1} samples of "
            "each record are dropped)",
            hint="use a longer record or lower orders",
        )
    theta, g, cond = _iv_solve(_iv_products(filt, [xf for xf, _ in inst], na, nb, nk, n1))
    eps, _ = equation_errors(filt, theta, na, nb, nk, n1)
    z = arx_regressor(inst, na, nb, nk, n_start=n1, with_target=False)  # for the covariance
    sigma2 = float(eps @ eps) / max(eps.shape[0] - d, 1)
    rows = [max(y.shape[0] - n1, 0) for y, _ in records]
    cov = _iv_covariance(z, eps, g, rows, COLOUR_ORDER_FACTOR * n_l)
    return IVResult(theta, cov, lpoly, sigma2, cond)


def _iv_covariance(z, eps, g, rows: Sequence[int], order: int) -> np.ndarray:
    """``G^-1 S G^-T`` with ``G = Z^T Phi`` and ``S`` the covariance of ``Z^T eps``.

    Whatever colour is left in the prefiltered residuals is modelled as ``K(q) eps = e``
    (AR of `order`); then ``Z^T eps = sum_s e(s) zbar(s)`` with ``zbar = (1/K)(q^+1) z`` (the
    instruments filtered backwards in time), so ``S = sigma_e^2 zbar^T zbar``. With white
    residuals (``K = 1``) this is the textbook ``sigma^2 G^-1 Z^T Z G^-T``.
    """
    bounds = np.cumsum([0, *rows])
    segs = [eps[bounds[k] : bounds[k + 1]] for k in range(len(rows)) if rows[k] > 0]
    kpoly = stabilize(_ar_fit(segs, min(order, min(s.shape[0] for s in segs) // 10)))
    zbar = np.empty_like(z)
    e_var_num, e_n = 0.0, 0
    for k in range(len(rows)):
        lo, hi = bounds[k], bounds[k + 1]
        if hi == lo:
            continue
        zbar[lo:hi] = signal.lfilter([1.0], kpoly, z[lo:hi][::-1], axis=0)[::-1]
        white = signal.lfilter(kpoly, [1.0], eps[lo:hi])[len(kpoly) - 1 :]
        e_var_num += float(white @ white)
        e_n += white.shape[0]
    sigma_e2 = e_var_num / max(e_n - z.shape[1], 1)
    ginv = np.linalg.inv(g)
    cov = sigma_e2 * ginv @ (zbar.T @ zbar) @ ginv.T
    return 0.5 * (cov + cov.T)


def iv4_poly(u, y, na: int, nb, nk) -> tuple[np.ndarray, list[np.ndarray]]:
    """IV4 estimate of ``A`` and ``B_j`` from arrays (an initialiser for other estimators).

    Parameters
    ----------
    u : array_like, shape (N,) or (N, nu)
        Input(s).
    y : array_like, shape (N,) or (N, 1)
        Output.
    na : int
        Order of ``A``.
    nb, nk : int or sequence of int
        Number of ``B`` coefficients and delay, one value for all inputs or one per input.

    Returns
    -------
    A : ndarray, shape (na + 1,)
        Monic ``[1, a_1, .., a_na]``.
    B : list of ndarray
        ``B_j`` per input (``nb_j`` coefficients, the delay not included).

    Raises
    ------
    InputDataError
        Shapes that do not match or more than one output.
    EstimationError
        Too few samples, singular IV equations.
    """
    u = np.asarray(u, dtype=float)
    u = u[:, None] if u.ndim == 1 else u
    y = np.asarray(y, dtype=float)
    if y.ndim == 2 and y.shape[1] == 1:
        y = y[:, 0]
    if y.ndim != 1 or u.ndim != 2 or u.shape[0] != y.shape[0]:
        raise InputDataError(f"iv4_poly needs y (N,) and u (N, nu); got {y.shape} and {u.shape}")
    nbl = per_input(nb, u.shape[1], 0, "nb")
    nkl = per_input(nk, u.shape[1], 0, "nk")
    res = iv4_block([(y, u)], int(na), nbl, nkl)
    return _split(res.theta, int(na), nbl)


def fit_iv(datas: IOData | list[IOData], cfg: IdentifyConfig) -> Model:
    """Fit ``A, B`` per output with IV4 instrumental variables.

    Parameters
    ----------
    datas : IOData or list of IOData
        Estimation data (several records: multi-experiment, rows never cross records).
    cfg : IdentifyConfig
        ``na`` (default 2), ``nb`` (default 2), ``nk`` (default 1), ints or per-input lists.

    Returns
    -------
    Model
        ``structure="iv"``, ARX form (``C = D = F = 1``); ``covariance`` the IV4 asymptotic
        covariance (block-diagonal over outputs); ``noise_variance`` and ``fit`` (criteria plus
        ``fit_percent``) from the one-step errors ``A y - B u``; ``info``: ``method``,
        ``orders``, ``n_records``, ``n_samples``, ``n_used``, ``first_sample``,
        ``prefilter`` (``L`` per output), ``prefiltered_variance`` (``sigma^2`` per output),
        ``condition_number`` (of the final IV equations).

    Raises
    ------
    InputDataError, ConfigError, EstimationError
        As :func:`sysdiag.identify.arx.fit_arx`, plus singular IV equations.
    """
    records = as_records(datas)
    nu, ny = records[0].u.shape[1], records[0].y.shape[1]
    na, nb, nk = resolve_orders(cfg, nu)
    n0 = max_lag(na, nb, nk)
    blocks, results, resid, targets = [], [], [], []
    for i in range(ny):
        recs = output_records(records, i)
        res = iv4_block(recs, na, nb, nk)
        a, bs = _split(res.theta, na, nb)
        e = arx_residuals(recs, a, bs, nk, n0)
        resid.append(float(e @ e))
        targets.append(stacked_target(recs, n0))
        blocks.append(block_from_theta(res.theta, na, nb, nk))
        results.append(res)
    covs = [r.covariance for r in results]
    model = assemble_model("iv", records, blocks, resid, targets, covs, {})
    model.info = {
        "method": "IV4 instrumental variables",
        "orders": {"na": na, "nb": nb, "nk": nk},
        "n_records": len(records),
        "n_samples": int(sum(r.n_samples for r in records)),
        "n_used": int(targets[0].shape[0]),
        "first_sample": n0,
        "prefilter": [r.prefilter.tolist() for r in results],
        "prefiltered_variance": [r.sigma2 for r in results],
        "condition_number": [r.condition for r in results],
    }
    return model
