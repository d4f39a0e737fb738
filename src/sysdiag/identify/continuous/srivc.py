"""Continuous-time transfer functions from sampled data: SRIVC, then PEM on the s-domain model.

The model is ``G(s) = B(s) / A(s) exp(-s tau)`` with ``A`` monic of degree ``n`` (``np``) and
``B`` of degree ``m`` (``nz``), output error ``y = G u + e``. The simplified refined
instrumental-variable method (SRIVC; Young & Jakeman 1980, Garnier & Wang 2008) iterates

1. prefilter ``u`` and ``y`` through the state-variable filters ``s^i / A_k(s)``
   (``i = 0..n``), simulated exactly for the input's hold (ZOH or FOH) and with a first-order
   hold for the output;
2. simulate the auxiliary model ``x = B_k / A_k u`` and filter it likewise;
3. solve the instrumental-variable equations ``sum zeta phi^T theta = sum zeta y_f^(n)`` with
   ``phi = [-y_f^(n-1) .. -y_f^(0), u_f^(m) .. u_f^(0)]`` and the instrument ``zeta`` the same
   with ``x_f`` for ``y_f``;

starting from the filter ``(s + lambda)^n`` (the first step is then the SVF least-squares
estimate). Time is scaled by ``lambda`` for the conditioning of the normal equations. The
estimate is refined by Gauss-Newton/Levenberg-Marquardt (:func:`scipy.optimize.least_squares`)
on the output error of the model's exact discretisation (:func:`sysdiag.model.continuous.
discretize_tf`), the delay ``tau`` included when estimated; the covariance is
``sigma^2 (J^T J)^-1`` with ``J`` the Jacobian of the simulated output at the optimum.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize, signal

from sysdiag.data import IOData
from sysdiag.errors import EstimationError, InputDataError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.criteria import information_criteria, nrmse_fit
from sysdiag.model.continuous import ContinuousModel, discretize_tf
from sysdiag.model.types import Model

#: SRIVC stops when the parameters change by less than this (relative).
SRIVC_TOL = 1e-7
#: Tolerances of the PEM refinement (scipy's ftol, xtol, gtol).
PEM_TOL = 1e-12
#: Poles of the initial ARX model slower than this fraction of Nyquist set the filter.
LAMBDA_CLIP = (1e-4, 0.5)


def fit_tf(records: list[IOData], cfg: IdentifyConfig, progress=None) -> Model:
    """Estimate a continuous transfer function from one or more single-input records.

    Parameters
    ----------
    records : list of IOData
        Preprocessed records (one input, one output; same ``ts``).
    cfg : IdentifyConfig
        ``np`` (poles), ``nz`` (zeros), ``delay``, ``hold``, ``srivc_iterations``,
        ``filter_cutoff``, ``max_iter``.
    progress : callable, optional
        ``progress(done, total)`` per SRIVC iteration.

    Returns
    -------
    Model
        Structure ``tf``: its ``poly`` block is the exact discretisation (OE form) and its
        ``continuous`` the s-domain model with covariance.

    Raises
    ------
    InputDataError
        Not one input and one output, no ``np``, ``nz > np``, a delay with FOH.
    EstimationError
        The estimate is unstable or the refinement fails.
    """
    n, m = _orders(cfg)
    for k, r in enumerate(records):
        if r.u.shape[1] != 1 or r.y.shape[1] != 1:
            raise InputDataError(
                f"dataset {k + 1}: a continuous transfer function (structure tf) takes one input "
                f"and one output, not {r.u.shape[1]} and {r.y.shape[1]}"
            )
    if cfg.delay and cfg.hold != "zoh":
        raise InputDataError(
            "identify.delay needs identify.hold: zoh (a first-order hold "
            "interpolates whole samples only)"
        )
    ts = float(records[0].ts)
    us = [r.u[:, 0].astype(float) for r in records]
    ys = [r.y[:, 0].astype(float) for r in records]
    tau0 = 0.0
    if cfg.delay:
        from sysdiag.identify.order import estimate_delay

        nk = estimate_delay(records)
        tau0 = max(nk - (1 if m < n else 0), 0) * ts
    shift = int(round(tau0 / ts))
    us_shifted = [np.concatenate([np.zeros(shift), u[: len(u) - shift]]) for u in us]
    lam = cfg.filter_cutoff or _initial_cutoff(us_shifted, ys, n, ts)
    theta0, srivc_iter, srivc_conv = srivc(
        us_shifted, ys, n, m, ts, lam, cfg.hold, cfg.srivc_iterations, progress
    )
    if cfg.delay:
        theta0 = np.concatenate([theta0, [tau0]])
    theta, jac, res, pem = _refine(us, ys, theta0, n, m, ts, cfg)
    nsamp = res.size
    p = theta.size
    sigma2 = float(res @ res / max(nsamp - p, 1))
    cov = _covariance(jac, sigma2)
    names = [f"a{i}" for i in range(1, n + 1)] + [f"b{j}" for j in range(m + 1)]
    if cfg.delay:
        names.append("tau")
    cm = ContinuousModel(
        kind="tf",
        hold=cfg.hold,
        names=names,
        values=theta,
        covariance=cov,
        units=_units(n, m, cfg.delay),
        n_poles=n,
        n_zeros=m,
        delay=0.0,
    )
    return build_model(
        cm,
        records,
        res,
        sigma2,
        cfg.structure,
        {
            "method": "srivc+pem",
            "filter_cutoff_rad_s": float(lam),
            "srivc_iterations": srivc_iter,
            "srivc_converged": srivc_conv,
            "srivc_estimate": theta0.tolist(),
            **pem,
        },
    )


def build_model(cm: ContinuousModel, records, res, sigma2, structure, info) -> Model:
    """The Model of a continuous estimate: exact discretisation, mapped covariance, fit."""
    ts = float(records[0].ts)
    disc = cm.discretize(ts)
    poly = disc if isinstance(disc, list) else None
    ss = None if poly is not None else disc
    model = Model(
        structure=structure,
        ts=ts,
        inputs=list(records[0].inputs),
        outputs=list(records[0].outputs),
        poly=poly,
        ss=ss,
        noise_variance=np.atleast_1d(sigma2),
        covariance=cm.discrete_covariance(ts),
        continuous=cm,
    )
    from sysdiag.model.simulate import simulate

    y = np.vstack([r.y for r in records])
    y_sim = np.vstack([simulate(model, r.u) for r in records])
    e = np.asarray(res, dtype=float).reshape(y.shape[0], -1) if res.size == y.size else y - y_sim
    fit = information_criteria(e, cm.values.size)
    with np.errstate(all="ignore"):
        sim = [float(v) if math.isfinite(v) else None for v in nrmse_fit(y, y_sim)]
    fit.update(
        fit_percent=sim,
        fit_percent_simulation=sim,
        fit_percent_prediction=sim,
        fit_percent_basis="simulation",
    )
    model.fit = fit
    poles = np.roots(cm.tf()[1]) if not cm.is_state_space else np.linalg.eigvals(cm.matrices()[0])
    info = dict(info)
    info["poles_s"] = [[float(p.real), float(p.imag)] for p in poles]
    info.setdefault("n_records", len(records))
    model.info = info
    return model


def _orders(cfg: IdentifyConfig) -> tuple[int, int]:
    if cfg.np is None or cfg.np < 1:
        raise InputDataError("structure tf needs the number of poles: identify.np (--np) >= 1")
    m = 0 if cfg.nz is None else int(cfg.nz)
    if m > cfg.np:
        raise InputDataError(
            f"identify.nz ({m}) must not exceed identify.np ({cfg.np}): an "
            "improper transfer function"
        )
    return int(cfg.np), m


def _units(n: int, m: int, delay: bool) -> list[str]:
    units = [f"s^-{i}" for i in range(1, n + 1)] + [""] * (m + 1)
    return units + (["s"] if delay else [])


# --- SRIVC ---------------------------------------------------------------------------------------


def _filter(x: np.ndarray, num: np.ndarray, den: np.ndarray, ts: float, hold: str) -> np.ndarray:
    bq, fq, nk = discretize_tf(num, den, ts, hold)
    return signal.lfilter(np.concatenate([np.zeros(nk), bq]), fq, x)


def _svf(x: np.ndarray, den: np.ndarray, order: int, ts: float, hold: str) -> np.ndarray:
    """``s^i / den(s) x`` for ``i = 0..order``, one column each."""
    return np.column_stack(
        [_filter(x, np.r_[1.0, np.zeros(i)], den, ts, hold) for i in range(order + 1)]
    )


def srivc(
    us,
    ys,
    n: int,
    m: int,
    ts: float,
    lam: float,
    hold: str = "zoh",
    max_iter: int = 30,
    progress=None,
) -> tuple[np.ndarray, int, bool]:
    """SRIVC estimate ``[a_1..a_n, b_0..b_m]`` (module docstring).

    Parameters
    ----------
    us, ys : list of ndarray
        Input and output of each record.
    n, m : int
        Numbers of poles and zeros.
    ts : float
        Sample time.
    lam : float
        Cutoff of the initial filter ``(s + lam)^n`` in rad/s (also the time scaling).
    hold : {"zoh", "foh"}
        The input's inter-sample behaviour.
    max_iter : int
        Largest number of iterations.

    Returns
    -------
    (ndarray, int, bool)
        Parameters (unscaled), iterations done, whether the change fell below ``SRIVC_TOL``.
    """
    tsn = ts * lam  # time in units of 1 / lam
    den = np.poly(-np.ones(n))  # (s' + 1)^n
    num = None
    theta = None
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        phis, zetas, targets = [], [], []
        for u, y in zip(us, ys, strict=True):
            yf = _svf(y, den, n, tsn, "foh")
            uf = _svf(u, den, m, tsn, hold)
            if num is None:
                xf = yf  # first pass: least squares (the instrument is the regressor)
            else:
                x = _filter(u, num, den, tsn, hold)
                xf = _svf(x, den, n, tsn, "foh")
            phis.append(np.hstack([-yf[:, n - 1 :: -1][:, :n], uf[:, ::-1]]))
            zetas.append(np.hstack([-xf[:, n - 1 :: -1][:, :n], uf[:, ::-1]]))
            targets.append(yf[:, n])
        phi, zeta, target = (np.concatenate(v) for v in (phis, zetas, targets))
        try:
            new = np.linalg.solve(zeta.T @ phi, zeta.T @ target)
        except np.linalg.LinAlgError as exc:
            raise EstimationError(
                "SRIVC: singular instrumental-variable equations",
                hint="check the excitation and the orders",
            ) from exc
        den_new = _stable(np.concatenate([[1.0], new[:n]]))
        num = new[n:]
        change = (
            np.inf
            if theta is None
            else np.max(np.abs(new - theta)) / max(np.max(np.abs(new)), 1e-300)
        )
        theta, den = new, den_new
        if progress is not None:
            progress(it, max_iter)
        if change < SRIVC_TOL and it > 1:
            converged = True
            break
    a = theta[:n] * lam ** np.arange(1, n + 1)
    b = theta[n:] * lam ** (n - m + np.arange(m + 1))
    return np.concatenate([a, b]), it, converged


def _stable(den: np.ndarray) -> np.ndarray:
    """The polynomial with its right-half-plane roots mirrored (the filters must be stable)."""
    roots = np.roots(den)
    if np.all(roots.real < 0):
        return den
    roots = np.where(roots.real >= 0, -np.abs(roots.real) - 1e-6 + 1j * roots.imag, roots)
    return np.real(np.poly(roots))


def _initial_cutoff(us, ys, n: int, ts: float) -> float:
    """A filter cutoff from the poles of a least-squares ARX(n, n) model: their largest
    continuous-time magnitude, clipped to ``LAMBDA_CLIP`` of Nyquist (rad/s)."""
    rows, targets = [], []
    for u, y in zip(us, ys, strict=True):
        nn = len(y)
        cols = [-y[n - k : nn - k] for k in range(1, n + 1)]
        cols += [u[n - k : nn - k] for k in range(0, n + 1)]
        rows.append(np.column_stack(cols))
        targets.append(y[n:])
    theta = np.linalg.lstsq(np.vstack(rows), np.concatenate(targets), rcond=None)[0]
    z = np.roots(np.concatenate([[1.0], theta[:n]]))
    z = z[np.abs(z) > 1e-12]
    nyq = math.pi / ts
    if z.size == 0:
        return LAMBDA_CLIP[1] * nyq
    s = np.abs(np.log(z.astype(complex))) / ts
    return float(np.clip(np.max(s), LAMBDA_CLIP[0] * nyq, LAMBDA_CLIP[1] * nyq))


# --- PEM refinement ------------------------------------------------------------------------------


def simulate_tf(
    theta, u, n: int, m: int, ts: float, hold: str, delay_free: bool, tau_fixed: float = 0.0
) -> np.ndarray:
    """Output of the discretised ``B/A exp(-s tau)`` (zero initial state) to ``u``."""
    den = np.concatenate([[1.0], theta[:n]])
    num = theta[n : n + m + 1]
    tau = float(theta[n + m + 1]) if delay_free else tau_fixed
    bq, fq, nk = discretize_tf(num, den, ts, hold, max(tau, 0.0), delay_free)
    return signal.lfilter(np.concatenate([np.zeros(nk), bq]), fq, u)


def _refine(us, ys, theta0, n, m, ts, cfg: IdentifyConfig):
    delay = bool(cfg.delay)

    def resid(theta):
        if delay and theta[-1] < 0:
            theta = theta.copy()
            theta[-1] = 0.0
        with np.errstate(all="ignore"):
            out = np.concatenate(
                [
                    y - simulate_tf(theta, u, n, m, ts, cfg.hold, delay)
                    for u, y in zip(us, ys, strict=True)
                ]
            )
        return np.where(np.isfinite(out), out, 1e150)

    scale = np.maximum(np.abs(theta0), 1e-8)
    lower = np.full(theta0.size, -np.inf)
    if delay:
        lower[-1] = 0.0
    try:
        sol = optimize.least_squares(
            resid,
            theta0,
            jac="2-point",
            method="trf" if delay else "lm",
            x_scale=scale,
            bounds=(lower, np.inf),
            ftol=PEM_TOL,
            xtol=PEM_TOL,
            gtol=PEM_TOL,
            max_nfev=max(cfg.max_iter, 1) * (theta0.size + 1) * 2,
        )
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise EstimationError(f"continuous PEM refinement failed ({exc})") from exc
    theta = sol.x
    if not np.all(np.roots(np.concatenate([[1.0], theta[:n]])).real < 0):
        raise EstimationError(
            "the continuous transfer function is unstable (poles in the right half plane)",
            hint="try other orders (--np/--nz) or better excitation",
        )
    info = {
        "iterations": int(sol.nfev),
        "converged": bool(sol.status > 0),
        "stop_reason": str(sol.message),
        "refinement": "least squares on the output error of the exact discretisation",
        "covariance": "sigma^2 (J^T J)^-1 of the continuous parameters, sigma^2 = SSE / (N - d)",
    }
    return theta, sol.jac, sol.fun, info


def _covariance(jac: np.ndarray, sigma2: float) -> np.ndarray:
    jac = np.asarray(jac, dtype=float)
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    s_inv = np.where(s > s[0] * 1e-12, 1.0 / s, 0.0)
    return sigma2 * (vt.T * s_inv**2) @ vt
