"""One output's recursive estimation: normalisation, buffers, kernel calls, units back.

Internal to :mod:`sysdiag.identify.recursive.estimators`; see that module for the algorithms.
"""

from __future__ import annotations

import numpy as np

from sysdiag.errors import EstimationError
from sysdiag.identify.recursive.steps import S_REJECTED, STATE_SIZE
from sysdiag.model.types import PolyBlock, PolyOrders


def _rms(x: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(np.square(x), axis=0))


def run_output(
    u,
    y,
    orders,
    method,
    lam,
    drift,
    theta0,
    p0,
    r_given,
    normalize,
    kern,
    chunk,
    report,
    done0,
    oe_form="prefiltered",
    contraction=0.98,
) -> dict:
    """Recursive estimation of output ``y`` from all inputs ``u``.

    Parameters
    ----------
    u : ndarray, shape (N, nu)
        Inputs.
    y : ndarray, shape (N,)
        The output.
    orders : dict
        ``na``, ``nb``, ``nf``, ``nk`` (see ``estimators._orders``).
    method : {"rls", "kalman", "rpem"}
        Recursion.
    lam, drift : float
        Forgetting factor and random-walk variance (kalman only, physical units).
    theta0 : ndarray, shape (d,)
        Initial estimate, physical units.
    p0 : float
        Initial covariance multiple of the identity (normalised units).
    r_given : float or None
        Known noise variance, physical units.
    normalize : bool
        Divide signals by their RMS.
    kern : dict
        Kernels (plain or compiled), see :func:`~sysdiag.identify.recursive.kernels.kernels`.
    chunk : int
        Samples per kernel call.
    report : callable or None
        ``report(done)`` after each chunk, ``done`` offset by ``done0``.
    done0 : int
        Samples of earlier outputs, for the progress count.
    oe_form : {"prefiltered", "gradient"}
        Output-error recursion (rpem); ``"prefiltered"`` needs one input.
    contraction : float
        ``rho`` of the prefiltered form.

    Returns
    -------
    dict
        ``theta``, ``std`` (N, d); ``sigma2``, ``eps`` (N,); ``cov`` (d, d) final covariance;
        ``block`` the final PolyBlock; ``scales`` and ``rejected`` (skipped updates).
    """
    n, nu = u.shape
    na, nb, nf = orders["na"], orders["nb"], orders["nf"]
    d = na + sum(nb) + sum(nf)
    su = _rms(u) if normalize else np.ones(nu)
    sy = float(_rms(y)) if normalize else 1.0
    if sy == 0.0 or np.any(su[np.asarray(nb) > 0] == 0.0):
        raise EstimationError(
            "recursive estimation: an input or the output is identically zero",
            hint="check the channels, or leave the zero input out",
        )
    su = np.where(su == 0.0, 1.0, su)
    us = np.ascontiguousarray(u / su)
    ys = np.ascontiguousarray(y / sy)
    scale = np.ones(d)  # theta_physical = scale * theta_normalised
    off = na
    for j in range(nu):
        scale[off : off + nb[j]] = sy / su[j]
        off += nb[j]
    theta = np.ascontiguousarray(theta0 / scale)
    P = p0 * np.eye(d)
    state = np.zeros(STATE_SIZE)
    # (theta, diag(P), sigma2, eps) after every sample, filled by the kernel
    trajectory = (np.empty((n, d)), np.empty((n, d)), np.empty(n), np.empty(n))
    estimate = (theta, P, float(lam), state)
    if method == "rpem" and oe_form == "gradient":
        kernel, args = _oe_gradient_args(us, ys, orders, estimate, kern)
    elif method == "rpem":
        kernel, args = _oe_prefiltered_args(us, ys, orders, estimate, contraction, kern)
    else:
        q = (drift / scale**2) if method == "kalman" else np.zeros(d)
        r_fixed = -1.0 if r_given is None else r_given / sy**2
        kernel, args = _arx_args(us, ys, orders, estimate, q, r_fixed, kern)

    for t0 in range(0, n, chunk):
        t1 = min(t0 + chunk, n)
        kernel(*args, t0, t1, trajectory)
        if report is not None:
            report(done0 + t1)
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(P))):
        raise EstimationError(
            f"recursive estimation ({method}) diverged: non-finite estimate",
            hint="lower p0, raise the forgetting factor, or check the excitation",
        )
    theta_out, std_out, sigma2_out, eps_out = trajectory
    sigma2 = sigma2_out[-1]
    # to physical units in place: the trajectory arrays are the big ones
    kern["to_physical"](theta_out, std_out, sigma2_out, eps_out, scale, float(sy))
    return {
        "theta": theta_out,
        "std": std_out,
        "sigma2": sigma2_out,
        "eps": eps_out,
        "cov": (P * sigma2) * np.outer(scale, scale),
        "block": PolyBlock.from_parameters(theta * scale, _poly_orders(orders)),
        "scales": {"u": su.tolist(), "y": sy},
        "rejected": int(state[S_REJECTED]),
    }


def _arx_args(us, ys, orders, estimate, q, r_fixed, kern):
    """The ARX (rls / kalman) kernel and its arguments before ``t0, t1, trajectory``."""
    nu = us.shape[1]
    na, nb, nk = orders["na"], orders["nb"], orders["nk"]
    pad = max(1, na, *(k + b - 1 for k, b in zip(nk, nb, strict=True)))
    upad = np.concatenate([np.zeros((pad, nu)), us])
    ypad = np.concatenate([np.zeros(pad), ys])
    nb_a, nk_a = np.asarray(nb, dtype=np.int64), np.asarray(nk, dtype=np.int64)
    boff = np.concatenate([[0], np.cumsum(nb_a)[:-1]]).astype(np.int64)
    theta, P, lam, state = estimate
    phi = np.zeros(theta.shape[0])
    layout = (upad, ypad, na, nb_a, nk_a, boff, pad)
    return kern["arx"], (*layout, theta, P, lam, q, float(r_fixed), state, phi)


def _oe_gradient_args(us, ys, orders, estimate, kern):
    """The gradient-form output-error kernel and its arguments before ``t0, t1, trajectory``."""
    n, nu = us.shape
    nb, nk, nf = orders["nb"], orders["nk"], orders["nf"]
    d = estimate[0].shape[0]
    # deepest look-back: the gradient at t - nf of the state correction
    pad = max(1, *(k + b - 1 for k, b in zip(nk, nb, strict=True)), *nf) + max(nf)
    upad = np.ascontiguousarray(np.vstack([np.zeros((pad, nu)), us]))
    w, uf, wf = (np.zeros((n + pad, nu)) for _ in range(3))
    nb_a, nk_a, nf_a = (np.asarray(v, dtype=np.int64) for v in (nb, nk, nf))
    boff = np.concatenate([[0], np.cumsum(nb_a)[:-1]]).astype(np.int64)
    foff = (sum(nb) + np.concatenate([[0], np.cumsum(nf_a)[:-1]])).astype(np.int64)
    phi, psi, theta_new, work = np.zeros(d), np.zeros(d), np.zeros(d), np.zeros((2, max(nf) + 1))
    layout = (upad, ys, nb_a, nk_a, nf_a, boff, foff, pad)
    return kern["oe_gradient"], (*layout, *estimate, w, uf, wf, phi, psi, theta_new, work)


def _oe_prefiltered_args(us, ys, orders, estimate, rho, kern):
    """The prefiltered output-error kernel and its arguments before ``t0, t1, trajectory``."""
    n = us.shape[0]
    nb, nk, nf = orders["nb"][0], orders["nk"][0], orders["nf"][0]
    pad = max(1, nk + nb - 1, nf)
    upad = np.concatenate([np.zeros(pad), us[:, 0]])
    ypad = np.concatenate([np.zeros(pad), ys])
    uc, yc = np.zeros(n + pad), np.zeros(n + pad)
    d = estimate[0].shape[0]
    c = estimate[0][nb:] * float(rho) ** np.arange(1, nf + 1)
    phi, theta_new, work = np.zeros(d), np.zeros(d), np.zeros((2, nf + 1))
    layout = (upad, ypad, nb, nk, nf, pad, float(rho))
    return kern["oe_prefiltered"], (*layout, *estimate, uc, yc, c, phi, theta_new, work)


def _poly_orders(orders: dict) -> PolyOrders:
    """The block orders of a recursive estimate (no ``C``, ``D``)."""
    nb, nf, nk = (tuple(orders[k]) for k in ("nb", "nf", "nk"))
    return PolyOrders(orders["na"], nb, 0, 0, nf, nk)
