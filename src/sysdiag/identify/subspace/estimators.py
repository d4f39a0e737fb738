"""Subspace identification (MOESP, N4SID) of innovations-form state-space models.

``fit_subspace`` follows SLICOT IB01AD/IB01BD: the data are compressed into the triangular factor
of the block-Hankel matrix ``[U_f; U_p; Y_p; Y_f]`` (:mod:`sysdiag.identify.subspace.hankel`,
a sequential QR over chunks of samples, so memory does not grow with the record length), the
order is read from the singular values of the weighted projection and the matrices are
obtained by least squares (:mod:`sysdiag.identify.subspace.realize`; N4SID is the robust
combined algorithm of Van Overschee and De Moor, SLICOT's ``METH = 'C'``). The model is
``x+ = A x + B u + K e``, ``y = C x + D u + e`` (D is always estimated). A model with poles
outside the unit circle carries a warning, or, with ``identify.stabilize``, has them reflected
inside.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from sysdiag.data import IOData, check_records
from sysdiag.errors import ConfigError, EstimationError, InputDataError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.criteria import information_criteria
from sysdiag.identify.subspace.covariance import bootstrap_covariance
from sysdiag.identify.subspace.hankel import CHUNK_COLUMNS, hankel_columns, r_factor
from sysdiag.identify.subspace.realize import (
    ZERO_SV_RTOL,
    Blocks,
    ac_from_gamma,
    bd_moesp,
    bd_n4sid,
    kalman_gain,
    largest_log_gap,
    projection_svd,
    reflect_unstable,
    residual_covariances,
    state_sequences,
)
from sysdiag.model.statespace import fit_initial_state, simulate_discrete_ss
from sysdiag.model.types import Model, StateSpaceBlock

METHODS = ("n4sid", "moesp")
#: Block rows when ``block_rows`` is None: ``ceil(BLOCK_ROWS_PER_LOG_N * ln N)`` for ``N``
#: samples in all (a past horizon growing like ``log N``, which consistency needs, Bauer 2005;
#: 14 for the 1000-sample dryer, close to SLICOT's 15), at least ``ceil(order / ny) + 1``.
BLOCK_ROWS_PER_LOG_N = 2.0
#: The default keeps the Hankel matrix to at most this many rows ``2 s (nu + ny)`` (the cost of
#: the compression grows with their square), unless the order needs more.
MAX_DEFAULT_HANKEL_ROWS = 240
#: Fewest block rows: the shift invariance needs ``s - 1 >= 1``.
MIN_BLOCK_ROWS = 2
#: ``U_f`` counts as rank deficient below this ratio of extreme diagonal entries of its factor.
EXCITATION_RTOL = 1e-8
#: Samples simulated at a time when evaluating the fit.
SEGMENT_SAMPLES = 65_536
#: A pole with ``|p| >= UNSTABLE_ABS`` makes the model unstable (warning, or reflected).
UNSTABLE_ABS = 1.0

ORDER_RULE = "largest logarithmic gap of the singular values (SLICOT IB01OD with TOL < 0)"


def fit_info(method, s, n, cfg, sv, n_columns, noise_info, n_records, cov_info, warnings) -> dict:
    """The ``info`` of a subspace model (in memory or streamed): method, block rows, order and
    how it was chosen, singular values, the R factor, the noise model, the covariance record."""
    return {
        "method": method,
        "block_rows": s,
        "order": n,
        "order_selection": "given" if cfg.order is not None else ORDER_RULE,
        "singular_values": sv.tolist(),
        "n_hankel_columns": n_columns,
        "r_factor": f"sequential QR over chunks of {CHUNK_COLUMNS} Hankel columns (unscaled)",
        **noise_info,
        "n_records": n_records,
        "covariance": cov_info,
        "warnings": warnings,
    }


def system_from_r(r, n_columns: int, s: int, m: int, l: int, cfg, method: str):  # noqa: E741
    """The state-space model from the R factor of the block-Hankel data (in memory or streamed).

    Parameters
    ----------
    r : ndarray
        R factor of the stacked past/future inputs and outputs (:func:`r_factor`).
    n_columns : int
        Columns of the Hankel matrices it summarises.
    s, m, l : int
        Block rows, inputs, outputs.
    cfg : IdentifyConfig
        ``order`` (None: the largest gap of the singular values) and ``stabilize``.
    method : str
        ``"n4sid"`` or ``"moesp"``.

    Returns
    -------
    tuple
        ``(blocks, singular_values, order, ss, noise_info, warnings)``.

    Raises
    ------
    EstimationError
        No information in the outputs, or an order above the projection's numerical rank.
    """
    blocks = Blocks.from_r(r, s, m, l)
    u_svd, sv = projection_svd(blocks)
    if not sv[0] > 0:
        raise EstimationError("the outputs carry no information: all singular values are zero")
    n = cfg.order if cfg.order is not None else largest_log_gap(sv, l * (s - 1))
    if sv[n - 1] <= ZERO_SV_RTOL * sv[0]:
        rank = int(np.sum(sv > ZERO_SV_RTOL * sv[0]))
        raise EstimationError(
            f"order {n} exceeds the numerical rank {rank} of the weighted projection",
            hint=f"use an order of at most {rank}",
        )
    warnings = _excitation_warnings(blocks)
    ss, noise_info = _system_matrices(blocks, u_svd, sv, n, method, n_columns, cfg.stabilize)
    if noise_info["kalman_gain"] != "riccati":
        warnings.append(noise_info["kalman_gain"])
    warnings.extend(_stability_warnings(noise_info, method))
    return blocks, sv, n, ss, noise_info, warnings


def fit_subspace(
    datas: IOData | list[IOData],
    cfg: IdentifyConfig,
    progress: Callable[[int, int | None], None] | None = None,
) -> Model:
    """Estimate an innovations-form state-space model by MOESP or N4SID.

    Parameters
    ----------
    datas : IOData or list of IOData
        One record or several experiments (same channels and sample time), used as given
        (preprocessing is the caller's job). Each record contributes its own Hankel columns.
    cfg : IdentifyConfig
        ``structure`` ("moesp" or "n4sid"), ``order`` (None: the ``n`` in
        ``1 .. ny (s - 1)`` maximising ``log(sv[n-1] / sv[n])``, SLICOT's rule),
        ``block_rows`` ``s`` (None: see :func:`choose_block_rows`) and ``stabilize`` (reflect
        poles outside the unit circle, ``p -> 1 / conj(p)``, and refit ``B, D``).
    progress : callable, optional
        ``progress(done, total)`` in Hankel columns while compressing the data.

    Returns
    -------
    Model
        Structure ``"ss"`` with ``ss = (A, B, C, D, K)``. ``noise_variance`` is the innovation
        covariance (``ny x ny``, from the one-step prediction errors of the Kalman predictor,
        divided by ``N - d / ny``). ``fit`` holds :func:`information_criteria` of those
        prediction errors with ``d = n (2 ny + nu) + ny nu`` free parameters (the count of a
        canonical innovations form: ``A, C`` ``n ny``, ``B`` ``n nu``, ``K`` ``n ny``, ``D``
        ``ny nu``), plus ``fit_percent`` (= ``fit_percent_prediction``, one-step) and
        ``fit_percent_simulation`` per output. The initial state of each record is fitted by
        least squares for those figures (not counted in ``d``). ``covariance``: of
        :func:`~sysdiag.model.ss_parameters.ss_parameter_vector` by a residual
        bootstrap of ``bootstrap`` replicates seeded by ``bootstrap_seed`` (None when
        ``bootstrap`` is 0 or the bootstrap fails, with a warning), described in
        ``info["covariance"]``.
        ``info``: ``method``, ``block_rows``, ``order``, ``order_selection``,
        ``singular_values`` (all ``ny s`` of them, from the unscaled R factor, comparable to
        SLICOT IB01AD's SV), ``n_hankel_columns``, ``kalman_gain`` (``"riccati"`` or why K = 0),
        ``noise_covariances`` (``Q, S, R`` of the state-equation residuals),
        ``innovation_covariance_riccati``, ``max_abs_pole``, ``stabilized`` (None, or the
        poles reflected and ``max_abs_pole_before``), ``covariance`` (the bootstrap's
        details, or None), ``warnings`` (among them one for a model left unstable).

    Raises
    ------
    ConfigError
        `cfg.structure` is not a subspace method.
    InputDataError
        No input channel, non-finite samples, or records that do not match.
    EstimationError
        Too few samples for the block rows, an order the block rows (or the data's rank) do not
        allow, or all-zero outputs.
    """
    records = datas if isinstance(datas, list) else [datas]
    method = cfg.structure
    if method not in METHODS:
        raise ConfigError(f"identify.structure: {method!r} is not a subspace method {METHODS}")
    _check_records(records)
    m, l = records[0].u.shape[1], records[0].y.shape[1]  # noqa: E741
    lengths = [rec.n_samples for rec in records]
    s = choose_block_rows(lengths, m, l, cfg.block_rows, cfg.order)
    r, n_columns = r_factor([(rec.u, rec.y) for rec in records], s, progress=progress)
    _blocks, sv, n, ss, noise_info, warnings = system_from_r(r, n_columns, s, m, l, cfg, method)
    fit, noise = fit_summary(ss, records)
    cov, cov_info = None, None
    if cfg.bootstrap > 0:

        def refit(recs: list[IOData]) -> StateSpaceBlock:
            return _refit(recs, s, n, method, cfg.stabilize)

        cov, cov_info = bootstrap_covariance(ss, records, refit, cfg.bootstrap, cfg.bootstrap_seed)
        if cov is None:
            warnings.append(f"no parameter covariance: {cov_info['note']}")
    info = fit_info(method, s, n, cfg, sv, n_columns, noise_info, len(records), cov_info, warnings)
    first = records[0]
    return Model(
        structure="ss",
        ts=first.ts,
        inputs=list(first.inputs),
        outputs=list(first.outputs),
        ss=ss,
        noise_variance=noise,
        covariance=cov,
        fit=fit,
        info=info,
    )


def _refit(records: list[IOData], s: int, n: int, method: str, stabilize: bool):
    """The ``(A, B, C, D, K)`` of `records` by `method` with the block rows and order fixed."""
    r, n_columns = r_factor([(rec.u, rec.y) for rec in records], s)
    blocks = Blocks.from_r(r, s, records[0].u.shape[1], records[0].y.shape[1])
    u_svd, sv = projection_svd(blocks)
    return _system_matrices(blocks, u_svd, sv, n, method, n_columns, stabilize)[0]


def _system_matrices(
    blocks: Blocks, u_svd, sv, n: int, method: str, n_columns: int, stabilize: bool = False
):
    """``(A, B, C, D, K)`` of order `n` and the noise and stability details for ``info``."""
    l = blocks.l  # noqa: E741
    gamma = u_svd[:, :n] * np.sqrt(sv[:n])
    a, c = ac_from_gamma(gamma, l)
    poles = np.linalg.eigvals(a)
    stabilized = None
    if stabilize and np.max(np.abs(poles)) > UNSTABLE_ABS:
        a, reflected = reflect_unstable(a)
        stabilized = {
            "rule": "poles p with |p| > 1 reflected to 1 / conj(p); B, D refitted",
            "reflected_poles": [[p.real, p.imag] for p in reflected],
            "max_abs_pole_before": float(np.max(np.abs(poles))),
        }
    if method == "moesp":
        b, d = bd_moesp(blocks, u_svd[:, n:], a, c)
        xs, xs1 = state_sequences(blocks, gamma)
        q, s_cov, r_cov = residual_covariances(blocks, xs, xs1, a, b, c, d, n_columns)
    else:
        b, d, w, v = bd_n4sid(blocks, a, c)
        k_cols = max(int(n_columns), 1)
        q, s_cov, r_cov = w @ w.T / k_cols, w @ v.T / k_cols, v @ v.T / k_cols
    y_s = blocks.yf[:l]
    power = float(np.max(np.linalg.eigvalsh(y_s @ y_s.T))) / n_columns
    k, re, gain_status = kalman_gain(a, c, q, s_cov, r_cov, output_power=power)
    noise_info = {
        "kalman_gain": gain_status,
        "noise_covariances": {"Q": q.tolist(), "S": s_cov.tolist(), "R": r_cov.tolist()},
        "innovation_covariance_riccati": np.atleast_2d(re).tolist(),
        "max_abs_pole": float(np.max(np.abs(np.linalg.eigvals(a)))) if n else 0.0,
        "stabilized": stabilized,
    }
    return StateSpaceBlock(a, b, c, d, k), noise_info


def _stability_warnings(noise_info: dict, method: str) -> list[str]:
    """The warning for a model left unstable, and the note that poles were reflected."""
    out = []
    stab = noise_info["stabilized"]
    if stab is not None:
        out.append(
            f"{method.upper()}: {len(stab['reflected_poles'])} pole(s) outside the unit circle "
            f"(largest |p| {stab['max_abs_pole_before']:.4g}) reflected to 1/conj(p) "
            f"(identify.stabilize); B, D refitted, largest |p| now {noise_info['max_abs_pole']:.4g}"
        )
    if noise_info["max_abs_pole"] >= UNSTABLE_ABS:
        out.append(
            f"{method.upper()} model is unstable: largest pole magnitude "
            f"{noise_info['max_abs_pole']:.4g} >= 1, so its simulation diverges; lower the "
            "order, change identify.block_rows, or set identify.stabilize (--stabilize) to "
            "reflect the poles into the unit circle"
        )
    return out


def max_block_rows(lengths: list[int], m: int, l: int) -> int:  # noqa: E741
    """Largest ``s`` with ``sum_k (N_k - 2s + 1) >= 2 s (m + l)`` Hankel columns.

    Parameters
    ----------
    lengths : list of int
        Record lengths ``N_k``.
    m, l : int
        Numbers of inputs and outputs.

    Returns
    -------
    int
        0 if not even one block row fits.
    """

    def enough(s: int) -> bool:
        return sum(hankel_columns(n, s) for n in lengths) >= 2 * s * (m + l)

    lo, hi = 0, max(lengths) // 2 + 1  # enough(lo) holds, enough(hi) does not
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if enough(mid) else (lo, mid)
    return lo


def choose_block_rows(
    lengths: list[int],
    m: int,
    l: int,  # noqa: E741
    requested: int | None,
    order: int | None,
) -> int:
    """The block rows ``s`` to use.

    Parameters
    ----------
    lengths : list of int
        Record lengths.
    m, l : int
        Numbers of inputs and outputs.
    requested : int or None
        ``cfg.block_rows``. None: ``ceil(BLOCK_ROWS_PER_LOG_N * ln(sum N_k))``, lowered so that
        the Hankel matrix has at most ``MAX_DEFAULT_HANKEL_ROWS`` rows ``2 s (m + l)``, raised
        to ``ceil(order / l) + 1`` for a given order and to ``MIN_BLOCK_ROWS``, and at most
        :func:`max_block_rows`.
    order : int or None
        ``cfg.order``.

    Returns
    -------
    int

    Raises
    ------
    EstimationError
        Fewer Hankel columns than ``2 s (m + l)``, fewer than ``MIN_BLOCK_ROWS`` block rows, or
        ``order > l (s - 1)``; the message gives the numbers.
    """
    s_max = max_block_rows(lengths, m, l)
    if requested is None:
        s = default_block_rows(sum(lengths), m, l, order)
        s = max(min(s, s_max), min(MIN_BLOCK_ROWS, s_max))
    else:
        s = int(requested)
    cols = sum(hankel_columns(n, s) for n in lengths)
    need = 2 * s * (m + l)
    if cols < need or s < 1:
        samples = ", ".join(str(n) for n in lengths)
        raise EstimationError(
            f"too few samples for {s} block rows with {m} input(s) and {l} output(s): "
            f"N = {samples} gives {cols} Hankel columns (N - 2s + 1 per record), "
            f"{need} = 2 s (nu + ny) are needed, i.e. N >= 2 (nu + ny + 1) s - 1 = "
            f"{2 * (m + l + 1) * s - 1} for one record",
            hint=f"use at most {s_max} block rows or record more samples",
        )
    if s < MIN_BLOCK_ROWS:
        raise EstimationError(f"{s} block row(s): subspace identification needs at least 2")
    if order is not None and order > l * (s - 1):
        s_needed = -(-order // l) + 1
        raise EstimationError(
            f"order {order} is larger than {s} block rows allow with {l} output(s): "
            f"the order must be at most ny (s - 1) = {l * (s - 1)}",
            hint=f"use at least {s_needed} block rows (the data allow at most {s_max})",
        )
    return s


def default_block_rows(n_samples: int, m: int, l: int, order: int | None) -> int:  # noqa: E741
    """The block rows the data length and order ask for, before the data's own limit.

    Parameters
    ----------
    n_samples : int
        Samples in all records together.
    m, l : int
        Numbers of inputs and outputs.
    order : int or None
        The requested order.

    Returns
    -------
    int
        ``ceil(BLOCK_ROWS_PER_LOG_N * ln N)``, at most ``MAX_DEFAULT_HANKEL_ROWS / (2 (m + l))``,
        at least ``ceil(order / l) + 1`` and ``MIN_BLOCK_ROWS``.
    """
    s = math.ceil(BLOCK_ROWS_PER_LOG_N * math.log(max(n_samples, 2)))
    s = min(s, MAX_DEFAULT_HANKEL_ROWS // (2 * (m + l)))
    if order is not None:
        s = max(s, -(-order // l) + 1)
    return max(s, MIN_BLOCK_ROWS)


def fit_summary(ss: StateSpaceBlock, records: list[IOData]) -> tuple[dict, np.ndarray]:
    """Information criteria and fit percentages of a model on the records.

    Parameters
    ----------
    ss : StateSpaceBlock
        The innovations-form model.
    records : list of IOData
        The estimation records.

    Returns
    -------
    fit : dict
        See :func:`fit_subspace`.
    innovation_covariance : ndarray, shape (ny, ny)
        ``e' e / (N - d / ny)`` of the one-step prediction errors.
    """
    n, m, l = ss.A.shape[0], ss.B.shape[1], ss.C.shape[0]  # noqa: E741
    n_params = n * (2 * l + m) + l * m
    errors = [prediction_errors(ss, rec.u, rec.y) for rec in records]
    sims = [simulation_errors(ss, rec.u, rec.y) for rec in records]
    if len(records) == 1:  # no copies of long records
        e, e_sim, y = errors[0], sims[0], records[0].y
    else:
        e, e_sim, y = np.vstack(errors), np.vstack(sims), np.vstack([rec.y for rec in records])
    del errors, sims
    # an unstable model's errors overflow: its figures are inf or NaN (and it has a warning)
    with np.errstate(all="ignore"):
        fit = information_criteria(e, n_params)
        fit["fit_percent_prediction"] = _fit_percent(y, e)
        fit["fit_percent_simulation"] = _fit_percent(y, e_sim)
        fit["fit_percent"] = fit["fit_percent_prediction"]
        fit["initial_state"] = "estimated"
        dof = max(e.shape[0] - n_params / l, 1.0)
        return fit, e.T @ e / dof


def prediction_errors(ss: StateSpaceBlock, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """One-step prediction errors of the Kalman predictor, initial state fitted (LS).

    Parameters
    ----------
    ss : StateSpaceBlock
        The innovations-form model (``K = None`` is taken as zero).
    u, y : ndarray, shape (N, nu) and (N, ny)
        One record.

    Returns
    -------
    ndarray, shape (N, ny)
    """
    a, b, c, d = ss.predictor()
    err = _errors_by_segment(a, b, c, d, u, y, with_output=True)
    return _remove_initial_response(a, c, err)


def simulation_errors(ss: StateSpaceBlock, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Output minus the simulated output (noise-free model), initial state fitted (LS).

    Parameters
    ----------
    ss : StateSpaceBlock
        The model.
    u, y : ndarray, shape (N, nu) and (N, ny)
        One record.

    Returns
    -------
    ndarray, shape (N, ny)
    """
    err = _errors_by_segment(ss.A, ss.B, ss.C, ss.D, u, y, with_output=False)
    return _remove_initial_response(ss.A, ss.C, err)


def _errors_by_segment(a, b, c, d, u, y, with_output: bool) -> np.ndarray:
    """``y - y_hat`` from rest, the model driven by ``u`` (and ``y`` if `with_output`),
    simulated in segments of ``SEGMENT_SAMPLES`` so that temporaries stay small."""
    err = np.empty_like(y)
    x = np.zeros(a.shape[0])
    with np.errstate(all="ignore"):
        for start in range(0, len(u), SEGMENT_SAMPLES):
            seg = slice(start, start + SEGMENT_SAMPLES)
            drive = np.hstack([u[seg], y[seg]]) if with_output else u[seg]
            y_hat, x = simulate_discrete_ss(a, b, c, d, drive, x0=x)
            np.subtract(y[seg], y_hat, out=err[seg])
    return err


def _remove_initial_response(a: np.ndarray, c: np.ndarray, err: np.ndarray) -> np.ndarray:
    """``err - C a^t x0`` (in place) on the initial-state window, ``x0`` fitted there.

    Past the window the free response has decayed (see
    :func:`~sysdiag.model.statespace.fit_initial_state`) and is left in.
    """
    fitted = fit_initial_state(a, c, err)
    if fitted is not None:
        x0, basis = fitted
        nw = basis.shape[0] // c.shape[0]
        err[:nw] -= (basis @ x0).reshape(nw, c.shape[0])
    return err


def _fit_percent(y: np.ndarray, e: np.ndarray) -> list[float]:
    """:func:`nrmse_fit` of ``y_hat = y - e``, without forming ``y_hat``."""
    with np.errstate(all="ignore"):
        den = np.linalg.norm(y - y.mean(axis=0), axis=0)
        return (100.0 * (1.0 - np.linalg.norm(e, axis=0) / den)).tolist()


def _excitation_warnings(blocks: Blocks) -> list[str]:
    diag = np.abs(np.diag(blocks.uf[:, : blocks.m * blocks.s]))
    if diag.size and diag.min() <= EXCITATION_RTOL * max(diag.max(), np.finfo(float).tiny):
        return [
            f"the input is not persistently exciting of order {blocks.s} (U_f is rank "
            "deficient): B and D may be poorly determined and N4SID's oblique projection is "
            "ill-posed (MOESP copes better)"
        ]
    return []


def _check_records(records: list[IOData]) -> None:
    if not records:
        raise InputDataError("no dataset given")
    labels = [f"dataset {k + 1}" for k in range(len(records))]
    check_records(records, labels)
    for label, rec in zip(labels, records, strict=True):
        if rec.u.shape[1] == 0:
            raise InputDataError(f"{label}: subspace identification needs an input")
        if not (np.all(np.isfinite(rec.u)) and np.all(np.isfinite(rec.y))):
            raise InputDataError(f"{label}: contains NaN or infinite samples")
