"""One output's recursive estimation: normalisation, buffers, kernel calls, units back.

Internal to :mod:`sysdiag.identify.recursive.estimators`; see that module for the algorithms.
"""

from __future__ import annotations

import numpy as np

from sysdiag.errors import EstimationError
from sysdiag.identify.recursive.kernels import STATE_SIZE
from sysdiag.model.types import PolyBlock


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
        ``na``, ``nb``, ``nf``, ``nk`` (see ``recursive._orders``).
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
        Kernels (plain or compiled), see :func:`recursive_kernels.kernels`.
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
    outs = (np.empty((n, d)), np.empty((n, d)), np.empty(n), np.empty(n))
    if method == "rpem" and oe_form == "gradient":
        call = _oe_gradient_call(us, ys, orders, theta, P, lam, state, kern, outs)
    elif method == "rpem":
        call = _oe_prefiltered_call(us, ys, orders, theta, P, lam, contraction, state, kern, outs)
    else:
        q = (drift / scale**2) if method == "kalman" else np.zeros(d)
        r_fixed = -1.0 if r_given is None else r_given / sy**2
        call = _arx_call(us, ys, orders, theta, P, lam, q, r_fixed, state, kern, outs)

    for t0 in range(0, n, chunk):
        t1 = min(t0 + chunk, n)
        call(t0, t1)
        if report is not None:
            report(done0 + t1)
    if not (np.all(np.isfinite(theta)) and np.all(np.isfinite(P))):
        raise EstimationError(
            f"recursive estimation ({method}) diverged: non-finite estimate",
            hint="lower p0, raise the forgetting factor, or check the excitation",
        )
    theta_out, std_out, sigma2_out, eps_out = outs
    sigma2 = sigma2_out[-1]
    # to physical units in place: the trajectory arrays are the big ones
    theta_out *= scale
    np.maximum(std_out, 0.0, out=std_out)  # diag(P) -> std
    std_out *= sigma2_out[:, None]
    np.sqrt(std_out, out=std_out)
    std_out *= scale
    sigma2_out *= sy**2
    eps_out *= sy
    return {
        "theta": theta_out,
        "std": std_out,
        "sigma2": sigma2_out,
        "eps": eps_out,
        "cov": (P * sigma2) * np.outer(scale, scale),
        "block": _block(theta * scale, orders, nu),
        "scales": {"u": su.tolist(), "y": sy},
        "rejected": int(state[2]),
    }


def _arx_call(us, ys, orders, theta, P, lam, q, r_fixed, state, kern, outs):
    """Buffers of the ARX (rls / kalman) kernel and a ``call(t0, t1)`` running it."""
    n, nu = us.shape
    na, nb, nk = orders["na"], orders["nb"], orders["nk"]
    pad = max(1, na, *(k + b - 1 for k, b in zip(nk, nb, strict=True)))
    upad = np.concatenate([np.zeros((pad, nu)), us])
    ypad = np.concatenate([np.zeros(pad), ys])
    nb_a, nk_a = np.asarray(nb, dtype=np.int64), np.asarray(nk, dtype=np.int64)
    boff = np.concatenate([[0], np.cumsum(nb_a)[:-1]]).astype(np.int64)
    phi = np.zeros(theta.shape[0])
    arx = kern["arx"]

    def call(t0: int, t1: int) -> None:
        arx(
            upad,
            ypad,
            na,
            nb_a,
            nk_a,
            boff,
            pad,
            theta,
            P,
            float(lam),
            q,
            float(r_fixed),
            state,
            phi,
            t0,
            t1,
            *outs,
        )

    return call


def _oe_gradient_call(us, ys, orders, theta, P, lam, state, kern, outs):
    """Buffers of the gradient-form output-error kernel and a ``call(t0, t1)`` running it."""
    n, nu = us.shape
    nb, nk, nf = orders["nb"], orders["nk"], orders["nf"]
    d = theta.shape[0]
    # deepest look-back: the gradient at t - nf of the state correction
    pad = max(1, *(k + b - 1 for k, b in zip(nk, nb, strict=True)), *nf) + max(nf)
    upad = np.ascontiguousarray(np.vstack([np.zeros((pad, nu)), us]))
    w, uf, wf = (np.zeros((n + pad, nu)) for _ in range(3))
    nb_a, nk_a, nf_a = (np.asarray(v, dtype=np.int64) for v in (nb, nk, nf))
    boff = np.concatenate([[0], np.cumsum(nb_a)[:-1]]).astype(np.int64)
    foff = (sum(nb) + np.concatenate([[0], np.cumsum(nf_a)[:-1]])).astype(np.int64)
    phi, psi, theta_new = np.zeros(d), np.zeros(d), np.zeros(d)
    work = np.zeros((2, max(nf) + 1))
    oe = kern["oe_gradient"]

    def call(t0: int, t1: int) -> None:
        oe(
            upad,
            ys,
            nb_a,
            nk_a,
            nf_a,
            boff,
            foff,
            pad,
            theta,
            P,
            float(lam),
            state,
            w,
            uf,
            wf,
            phi,
            psi,
            theta_new,
            work,
            t0,
            t1,
            *outs,
        )

    return call


def _oe_prefiltered_call(us, ys, orders, theta, P, lam, rho, state, kern, outs):
    """Buffers of the prefiltered output-error kernel and a ``call(t0, t1)`` running it."""
    n = us.shape[0]
    nb, nk, nf = orders["nb"][0], orders["nk"][0], orders["nf"][0]
    pad = max(1, nk + nb - 1, nf)
    upad = np.concatenate([np.zeros(pad), us[:, 0]])
    ypad = np.concatenate([np.zeros(pad), ys])
    uc, yc = np.zeros(n + pad), np.zeros(n + pad)
    c = theta[nb:] * float(rho) ** np.arange(1, nf + 1)
    phi, theta_new = np.zeros(theta.shape[0]), np.zeros(theta.shape[0])
    work = np.zeros((2, nf + 1))
    oe = kern["oe_prefiltered"]

    def call(t0: int, t1: int) -> None:
        oe(
            upad,
            ypad,
            nb,
            nk,
            nf,
            pad,
            float(rho),
            theta,
            P,
            float(lam),
            state,
            uc,
            yc,
            c,
            phi,
            theta_new,
            work,
            t0,
            t1,
            *outs,
        )

    return call


def _block(theta: np.ndarray, orders: dict, nu: int) -> PolyBlock:
    """The PolyBlock of a parameter vector laid out as ``a, b_j.., f_j..``."""
    na, nb, nf = orders["na"], orders["nb"], orders["nf"]
    a = np.concatenate([[1.0], theta[:na]])
    off = na
    bs = []
    for j in range(nu):
        bs.append(theta[off : off + nb[j]].copy())
        off += nb[j]
    fs = []
    for j in range(nu):
        fs.append(np.concatenate([[1.0], theta[off : off + nf[j]]]))
        off += nf[j]
    return PolyBlock(a, bs, [1.0], [1.0], fs, orders["nk"])


def throughput(
    method: str = "rls",
    n_samples: int = 1_000_000,
    n_params: int = 8,
    jit: bool | None = None,
    seed: int = 0,
) -> float:
    """Benchmark: samples per second of :func:`fit_recursive` on a synthetic record.

    Parameters
    ----------
    method : {"rls", "kalman", "prefiltered", "gradient"}
        The recursion (the last two are the rpem forms).
    n_samples : int, optional
        Record length.
    n_params : int, optional
        Even number of parameters: ``na = nb = n_params / 2`` (ARX) or ``nb = nf = n_params /
        2`` (OE), one input and one output.
    jit : bool, optional
        As in :func:`fit_recursive`; compilation happens on a short warm-up run, not timed.
    seed : int, optional
        Seed of the white input and noise.

    Returns
    -------
    float
        ``n_samples`` divided by the wall-clock time of one estimation.
    """
    import time

    from scipy import signal

    from sysdiag.data import IOData
    from sysdiag.identify.config import IdentifyConfig
    from sysdiag.identify.recursive.estimators import fit_recursive

    half = n_params // 2
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n_samples)
    radii = np.linspace(0.9, 0.5, half)
    poles = radii * np.exp(1j * np.linspace(0.3, 2.5, half))
    den = np.real(np.poly(np.concatenate([poles[: (half + 1) // 2], poles[: half // 2].conj()])))
    y = signal.lfilter(np.r_[0.0, np.ones(half)], den, u) + 0.1 * rng.standard_normal(n_samples)
    data = IOData(u, y, 1.0)
    if method in ("rls", "kalman"):
        cfg = IdentifyConfig(structure="rls", rls_method=method, na=half, nb=half, nk=1,
                             forgetting=0.999, drift=1e-8)  # fmt: skip
        kw = {}
    else:
        cfg = IdentifyConfig(structure="rls", rls_method="rpem", nb=half, nf=half, nk=1,
                             forgetting=0.999)  # fmt: skip
        kw = {"oe_form": method}
    fit_recursive(data.select(0, 100), cfg, jit=jit, **kw)
    start = time.perf_counter()
    fit_recursive(data, cfg, jit=jit, **kw)
    return n_samples / (time.perf_counter() - start)
