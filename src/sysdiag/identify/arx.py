"""ARX estimation by least squares from a triangular factor of ``[Phi | y]``.

For each output ``i`` the MISO block ``A_i(q) y_i(t) = sum_j B_ij(q) q^-nk_j u_j(t) + e_i(t)`` is
fitted by minimising ``||y - Phi theta||^2 + ridge ||theta||^2``. The factor ``R`` of the
augmented matrix ``[Phi | y]`` (``R^T R = [Phi | y]^T [Phi | y]``, plus ``ridge`` on the
parameter diagonal) gives the estimate, the loss and the parameter covariance
``sigma^2 R^-1 R^-T``; the same factor serves every sub-model made of a subset of its columns
(:func:`arx_qr_grid`, used by order selection). :func:`arx_factor` forms it one of two ways:

* ``"gram"`` (the fast path): the Gram matrix accumulated in one compiled pass over the channels
  (:func:`sysdiag.identify.regressors.arx_gram`, no regressor matrix) and its Cholesky factor.
  Normal equations lose accuracy as the square of the condition number, so the factor is only
  used when the column-scaled ``R`` has a condition number below :data:`GRAM_CONDITION_LIMIT`
  and the residual keeps a fraction :data:`GRAM_RESIDUAL_FLOOR` of the output's energy (below
  it the loss would come from a cancellation);
* ``"qr"`` (the fallback, and the reference): the regressor streamed block by block through an
  in-place Householder QR (:func:`arx_triangle`), as stable as one QR of the whole matrix.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from sysdiag.data import IOData
from sysdiag.errors import ConfigError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.criteria import sse_criteria
from sysdiag.identify.kernels import block_size, kernel, use_jit
from sysdiag.identify.regressors import (
    Record,
    arx_columns,
    arx_gram,
    as_records,
    check_finite,
    check_sample_count,
    contiguous_channels,
    diagnose_rank,
    fill_rows,
    max_lag,
    n_columns,
    numerical_rank,
    output_records,
    per_input,
)
from sysdiag.model.types import Model, PolyBlock, PolyOrders

DEFAULT_NA = 2
DEFAULT_NB = 2
DEFAULT_NK = 1
#: Size of one row block of the streamed QR (cache-sized).
BLOCK_BYTES = 1 << 21
#: Largest condition number of the column-scaled factor for which the normal equations are
#: used: their relative error is about ``cond^2 eps`` (2e-8 here, far below the statistical
#: error of any estimate such a regressor gives); above it the streamed QR is used.
GRAM_CONDITION_LIMIT = 1e4
#: Smallest ``SSE / sum y^2`` for the normal equations (the SSE they give is a difference of
#: sums, exact to about ``eps sum y^2``); noise-free data take the QR.
GRAM_RESIDUAL_FLOOR = 1e-6
#: Factorisation methods of :func:`arx_factor`.
FACTOR_METHODS = ("auto", "gram", "qr")
_FACTOR_NAMES = {"gram": "normal equations (Cholesky)", "qr": "streamed QR"}
_EPS = np.finfo(float).eps


@dataclass
class BlockFit:
    """Least-squares fit of one MISO block (one output).

    Attributes
    ----------
    theta : ndarray, shape (d,)
        ``[a_1..a_na, b_1 .., b_nu]``.
    unscaled_cov : ndarray, shape (d, d)
        ``R^-1 R^-T`` (``(Phi^T Phi + ridge I)^-1``); times ``sigma2`` the covariance.
    target : ndarray, shape (M,)
        The output samples the rows predict (``y(t)``, ``t >= n_start`` of every record).
    sigma2 : float
        ``SSE / (M - d)``.
    condition : float
        Condition number of the column-scaled regressor.
    path : str
        How the factor was formed: ``"gram"`` or ``"qr"`` (:func:`arx_factor`).
    sse : float
        Residual sum of squares (without the ridge term), from the factor.
    residual_fn : callable, optional
        Computes :attr:`residuals` when they are first asked for.
    """

    theta: np.ndarray
    unscaled_cov: np.ndarray
    target: np.ndarray
    sigma2: float
    condition: float
    path: str = "qr"
    sse: float = float("nan")
    residual_fn: Callable[[], np.ndarray] | None = field(default=None, repr=False)
    _residuals: np.ndarray | None = field(default=None, repr=False)

    @property
    def covariance(self) -> np.ndarray:
        """``sigma2 * R^-1 R^-T``."""
        return self.sigma2 * self.unscaled_cov

    @property
    def residuals(self) -> np.ndarray:
        """One-step prediction errors over the stacked rows, shape (M,) (computed on first use:
        a fit needs only their sum of squares)."""
        if self._residuals is None and self.residual_fn is not None:
            self._residuals = self.residual_fn()
        return self._residuals


def qr_triangle(aug: np.ndarray) -> np.ndarray:
    """Upper-triangular factor of a tall matrix, computed in place (the input is destroyed).

    Parameters
    ----------
    aug : ndarray, shape (m, n), m >= n
        Fortran-ordered float64 for the factorisation to reuse its memory.

    Returns
    -------
    ndarray, shape (n, n)
        ``R`` with ``aug = Q R`` (signs as LAPACK returns them).
    """
    (_, _), r = sla.qr(aug, mode="raw", overwrite_a=True, check_finite=False)
    return r


def arx_triangle(
    records: Sequence[Record],
    na: int,
    nb: Sequence[int],
    nk: Sequence[int],
    n_start: int,
    ridge: float = 0.0,
    block_bytes: int = BLOCK_BYTES,
) -> np.ndarray:
    """Triangular factor ``R`` of ``[Phi | y]`` (with ``sqrt(ridge) I`` rows), streamed.

    The regressor is never held whole: blocks of rows (about `block_bytes` each, inside one
    record) are written below the current ``R`` and the stack is re-triangularised in place
    (Householder QR, as stable as one QR of the full matrix; cache-sized blocks make it
    faster and the memory use independent of the record length).

    Parameters
    ----------
    records : sequence of (y, u)
        Per record the output (N,) and inputs (N, nu).
    na, nb, nk
        Orders (``nb``, ``nk`` per input).
    n_start : int
        First sample of each record (at least the maximal lag).
    ridge : float, optional
        Tikhonov weight.
    block_bytes : int, optional
        Size of one row block.

    Returns
    -------
    ndarray, shape (k, d + 1)
        Upper triangular, ``k = min(rows, d + 1)``; ``R^T R = [Phi | y]^T [Phi | y]`` (+ ridge).
    """
    d = n_columns(na, nb)
    width = d + 1
    rows = max(4 * width, block_bytes // (8 * width))
    buf = np.empty((rows + width, width), order="F")
    top = 0
    for y, u in records:
        n = y.shape[0]
        t = n_start
        while t < n:
            t1 = min(n, t + rows + width - top)
            fill_rows(buf[top:], y, u, na, nb, nk, t, t1)
            k = top + t1 - t
            block = buf if k == buf.shape[0] else buf[:k]
            r = qr_triangle(block)
            top = r.shape[0]
            buf[:top] = r
            t = t1
    if ridge > 0:
        buf[top : top + d] = 0.0
        buf[top + np.arange(d), np.arange(d)] = np.sqrt(ridge)
        r = qr_triangle(buf[: top + d])
        top = r.shape[0]
        buf[:top] = r
    return np.triu(buf[:top])


def split_triangle(r_aug: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``theta`` and its ``R`` from the factor of ``[Phi | y]`` (``R theta = R[:d, d]``)."""
    d = r_aug.shape[1] - 1
    r = r_aug[:d, :d]
    return sla.solve_triangular(r, r_aug[:d, d], check_finite=False), r


def scaled_condition(r: np.ndarray) -> float:
    """2-norm condition number of ``R`` with unit-norm columns (units do not matter)."""
    if r.size == 0:
        return 1.0
    norms = np.linalg.norm(r, axis=0)
    if np.any(norms == 0):
        return float("inf")
    s = np.linalg.svd(r / norms, compute_uv=False)
    return float(s[0] / s[-1]) if s[-1] > 0 else float("inf")


def gram_factor(gram: np.ndarray, ridge: float = 0.0) -> tuple[np.ndarray, float] | None:
    """Cholesky factor of an augmented Gram matrix, or None when it is not safe to use.

    Parameters
    ----------
    gram : ndarray, shape (d + 1, d + 1)
        ``[Phi | y]^T [Phi | y]``.
    ridge : float, optional
        Added to the parameter diagonal.

    Returns
    -------
    (ndarray, float) or None
        The upper-triangular ``R`` (``R^T R = gram + ridge``, positive diagonal) and the
        condition number of its column-scaled parameter block; None when the Gram matrix is not
        finite or not positive definite, the condition number exceeds
        :data:`GRAM_CONDITION_LIMIT` or the residual is below :data:`GRAM_RESIDUAL_FLOOR`.
    """
    d = gram.shape[0] - 1
    g = gram.copy()
    g[np.arange(d), np.arange(d)] += ridge
    scale = np.sqrt(np.diag(g))
    if not np.all(np.isfinite(g)) or np.any(scale == 0):
        return None
    try:
        rs = sla.cholesky(g / np.outer(scale, scale), lower=False, check_finite=False)
    except np.linalg.LinAlgError:
        return None
    cond = scaled_condition(rs[:d, :d])
    if not cond <= GRAM_CONDITION_LIMIT or rs[d, d] ** 2 < GRAM_RESIDUAL_FLOOR:
        return None
    return rs * scale, cond


def arx_factor(
    records: Sequence[Record],
    na: int,
    nb: Sequence[int],
    nk: Sequence[int],
    n_start: int,
    ridge: float = 0.0,
    *,
    method: str = "auto",
    jit: bool | None = None,
) -> tuple[np.ndarray, str]:
    """Triangular factor of ``[Phi | y]`` (with ridge) by normal equations or streamed QR.

    Parameters
    ----------
    records : sequence of (y, u)
        Per record the output (N,) and inputs (N, nu).
    na, nb, nk
        Orders (``nb``, ``nk`` per input).
    n_start : int
        First sample of each record (at least the maximal lag).
    ridge : float, optional
        Tikhonov weight.
    method : {"auto", "gram", "qr"}, optional
        ``"auto"``: the Gram path when :func:`gram_factor` accepts it, else the QR;
        ``"qr"``: always the streamed QR; ``"gram"``: the Gram path only (raises if refused).
    jit : bool, optional
        Compiled Gram kernel (default: :func:`~sysdiag.identify.kernels.use_jit`).

    Returns
    -------
    r_aug : ndarray, shape (k, d + 1)
        Upper triangular, ``R^T R = [Phi | y]^T [Phi | y]`` (+ ridge).
    path : str
        ``"gram"`` or ``"qr"``: how it was formed.

    Raises
    ------
    ValueError
        Unknown method, or ``"gram"`` refused.
    """
    if method not in FACTOR_METHODS:
        raise ValueError(f"method must be one of {FACTOR_METHODS}, got {method!r}")
    if method != "qr":
        got = gram_factor(arx_gram(records, na, nb, nk, n_start, jit), ridge)
        if got is not None:
            return got[0], "gram"
        if method == "gram":
            raise ValueError("the Gram matrix is ill-conditioned (or singular): use the QR")
    return arx_triangle(records, na, nb, nk, n_start, ridge), "qr"


def equation_errors(
    records: Sequence[Record],
    theta: np.ndarray,
    na: int,
    nb: Sequence[int],
    nk: Sequence[int],
    n_start: int,
    jit: bool | None = None,
) -> tuple[np.ndarray, float]:
    """ARX equation errors ``y - Phi theta`` over the stacked rows and their sum of squares,
    in one fused pass per record (:func:`sysdiag.identify.kernels.lagged_residual_kernel`).

    Returns
    -------
    e : ndarray, shape (M,)
    sse : float
    """
    ch, lag, sign = (c[:-1] for c in arx_columns(na, nb, nk))
    w = np.ascontiguousarray(sign * theta, dtype=float)
    rows = [max(y.shape[0] - n_start, 0) for y, _ in records]
    use = use_jit(jit, sum(rows))
    run = kernel("lagged_residual", use)
    e = np.empty(sum(rows))
    sse, r0 = 0.0, 0
    for (y, u), m in zip(records, rows, strict=True):
        if m == 0:
            continue
        n = y.shape[0]
        part = e[r0 : r0 + m]
        sse += run(contiguous_channels(y, u), ch, lag, w, int(n_start), n, block_size(use, n), part)
        r0 += m
    return e, float(sse)


def arx_residuals(records: Sequence[Record], a_poly, b_polys, nk, n_start: int) -> np.ndarray:
    """Equation errors ``A(q) y - sum_j B_j(q) q^-nk_j u_j`` over the stacked rows (FIR filters).

    Parameters
    ----------
    records : sequence of (y, u)
        Per record the output (N,) and inputs (N, nu).
    a_poly : array_like
        ``[1, a_1, .., a_na]``.
    b_polys : sequence of array_like
        ``B_j`` per input (may be empty).
    nk : sequence of int
        Delay per input.
    n_start : int
        First sample of each record kept.

    Returns
    -------
    ndarray, shape (M,)
    """
    from scipy import signal  # on first use: the ARX fit itself needs no scipy.signal

    parts = []
    for y, u in records:
        if y.shape[0] <= n_start:
            continue
        e = signal.lfilter(np.asarray(a_poly, float), [1.0], y)
        for j, (b, k) in enumerate(zip(b_polys, nk, strict=True)):
            if len(b):
                e -= signal.lfilter(np.concatenate([np.zeros(k), b]), [1.0], u[:, j])
        parts.append(e[n_start:])
    return np.concatenate(parts)


def stacked_target(records: Sequence[Record], n_start: int) -> np.ndarray:
    """``y(t)`` for ``t >= n_start`` of every record, stacked (a view for one record)."""
    parts = [y[n_start:] for y, _ in records if y.shape[0] > n_start]
    return parts[0] if len(parts) == 1 else np.concatenate(parts)


def fit_arx_block(
    records: Sequence[Record],
    na: int,
    nb: Sequence[int],
    nk: Sequence[int],
    *,
    ridge: float = 0.0,
    n_start: int | None = None,
    names: Sequence[str] | None = None,
    method: str = "auto",
    jit: bool | None = None,
) -> BlockFit:
    """Least-squares (optionally ridge) ARX fit of one output.

    Parameters
    ----------
    records : sequence of (y, u)
        Per record the output (N,) and inputs (N, nu).
    na : int
        Output lags.
    nb, nk : sequence of int
        Per input: coefficient count and delay.
    ridge : float, optional
        Tikhonov weight ``lambda`` of ``lambda ||theta||^2`` (rows ``sqrt(lambda) I`` appended).
    n_start : int, optional
        First sample of each record used (default the maximal lag).
    names : sequence of str, optional
        Output name then input names, for messages.
    method : {"auto", "gram", "qr"}, optional
        How the triangular factor is formed (:func:`arx_factor`).
    jit : bool, optional
        Compiled kernels (default: :func:`~sysdiag.identify.kernels.use_jit`).

    Returns
    -------
    BlockFit

    Raises
    ------
    EstimationError
        Too few samples, or a rank-deficient regressor (without ridge).
    InputDataError
        Non-finite samples.
    """
    nu = len(nb)
    names = list(names) if names else ["y", *(f"u{j + 1}" for j in range(nu))]
    n_start = max_lag(na, nb, nk) if n_start is None else n_start
    d = n_columns(na, nb)
    m = check_sample_count(records, na, nb, nk, n_start)
    r_aug, path = arx_factor(records, na, nb, nk, n_start, ridge, method=method, jit=jit)
    if path == "qr" and not np.all(np.isfinite(r_aug)):
        check_finite(records, names)
    r = r_aug[:d, :d]
    # before the solve: an exactly singular R (an input that is all zeros after the mean
    # removal, say) would make the triangular solve fail without saying which column
    if path == "qr" and ridge == 0 and numerical_rank(r, max(m, d) * _EPS) < d:
        diagnose_rank(records, na, nb, nk, n_start, r, names)
    theta, r = split_triangle(r_aug)
    sse = max(float(r_aug[d, d]) ** 2 - ridge * float(theta @ theta), 0.0)
    rinv = sla.solve_triangular(r, np.eye(d), check_finite=False)
    return BlockFit(
        theta=theta,
        unscaled_cov=rinv @ rinv.T,
        target=stacked_target(records, n_start),
        sigma2=sse / (m - d),
        condition=scaled_condition(r),
        path=path,
        sse=sse,
        residual_fn=lambda: equation_errors(records, theta, na, nb, nk, n_start, jit)[0],
    )


def block_from_theta(theta: np.ndarray, na: int, nb: Sequence[int], nk: Sequence[int]):
    """An ARX :class:`PolyBlock` (``C = D = F_j = [1]``) from its parameter vector."""
    orders = PolyOrders(int(na), tuple(nb), 0, 0, (0,) * len(nb), tuple(nk))
    return PolyBlock.from_parameters(theta, orders)


def resolve_orders(cfg: IdentifyConfig, n_inputs: int) -> tuple[int, list[int], list[int]]:
    """``na`` and per-input ``nb``, ``nk`` from the config (defaults 2, 2, 1).

    Raises
    ------
    ConfigError
        Per-input lists of the wrong length, or no parameter at all.
    """
    na = DEFAULT_NA if cfg.na is None else int(cfg.na)
    nb = per_input(cfg.nb, n_inputs, DEFAULT_NB, "nb")
    nk = per_input(cfg.nk, n_inputs, DEFAULT_NK, "nk")
    if n_columns(na, nb) == 0:
        raise ConfigError("na = 0 and nb = 0 leave the model without parameters")
    return na, nb, nk


def assemble_model(
    structure: str,
    records: Sequence[IOData],
    blocks: Sequence[PolyBlock],
    sse: Sequence[float],
    targets: Sequence[np.ndarray],
    covariances: Sequence[np.ndarray],
    info: dict,
) -> Model:
    """A polynomial :class:`Model` from per-output one-step error sums and parameter covariances.

    ``sse`` holds the residual sum of squares of each output over the rows whose outputs are
    ``targets``. ``covariance`` is block-diagonal over outputs, ``noise_variance``
    ``SSE_i / (M - d_i)``, ``fit`` the :func:`~sysdiag.identify.criteria.information_criteria`
    of the errors plus ``fit_percent`` (the one-step prediction NRMSE of every output over the
    same rows).
    """
    sse = np.asarray(sse, dtype=float)
    n = int(targets[0].shape[0])
    dims = [c.shape[0] for c in covariances]
    fit = sse_criteria(sse, n, int(sum(dims)))
    fit["fit_percent"] = [_fit_percent(s, y) for s, y in zip(sse, targets, strict=True)]
    first = records[0]
    return Model(
        structure=structure,
        ts=float(first.ts),
        inputs=list(first.inputs),
        outputs=list(first.outputs),
        poly=list(blocks),
        noise_variance=sse / np.maximum(n - np.array(dims), 1),
        covariance=sla.block_diag(*covariances),
        fit=fit,
        info=info,
    )


def _fit_percent(sse: float, y: np.ndarray) -> float:
    """:func:`~sysdiag.identify.criteria.nrmse_fit` of one output from its residual SSE."""
    y = np.ascontiguousarray(y, dtype=float)
    use = use_jit(None, y.shape[0])
    den = math.sqrt(kernel("centered_ss", use)(y, block_size(use, y.shape[0])))
    with np.errstate(divide="ignore", invalid="ignore"):
        return float(100.0 * (1.0 - np.float64(math.sqrt(sse)) / den))


def fit_arx(datas: IOData | list[IOData], cfg: IdentifyConfig) -> Model:
    """Fit an ARX model, one MISO block per output, by least squares (:func:`arx_factor`).

    Parameters
    ----------
    datas : IOData or list of IOData
        Estimation data; several records are stacked row-wise (multi-experiment), each
        dropping its first ``max(na, nk_j + nb_j - 1)`` samples.
    cfg : IdentifyConfig
        ``na`` (default 2), ``nb`` (default 2), ``nk`` (default 1; ints or per-input lists)
        and ``ridge`` (Tikhonov weight on the parameters, default 0).

    Returns
    -------
    Model
        ``structure="arx"``; ``covariance`` block-diagonal over outputs (``sigma_i^2
        (Phi_i^T Phi_i + ridge I)^-1``), ``noise_variance`` ``SSE_i / (M - d_i)``, ``fit`` the
        :func:`~sysdiag.identify.criteria.information_criteria` of the residuals plus
        ``fit_percent`` (one-step prediction NRMSE per output on the estimation rows), ``info``
        ``method, factorization`` (per output ``"normal equations (Cholesky)"`` or
        ``"streamed QR"``, see :func:`arx_factor`), ``orders, n_records, n_samples, n_used,
        first_sample, ridge, condition_number``.

    Raises
    ------
    InputDataError
        No input or output channel, incompatible records, non-finite samples.
    ConfigError
        Per-input order lists of the wrong length.
    EstimationError
        Fewer usable samples than parameters, rank-deficient regressor (input not
        persistently exciting of the needed order).
    """
    records = as_records(datas)
    nu, ny = records[0].u.shape[1], records[0].y.shape[1]
    na, nb, nk = resolve_orders(cfg, nu)
    n0 = max_lag(na, nb, nk)
    names_u = [c.name for c in records[0].inputs]
    fits, blocks = [], []
    for i in range(ny):
        recs = output_records(records, i)
        names = [records[0].outputs[i].name, *names_u]
        f = fit_arx_block(recs, na, nb, nk, ridge=cfg.ridge, n_start=n0, names=names)
        fits.append(f)
        blocks.append(block_from_theta(f.theta, na, nb, nk))
    info = {
        "method": "least squares",
        "factorization": [_FACTOR_NAMES[f.path] for f in fits],
        "orders": {"na": na, "nb": nb, "nk": nk},
        "n_records": len(records),
        "n_samples": int(sum(r.n_samples for r in records)),
        "n_used": int(fits[0].target.shape[0]),
        "first_sample": n0,
        "ridge": float(cfg.ridge),
        "condition_number": [f.condition for f in fits],
    }
    return assemble_model(
        "arx",
        records,
        blocks,
        [f.sse for f in fits],
        [f.target for f in fits],
        [f.covariance for f in fits],
        info,
    )


def _sub_solve(r_aug: np.ndarray, cols: np.ndarray, ridge: float) -> tuple[np.ndarray, float]:
    """Least squares on a column subset of ``[Phi | y]`` from its triangular factor."""
    d = cols.size
    sub = np.asfortranarray(r_aug[:, np.append(cols, r_aug.shape[1] - 1)])
    rs = qr_triangle(sub)
    theta, _ = split_triangle(rs)
    sse = float(rs[d, d] ** 2)
    if ridge > 0:
        sse -= ridge * float(theta @ theta)
    return theta, max(sse, 0.0)


def arx_qr_grid(
    records: Sequence[Record],
    na_values: Sequence[int],
    nb_values: Sequence[int],
    nk: Sequence[int],
    *,
    n_start: int | None = None,
    ridge: float = 0.0,
    method: str = "auto",
    jit: bool | None = None,
) -> list[dict]:
    """Fit every ARX ``(na, nb)`` of a grid (fixed delays) from ONE factorisation.

    The triangular factor ``R`` of the regressor of the largest orders ``[Phi_max | y]`` is
    formed once (:func:`arx_factor`: one Gram pass and a Cholesky factor, or the streamed QR;
    either way ``Phi_max = Q R`` with orthonormal ``Q``); a smaller model uses a column subset
    ``S``, and since ``Phi_max[:, S] = Q R[:, S]`` its least-squares problem is solved exactly
    on the small matrix ``R[:, S | y]`` (a QR of at most ``(d_max + 1)`` rows), which also
    gives its residual sum of squares.

    Parameters
    ----------
    records : sequence of (y, u)
        Per record the output (N,) and inputs (N, nu).
    na_values, nb_values : sequence of int
        Candidate orders (``nb`` is the same for every input).
    nk : sequence of int
        Delay per input.
    n_start : int, optional
        Common first sample of each record (default: the maximal lag of the largest model).
    ridge : float, optional
        Tikhonov weight, as in :func:`fit_arx_block`.
    method : {"auto", "gram", "qr"}, optional
        How the factor is formed (:func:`arx_factor`).
    jit : bool, optional
        Compiled kernels (default: :func:`~sysdiag.identify.kernels.use_jit`).

    Returns
    -------
    list of dict
        Per ``(na, nb)`` (na-major, ascending; the model without parameters is skipped):
        ``na, nb, n_params, theta`` (layout of :func:`block_from_theta`), ``sse`` (without the
        ridge term), ``n_rows``, ``full_rank``.

    Raises
    ------
    EstimationError
        Fewer rows than the parameters of the largest model.
    """
    nu = len(nk)
    na_max, nb_max = max(na_values), max(nb_values)
    nb_full = [nb_max] * nu
    lag0 = max_lag(na_max, nb_full, nk)
    n_start = lag0 if n_start is None else max(n_start, lag0)
    m = check_sample_count(records, na_max, nb_full, nk, n_start)
    dmax = n_columns(na_max, nb_full)
    r_aug, path = arx_factor(records, na_max, nb_full, nk, n_start, ridge, method=method, jit=jit)
    if path == "qr" and not np.all(np.isfinite(r_aug)):
        check_finite(records, ["y", *(f"u{j + 1}" for j in range(nu))])
    rtol = max(m, dmax) * _EPS
    max_full = ridge > 0 or numerical_rank(r_aug[:dmax, :dmax], rtol) == dmax
    out = []
    for na, nb in itertools.product(sorted(set(na_values)), sorted(set(nb_values))):
        d = n_columns(na, [nb] * nu)
        if d == 0:
            continue
        cols = np.concatenate(
            [np.arange(na)] + [na_max + j * nb_max + np.arange(nb) for j in range(nu)]
        ).astype(int)
        full = max_full or numerical_rank(r_aug[:dmax, cols], rtol) == d
        theta, sse = _sub_solve(r_aug, cols, ridge) if full else (np.full(d, np.nan), np.inf)
        out.append(
            {"na": na, "nb": nb, "n_params": d, "theta": theta, "sse": sse, "n_rows": m,
             "full_rank": bool(full)}
        )  # fmt: skip
    return out
