"""Prediction-error method for ARMAX, OE, BJ and the general polynomial model.

Each output ``i`` is estimated on its own (sysdiag's polynomial blocks do not couple outputs)
by minimising the sum over all records of the squared one-step prediction errors
``e = D/C (A y - sum_j B_j/F_j q^-nk_j u_j)`` (zero initial conditions, see
:mod:`sysdiag.identify.pem.predictor` for the exact gradient).

Search
------
Levenberg-Marquardt-damped Gauss-Newton. Each iteration triangularises the Jacobian ``J``
(``J = Q R`` by chunked Householder QR, never the normal equations) and solves the damped
least-squares problem ``min ||Q^T e + R p||^2 + lambda ||S p||^2`` (``S`` the column norms of
``J``, so the damping is scale free) as a small ``2d x d`` least-squares problem. A trial point
whose ``C``, ``D`` or ``F_j`` has roots outside the unit circle is stabilised by reflecting them
inside (MATLAB's approach); the trial is accepted only if the loss decreases, otherwise lambda
grows tenfold (shorter, more gradient-like step) up to ``LM_LAMBDA_MAX``. Accepted steps divide
lambda by ten.

Stopping and outcome
--------------------
* converged: the Gauss-Newton expected relative improvement ``||J p_GN||^2 / SSE`` (the squared
  Gauss-Newton step length measured in the metric of the predictions, ``||Q^T e||^2`` when
  ``J`` has full rank) is
  below ``tol``, or an almost undamped step (lambda <= ``LM_UNDAMPED``) changed the loss by less
  than ``tol`` relative, or no decrease is possible any more while the expected improvement is
  below ``NUMERICAL_FLOOR`` or the loss is rounding (``ROUNDING_LOSS`` of the output's sum of
  squares: noise-free data fitted exactly) -- a minimum to machine precision;
* ``max_iter`` reached while the loss still decreased, or the search stalled after having
  decreased the loss: the model is returned with ``info["converged"] = False`` and a message in
  ``info["warnings"]`` -- the caller decides what to do with it (``sysdiag identify``: exit 3
  unless ``identify.allow_unconverged``);
* :class:`~sysdiag.errors.EstimationError` (exit 3): a non-finite loss at the start, no
  decrease at all from the start point while the optimality test fails, or a numerically
  singular Jacobian at the estimate (parameters not identifiable: no excitation, too high
  orders, pole-zero cancellation).

Uncertainty: ``covariance = sigma^2 (J^T J)^-1`` at the estimate with
``sigma^2 = SSE / (N - d)`` per output (``N`` all samples of all records, ``d`` the block's
parameters), block diagonal over outputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_triangular
from threadpoolctl import threadpool_limits

from sysdiag.data import IOData, check_records
from sysdiag.errors import ConfigError, EstimationError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.criteria import information_criteria, nrmse_fit
from sysdiag.identify.pem.predictor import combine, gradient_signals, stabilize, triangularize
from sysdiag.identify.pem.start import start_candidates
from sysdiag.model.predictor import one_step_errors, simulate_block
from sysdiag.model.types import Model, PolyBlock, PolyOrders

PEM_STRUCTURES = ("armax", "oe", "bj", "poly")
#: Orders each structure needs, and orders it does not have (must be unset or 0).
REQUIRED_ORDERS = {
    "armax": ("na", "nb", "nc"),
    "oe": ("nb", "nf"),
    "bj": ("nb", "nc", "nd", "nf"),
    "poly": ("nb",),
}
ABSENT_ORDERS = {"armax": ("nd", "nf"), "oe": ("na", "nc", "nd"), "bj": ("na",), "poly": ()}
#: Default input delay (no direct feedthrough), as MATLAB's.
DEFAULT_NK = 1
#: Levenberg-Marquardt damping: start, bounds and factors.
LM_LAMBDA0 = 1e-3
LM_LAMBDA_MIN = 1e-10
LM_LAMBDA_MAX = 1e8
LM_UP = 10.0
LM_DOWN = 0.1
#: Steps with at most this damping count as Gauss-Newton steps for the loss-change test.
LM_UNDAMPED = 1e-2
#: Expected relative improvement regarded as zero when no step decreases the loss any more.
NUMERICAL_FLOOR = 1e-9
#: Loss relative to the output's sum of squares at which the errors are rounding (noise-free
#: data fitted exactly: ``(1000 eps)^2``); there no step can decrease it and the expected
#: improvement, relative to a loss of rounding errors, means nothing.
ROUNDING_LOSS = (1e3 * np.finfo(float).eps) ** 2
#: Default BLAS threads of a fit: the tall-skinny QR factorisations and dot products gain nothing
#: from threads (OE(2,2,1) on 1e5 samples: no faster with 2 on 2 cores), and oversubscribed
#: BLAS threads slow them down up to tenfold.
BLAS_THREADS = 1
#: Final losses of two starts within this relative difference are the same minimum: the
#: earlier start (the requested one first) is kept.
START_TIE_RTOL = 1e-6
#: Relative singular value (of the column-scaled Jacobian) below which it counts as singular.
RANK_RTOL = 1e-11

Progress = Callable[[int, int], None]


@dataclass
class SearchResult:
    """Outcome of :func:`minimize` for one output."""

    theta: np.ndarray
    polys: PolyBlock
    errors: list[np.ndarray]
    sse: float
    n_samples: int
    r: np.ndarray
    iterations: int
    converged: bool
    stop_reason: str
    loss_history: list[float]
    warnings: list[str] = field(default_factory=list)
    stabilized_steps: int = 0


def orders_from_config(cfg: IdentifyConfig, n_inputs: int) -> PolyOrders:
    """The block orders of a PEM structure from the config.

    Parameters
    ----------
    cfg : IdentifyConfig
        ``structure`` one of ``PEM_STRUCTURES`` and its orders (``nb``, ``nf``, ``nk`` one
        integer for all inputs or one per input; ``nk`` defaults to 1).
    n_inputs : int
        Number of inputs of the data.

    Returns
    -------
    PolyOrders

    Raises
    ------
    ConfigError
        Unknown structure, a missing order, an order the structure does not have, a per-input
        list of the wrong length, or ``nf > 0`` for an input with ``nb = 0``.
    """
    s = cfg.structure
    if s not in PEM_STRUCTURES:
        raise ConfigError(f"identify.structure '{s}' is not a PEM structure {PEM_STRUCTURES}")
    missing = [k for k in REQUIRED_ORDERS[s] if getattr(cfg, k) is None]
    if missing:
        raise ConfigError(
            f"identify: structure '{s}' needs the orders {', '.join(missing)}",
            hint=f"set {' and '.join(f'identify.{k}' for k in missing)}",
        )
    extra = [k for k in ABSENT_ORDERS[s] if _nonzero(getattr(cfg, k))]
    if extra:
        raise ConfigError(
            f"identify: structure '{s}' has no {', '.join(extra)} (got non-zero orders)",
            hint="use structure 'poly' for the general model",
        )

    def per_input(name: str, default: int) -> tuple[int, ...]:
        v = getattr(cfg, name)
        v = default if v is None else v
        if isinstance(v, int):
            return (int(v),) * n_inputs
        if len(v) != n_inputs:
            raise ConfigError(
                f"identify.{name} has {len(v)} entries but the data {n_inputs} inputs"
            )
        return tuple(int(x) for x in v)

    nb, nf, nk = per_input("nb", 0), per_input("nf", 0), per_input("nk", DEFAULT_NK)
    if any(f > 0 and b == 0 for b, f in zip(nb, nf, strict=True)):
        raise ConfigError("identify.nf > 0 for an input with nb = 0 (no B to divide by F)")
    return PolyOrders(int(cfg.na or 0), nb, int(cfg.nc or 0), int(cfg.nd or 0), nf, nk)


def _nonzero(v) -> bool:
    if v is None:
        return False
    return any(int(x) != 0 for x in ([v] if isinstance(v, int) else v))


def _evaluate(theta: np.ndarray, orders: PolyOrders, records):
    polys = PolyBlock.from_parameters(theta, orders)
    evals = [one_step_errors(polys, u, y) for u, y in records]
    sse = math.fsum(float(np.dot(e, e)) for e, _, _ in evals)
    return polys, evals, sse


def _factor(polys: PolyBlock, records, evals) -> tuple[np.ndarray, np.ndarray]:
    blocks, cols = [], None
    for (u, y), (e, ws, v) in zip(records, evals, strict=True):
        parts = gradient_signals(polys, u, y, e, ws, v)
        cols = parts.columns
        blocks += triangularize(parts, e)
    return combine(blocks, cols)


def _expected_improvement(r: np.ndarray, qte: np.ndarray) -> float:
    """Loss decrease ``||R p_GN||^2`` predicted for the (minimum-norm) Gauss-Newton step.

    Equals ``||Q^T e||^2`` for a full-rank ``R``; for a rank-deficient one only the part of
    ``Q^T e`` in the range of ``R`` counts (the rest of ``Q`` is arbitrary).
    """
    p = np.linalg.lstsq(r, -qte, rcond=None)[0]
    rp = r @ p
    return float(np.dot(rp, rp))


def _damped_step(r: np.ndarray, qte: np.ndarray, scale: np.ndarray, lam: float) -> np.ndarray:
    d = r.shape[0]
    lhs = np.vstack([r, math.sqrt(lam) * np.diag(scale)])
    rhs = np.concatenate([-qte, np.zeros(d)])
    return np.linalg.lstsq(lhs, rhs, rcond=None)[0]


def minimize(
    theta0: np.ndarray,
    orders: PolyOrders,
    records,
    max_iter: int,
    tol: float,
    progress: Progress | None = None,
) -> SearchResult:
    """Damped Gauss-Newton minimisation of the summed squared prediction errors of one output.

    Parameters
    ----------
    theta0 : ndarray
        Start point (``a, b_j, c, d, f_j``); stabilised before use.
    orders : PolyOrders
        Orders of the block.
    records : list of (ndarray, ndarray)
        ``(u_rows (nu, N), y (N,))`` per record.
    max_iter : int
        Largest number of accepted iterations.
    tol : float
        Relative tolerance of the stopping tests (see the module docstring).
    progress : callable, optional
        Called as ``progress(iteration, max_iter)`` after each iteration.

    Returns
    -------
    SearchResult
        Estimate, errors, final ``R`` factor of the Jacobian and the convergence record.

    Raises
    ------
    EstimationError
        Non-finite loss at the start point, or no decrease at all from it.
    """
    n0 = orders.n_start
    n = sum(y.size - n0 for _, y in records)
    y_ss = math.fsum(float(np.dot(y, y)) for _, y in records)
    out = damped_gauss_newton(
        PolyBlock.from_parameters(theta0, orders),
        orders,
        lambda theta: _evaluate(theta, orders, records),
        lambda point: point[2],
        lambda point: _factor(point[0], records, point[1]),
        n, y_ss, max_iter, tol, progress,
    )  # fmt: skip
    polys, evals, sse = out["point"]
    return SearchResult(
        out["theta"], polys, [ev[0][n0:] for ev in evals], sse, n, out["r"], out["iterations"],
        out["converged"], out["stop_reason"], out["loss_history"], out["warnings"],
        out["stabilized_steps"],
    )  # fmt: skip


def damped_gauss_newton(
    polys0: PolyBlock, orders: PolyOrders, evaluate, sse_of, factor_of, n: int, y_ss: float,
    max_iter: int, tol: float, progress: Progress | None = None,
) -> dict:  # fmt: skip
    """The damped Gauss-Newton (Levenberg-Marquardt) search of :func:`minimize`, whatever
    evaluates the loss: in memory, or one pass over a long record per evaluation
    (:mod:`sysdiag.identify.streamed.oe`).

    Parameters
    ----------
    polys0 : PolyBlock
        Start point; stabilised before use.
    orders : PolyOrders
        Its orders.
    evaluate : callable
        ``evaluate(theta) -> point``, the loss and what the factor needs at ``theta``.
    sse_of : callable
        ``sse_of(point)``: the summed squared errors.
    factor_of : callable
        ``factor_of(point) -> (r, qte)``: the triangular factor of the Jacobian and
        ``Q^T e``.
    n : int
        Samples in the loss.
    y_ss : float
        Sum of the squared outputs (the scale of the rounding floor of the loss).
    max_iter, tol, progress
        As for :func:`minimize`.

    Returns
    -------
    dict
        ``theta``, ``point``, ``r`` (the factor at ``theta``), ``iterations``, ``converged``,
        ``stop_reason``, ``loss_history``, ``warnings``, ``stabilized_steps``.

    Raises
    ------
    EstimationError
        Non-finite loss at the start point, or no decrease at all from it.
    """
    polys, changed = stabilize(polys0)
    theta = polys.parameter_vector()
    point = evaluate(theta)
    sse = sse_of(point)
    if not math.isfinite(sse):
        raise EstimationError(
            "PEM: the prediction-error loss at the start point is not finite",
            hint="check the data for NaN/inf values and for a diverging initial model",
        )
    history, lam, it, warnings = [sse / n], LM_LAMBDA0, 0, []
    converged, reason, n_stab = False, "", int(changed)
    while True:
        r, qte = factor_of(point)
        expected = _expected_improvement(r, qte) / sse if sse > 0 else 0.0
        if expected < tol:
            converged, reason = True, "expected improvement below tol"
            break
        if it >= max_iter:
            reason = f"max_iter = {max_iter} reached"
            warnings.append(
                f"PEM stopped at max_iter = {max_iter} while the loss was still decreasing "
                f"(last relative change {_rel_change(history):.3g}, expected further "
                f"relative improvement {expected:.3g}); raise identify.max_iter"
            )
            break
        scale = np.linalg.norm(r, axis=0)
        scale[scale == 0.0] = 1.0
        accepted = False
        while lam <= LM_LAMBDA_MAX:
            p = _damped_step(r, qte, scale, lam)
            trial, moved = stabilize(PolyBlock.from_parameters(theta + p, orders))
            t_theta = trial.parameter_vector()
            with np.errstate(all="ignore"):
                t_point = evaluate(t_theta)
                t_sse = sse_of(t_point)
            if math.isfinite(t_sse) and t_sse < sse:
                accepted, lam_used = True, lam
                lam = max(lam * LM_DOWN, LM_LAMBDA_MIN)
                break
            lam *= LM_UP
        if not accepted:
            if expected < NUMERICAL_FLOOR or sse <= ROUNDING_LOSS * y_ss:
                converged, reason = True, "no further decrease at machine precision"
            elif it == 0:
                raise EstimationError(
                    "PEM: the damped Gauss-Newton search found no decrease of the loss from "
                    f"the start point (expected relative improvement {expected:.3g})",
                    hint="try another identify.init, lower orders or better excitation",
                )
            else:
                reason = "search stalled"
                warnings.append(
                    f"PEM search stalled after {it} iterations: no step decreases the loss "
                    f"although the expected relative improvement is {expected:.3g}"
                )
            break
        it += 1
        n_stab += int(moved)
        rel = (sse - t_sse) / sse
        theta, point, sse = t_theta, t_point, t_sse
        history.append(sse / n)
        if progress is not None:
            progress(it, max_iter)
        if rel < tol and lam_used <= LM_UNDAMPED:
            r, qte = factor_of(point)
            converged, reason = True, "relative loss change below tol"
            break
    return {
        "theta": theta, "point": point, "r": r, "iterations": it, "converged": converged,
        "stop_reason": reason, "loss_history": history, "warnings": warnings,
        "stabilized_steps": n_stab,
    }  # fmt: skip


def _rel_change(history: list[float]) -> float:
    if len(history) < 2 or history[-2] == 0:
        return 0.0
    return (history[-2] - history[-1]) / history[-2]


def covariance(r: np.ndarray, sigma2: float, names: list[str]) -> np.ndarray:
    """``sigma^2 (J^T J)^-1 = sigma^2 R^-1 R^-T`` from the Jacobian's triangular factor.

    Parameters
    ----------
    r : ndarray, shape (d, d)
        Upper-triangular ``R`` of ``J = Q R``.
    sigma2 : float
        Innovation variance estimate.
    names : list of str
        Parameter names, for the error message.

    Returns
    -------
    ndarray, shape (d, d)

    Raises
    ------
    EstimationError
        When ``J`` is numerically singular (relative singular value of the column-scaled
        ``R`` below ``RANK_RTOL``); the message names the parameters involved.
    """
    d = r.shape[0]
    if d == 0:
        return np.zeros((0, 0))
    scale = np.linalg.norm(r, axis=0)
    if not np.all(np.isfinite(r)):
        raise EstimationError("PEM: the Jacobian at the estimate is not finite")
    safe = np.where(scale > 0, scale, 1.0)
    rs = r / safe
    _, sv, vt = np.linalg.svd(rs)
    if np.any(scale == 0) or sv[-1] < RANK_RTOL * sv[0]:
        weak = np.abs(vt[-1]) > 0.1
        if np.any(scale == 0):
            weak = scale == 0
        bad = [nm for nm, w in zip(names, weak, strict=True) if w]
        cond = math.inf if sv[-1] == 0 or np.any(scale == 0) else sv[0] / sv[-1]
        raise EstimationError(
            f"PEM: singular Jacobian at the estimate (condition {cond:.3g}): the parameters "
            f"{', '.join(bad)} are not identifiable from these data",
            hint="check that the inputs excite the system, lower the orders, or look for a "
            "pole-zero cancellation",
        )
    rinv = solve_triangular(rs, np.eye(d)) / safe[:, None]
    return sigma2 * (rinv @ rinv.T)


def _as_records(datas: IOData | list[IOData]) -> list[IOData]:
    recs = list(datas) if isinstance(datas, list | tuple) else [datas]
    check_records(recs)
    return recs


def _finite_list(values) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in np.atleast_1d(values)]


def fit_pem(
    datas: IOData | list[IOData],
    cfg: IdentifyConfig,
    progress: Progress | None = None,
    threads: int | None = None,
) -> Model:
    """Estimate an ARMAX, OE, BJ or general polynomial model by the prediction-error method.

    Parameters
    ----------
    datas : IOData or list of IOData
        One record or several experiments (same channels and ``ts``); the loss is summed over
        the records, each filtered from zero initial conditions.
    cfg : IdentifyConfig
        ``structure`` in ``"armax"`` (``na, nb, nc, nk``), ``"oe"`` (``nb, nf, nk``),
        ``"bj"`` (``nb, nc, nd, nf, nk``), ``"poly"`` (any); ``max_iter``, ``tol``, ``init``
        (``"auto"``, ``"smb"``, ``"iv"``, ``"arx"``; see
        :func:`~sysdiag.identify.pem.start.initial_polys`), ``starts`` (``"single"``: that start
        only; ``"all"``: also the ARX, IV, Steiglitz-McBride and subspace starts, the search
        run from each and the lowest final loss kept, a converged search before an unconverged
        one; ``"auto"``: all when some ``nf >= 3``, see
        :func:`~sysdiag.identify.pem.start.wants_multi_start`).
    progress : callable, optional
        ``progress(iteration, max_iter)`` after every iteration (of each output in turn).
    threads : int, optional
        BLAS threads of the fit (``sysdiag identify --threads``); default ``BLAS_THREADS``.
        The estimate does not depend on it beyond rounding.

    Returns
    -------
    Model
        One :class:`PolyBlock` per output (unused polynomials ``[1]``), ``covariance``
        (block diagonal over outputs), ``noise_variance`` ``SSE_i / (N - d_i)``, ``fit`` from
        :func:`information_criteria` plus ``fit_percent_prediction`` (one-step ahead),
        ``fit_percent_simulation`` (noise-free simulation) and ``fit_percent`` (simulation for
        OE, prediction otherwise; ``fit_percent_basis`` says which), and ``info``: ``method``
        "pem", ``init`` (the start that won), ``starts`` (the setting), ``start_won`` (= ``init``),
        ``iterations`` (largest over outputs), ``converged`` (all outputs),
        ``stop_reason``, ``loss_history`` (mean squared error summed over outputs, entry 0 at
        the start point), ``warnings``, ``per_output`` (the same items per output, and
        ``starts``: per start tried its ``init``, final ``loss`` (mean squared prediction
        error), ``iterations`` and ``converged``, or a ``note`` why its search failed; empty
        with one start).

    Raises
    ------
    ConfigError
        Orders inconsistent with the structure (see :func:`orders_from_config`).
    InputDataError
        No records, or records with different channels or sample times.
    EstimationError
        Too few samples, non-finite loss, no decrease from the start point, or a singular
        Jacobian at the estimate (see the module docstring).
    """
    limit = BLAS_THREADS if threads is None else max(1, int(threads))
    with threadpool_limits(limits=limit, user_api="blas"):
        return _fit(datas, cfg, progress)


def _fit(datas, cfg: IdentifyConfig, progress: Progress | None) -> Model:
    recs = _as_records(datas)
    nu, ny = recs[0].u.shape[1], recs[0].y.shape[1]
    orders = orders_from_config(cfg, nu)
    d, n0 = orders.n_params, orders.n_start
    short = [i + 1 for i, r in enumerate(recs) if r.n_samples <= n0]
    n_tot = sum(max(r.n_samples - n0, 0) for r in recs)
    if short or n_tot <= d:
        raise EstimationError(
            f"PEM: {n_tot} usable samples for {d} parameters per output"
            + (f" (records {short} are not longer than na + nd = {n0})" if short else ""),
            hint="use longer records or lower orders",
        )
    u_rows = [np.ascontiguousarray(r.u.T, dtype=float) for r in recs]
    blocks, results, covs, inits, starts = [], [], [], [], []
    for i in range(ny):
        records = [(u, np.ascontiguousarray(r.y[:, i])) for u, r in zip(u_rows, recs, strict=True)]
        if not all(np.all(np.isfinite(y)) for _, y in records) or not all(
            np.all(np.isfinite(u)) for u, _ in records
        ):
            raise EstimationError(
                "PEM: the data contain NaN or infinite values (the loss is not finite)",
                hint="repair or cut the record before identification",
            )
        res, used, tried = _best_start(cfg, orders, records, progress)
        block = res.polys
        sigma2 = res.sse / (res.n_samples - d)
        covs.append(covariance(res.r, sigma2, block.parameter_names(i, ny)))
        blocks.append(block)
        results.append(res)
        inits.append(used)
        starts.append(tried)
    return _build_model(cfg, recs, u_rows, blocks, results, covs, inits, starts)


def _better(res: SearchResult, best: SearchResult) -> bool:
    """A converged search first, then a loss lower by more than ``START_TIE_RTOL``."""
    if res.converged != best.converged:
        return res.converged
    return res.sse < best.sse * (1.0 - START_TIE_RTOL)


def _best_start(cfg: IdentifyConfig, orders: PolyOrders, records, progress):
    """The search from every start of :func:`start_candidates`; the lowest final loss wins.

    The first (requested) start's failure is the fit's failure; an alternative start whose
    search fails is listed with its error. A converged search beats an unconverged one.
    """
    with np.errstate(all="ignore"):
        cands = start_candidates(cfg.structure, orders, records, cfg.init, cfg.starts)
    best, best_name, tried = None, "", []
    for k, (start, name) in enumerate(cands):
        try:
            res = minimize(
                start.parameter_vector(), orders, records, cfg.max_iter, cfg.tol, progress
            )
        except EstimationError as exc:
            if k == 0 and len(cands) == 1:
                raise
            tried.append({"init": name, "loss": None, "note": str(exc).splitlines()[0]})
            continue
        tried.append(
            {
                "init": name,
                "loss": res.sse / res.n_samples,
                "iterations": res.iterations,
                "converged": res.converged,
            }
        )
        if best is None or _better(res, best):
            best, best_name = res, name
    if best is None:
        raise EstimationError(
            "PEM: the search failed from every start ("
            + "; ".join(f"{t['init']}: {t['note']}" for t in tried)
            + ")",
            hint="try lower orders or better excitation",
        )
    return best, best_name, tried if len(cands) > 1 else []


def _build_model(cfg, recs, u_rows, blocks, results, covs, inits, starts) -> Model:
    ny, d = len(blocks), covs[0].shape[0]
    e = np.column_stack([np.concatenate(r.errors) for r in results])
    n0 = blocks[0].poly_orders.n_start
    y = np.vstack([r.y[n0:] for r in recs])
    y_sim = np.column_stack(
        [np.concatenate([simulate_block(b, u.T) for u in u_rows]) for b in blocks]
    )
    fit = information_criteria(e, d * ny)
    pred = _finite_list(nrmse_fit(y, y - e))
    with np.errstate(all="ignore"):
        sim = _finite_list(nrmse_fit(np.vstack([r.y for r in recs]), y_sim))
    basis = "simulation" if cfg.structure == "oe" else "prediction"
    fit.update(
        fit_percent_prediction=pred,
        fit_percent_simulation=sim,
        fit_percent=sim if basis == "simulation" else pred,
        fit_percent_basis=basis,
    )
    cov = np.zeros((d * ny, d * ny))
    for i, c in enumerate(covs):
        cov[i * d : (i + 1) * d, i * d : (i + 1) * d] = c
    per_output = [
        {
            "init": used,
            "iterations": r.iterations,
            "converged": r.converged,
            "stop_reason": r.stop_reason,
            "loss_history": r.loss_history,
            "stabilized_steps": r.stabilized_steps,
            "warnings": r.warnings,
            "starts": tried,
        }
        for r, used, tried in zip(results, inits, starts, strict=True)
    ]
    length = max(len(r.loss_history) for r in results)
    history = [
        float(sum(r.loss_history[min(k, len(r.loss_history) - 1)] for r in results))
        for k in range(length)
    ]
    info = {
        "method": "pem",
        "init": inits[0] if len(set(inits)) == 1 else inits,
        "starts": cfg.starts,
        "start_won": inits[0] if len(set(inits)) == 1 else inits,
        "iterations": max(r.iterations for r in results),
        "converged": all(r.converged for r in results),
        "stop_reason": "; ".join(sorted({r.stop_reason for r in results})),
        "loss_history": history,
        "max_iter": cfg.max_iter,
        "tol": cfg.tol,
        "n_records": len(recs),
        "covariance": "sigma^2 (J^T J)^-1, sigma^2 = SSE / (N - d)",
        "warnings": [w for r in results for w in r.warnings],
        "per_output": per_output,
    }
    return Model(
        structure=cfg.structure,
        ts=float(recs[0].ts),
        inputs=list(recs[0].inputs),
        outputs=list(recs[0].outputs),
        poly=blocks,
        noise_variance=np.array([r.sse / (r.n_samples - d) for r in results]),
        covariance=cov,
        fit=fit,
        info=info,
    )
