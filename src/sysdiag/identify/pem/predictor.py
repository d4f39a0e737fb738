"""Exact gradient of the polynomial one-step predictor, and the stability projection.

The prediction errors ``e`` of one output (and the intermediate ``w_j``, ``v``) are those of
:func:`sysdiag.model.predictor.one_step_errors`, zero for ``t < n0 = na + nd``; the loss is the
sum of ``e(t)^2`` over ``t >= n0`` (only ``N - n0`` samples count).

Gradient (parameters ordered ``a, b_j, c, d, f_j`` as in :mod:`sysdiag.model.types`): with ``M`` the
mask ``t >= n0`` and ``L`` the filter ``1/C`` from rest, ``de/dtheta = L M dg/dtheta`` and::

    dg/da_k  =  q^-k D y                dg/dd_k  =  q^-k v
    dg/db_jk = -q^-(nk_j + k) D/F_j u_j  dg/df_jk =  q^-k D/F_j w_j
    de/dc_k  = -q^-k e / C

Each group is one filtered signal ``Y = L D X`` (``D/(C F_j) u_j`` etc., from rest at t = 0)
and its shifts: ``L M q^-k X = q^-k Y - sum_i Y(n0 - i - k) phi_i(t - n0)`` for ``t >= n0``,
where ``phi_i`` (``i = 1..nc``) are the free responses of ``1/C`` from a unit past output
``i`` -- a rank-``nc`` correction confined to the samples where ``phi`` has not yet decayed
below ``PHI_TOL``. So one gradient evaluation costs at most ``1 + 2 nu + 2`` full-length
filter passes whatever the orders. The Jacobian is never held as an ``N x d`` matrix. Its
triangular factor ``R`` and ``Q^T e``, which the Gauss-Newton/Levenberg-Marquardt step needs,
come from the Gram matrix of ``[J, e]`` when that is well-conditioned: every column is a
shifted signal, so the Gram matrix is the lagged cross-products of the few signals and ``e``
(one compiled pass, :func:`sysdiag.identify.regressors.lag_products`) plus the first rows (the
start-up correction and the shifts reaching before t = 0) formed densely, and its Cholesky
factor is checked as ARX's (:func:`sysdiag.identify.arx.gram_factor`). Otherwise the Jacobian
is triangularised chunk by chunk (TSQR, Householder).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter, lfiltic

from sysdiag.model.types import PolyBlock

#: Rows of the Jacobian triangularised at a time (keeps the work in cache and memory bounded).
QR_CHUNK = 8192
#: Largest root radius allowed in C, D and F; roots beyond are reflected or pulled inside.
STABILITY_RADIUS = 1.0 - 1e-7
#: Relative size below which the free responses of 1/C count as decayed.
PHI_TOL = 1e-18


def stabilize_poly(poly: np.ndarray) -> tuple[np.ndarray, bool]:
    """Reflect the roots of a monic polynomial in ``q^-1`` into the unit disc.

    Roots ``r`` with ``|r| > 1`` become ``1 / conj(r)`` (which keeps the magnitude response
    of a noise filter up to a constant, as MATLAB does); roots with a radius above
    ``STABILITY_RADIUS`` are then pulled to that radius.

    Parameters
    ----------
    poly : ndarray
        ``[1, p_1, ..., p_n]``.

    Returns
    -------
    ndarray
        The stabilised polynomial (the input itself when it was already stable).
    bool
        Whether anything changed.
    """
    n = poly.size - 1
    if n == 0:
        return poly, False
    if n == 1:
        if abs(poly[1]) <= STABILITY_RADIUS:
            return poly, False
        r = 1.0 / poly[1] if abs(poly[1]) > 1.0 else poly[1]
        r = float(np.clip(r, -STABILITY_RADIUS, STABILITY_RADIUS))
        return np.array([1.0, r]), True
    roots = np.roots(poly)
    mag = np.abs(roots)
    if np.all(mag <= STABILITY_RADIUS):
        return poly, False
    roots = np.where(mag > 1.0, 1.0 / np.conj(roots), roots)
    mag = np.abs(roots)
    roots = np.where(mag > STABILITY_RADIUS, roots * (STABILITY_RADIUS / mag), roots)
    return np.real(np.poly(roots)), True


def stabilize(p: PolyBlock) -> tuple[PolyBlock, bool]:
    """Stabilise ``C``, ``D`` and every ``F_j`` (the filters the predictor inverts or uses).

    Returns
    -------
    PolyBlock
        Stabilised polynomials (``A``, ``B`` and the delays as they were).
    bool
        Whether any root was moved.
    """
    c, ch_c = stabilize_poly(p.C)
    d, ch_d = stabilize_poly(p.D)
    fs, ch_f = [], False
    for f in p.F:
        f2, ch = stabilize_poly(f)
        fs.append(f2)
        ch_f = ch_f or ch
    return PolyBlock(p.A, p.B, c, d, fs, p.nk), ch_c or ch_d or ch_f


@dataclass
class JacobianParts:
    """The Jacobian of one record as shifted filtered signals plus a start-up correction.

    Column ``i`` (rows ``t >= n0``) is ``sign_i * (q^-shift_i signals[s_i])(t) -
    (phi @ beta[:, i])(t - n0)``; see the module docstring.
    """

    signals: list[np.ndarray]
    columns: list[tuple[int, int, float]]
    n0: int
    phi: np.ndarray
    beta: np.ndarray


def _free_responses(c: np.ndarray, length: int) -> np.ndarray:
    """``phi_i`` (columns) of ``1/C`` from a unit past output ``y(-i) = 1``, ``i = 1..nc``."""
    nc = c.size - 1
    radius = float(np.max(np.abs(np.roots(c)))) if nc else 0.0
    if radius > 0.0:
        decay = int(np.ceil(np.log(PHI_TOL) / np.log(radius))) if radius < 1.0 else length
        length = min(length, 2 * decay + 4 * nc + 16)
    else:
        length = min(length, nc)
    phi = np.empty((length, nc))
    zeros = np.zeros(length)
    for i in range(nc):
        past = np.zeros(nc)
        past[i] = 1.0
        phi[:, i] = lfilter([1.0], c, zeros, zi=lfiltic([1.0], c, past))[0]
    return phi


def gradient_signals(p: PolyBlock, u_rows: np.ndarray, y: np.ndarray, e, ws, v) -> JacobianParts:
    """The filtered signals whose shifts make the Jacobian, and the start-up correction.

    Parameters
    ----------
    p, u_rows, y
        As for :func:`~sysdiag.model.predictor.one_step_errors`.
    e, ws, v
        The outputs of :func:`~sysdiag.model.predictor.one_step_errors` at ``p``.

    Returns
    -------
    JacobianParts
        Columns in the parameter order ``a, b_j, c, d, f_j``.
    """
    orders = p.poly_orders
    noise = orders.has_noise_filter
    n0, nc = orders.n_start, orders.nc
    sigs: list[np.ndarray] = []
    cols: list[tuple[int, int, float]] = []
    corrected: list[bool] = []

    def add(sig: np.ndarray, shifts, sign: float, correct: bool = True) -> None:
        sigs.append(sig)
        cols.extend((len(sigs) - 1, k, sign) for k in shifts)
        corrected.extend([correct] * len(shifts))

    if orders.na:
        add(lfilter(p.D, p.C, y) if noise else y, range(1, orders.na + 1), 1.0)
    f_part = []
    for j in range(orders.n_inputs):
        den = np.convolve(p.C, p.F[j]) if noise else p.F[j]
        trivial = den.size == 1 and p.D.size == 1
        if orders.nb[j]:
            nk = orders.nk[j]
            sig = u_rows[j] if trivial else lfilter(p.D, den, u_rows[j])
            add(sig, range(nk, nk + orders.nb[j]), -1.0)
        if orders.nf[j]:
            f_part.append((lfilter(p.D, den, ws[j]), range(1, orders.nf[j] + 1)))
    if nc:
        add(lfilter([1.0], p.C, e), range(1, nc + 1), -1.0, correct=False)
    if orders.nd:
        add(lfilter([1.0], p.C, v), range(1, orders.nd + 1), 1.0)
    for sig, shifts in f_part:
        add(sig, shifts, 1.0)
    n = y.size
    beta = np.zeros((nc, len(cols)))
    if nc and n0:
        for col, ((s, k, sign), corr) in enumerate(zip(cols, corrected, strict=True)):
            if not corr:
                continue
            for i in range(1, nc + 1):
                t = n0 - i - k
                if 0 <= t < n:
                    beta[i - 1, col] = sign * sigs[s][t]
    use = nc and n0 and np.any(beta)
    phi = _free_responses(p.C, max(n - n0, 0)) if use else np.zeros((0, nc))
    return JacobianParts(sigs, cols, n0, phi, beta)


def _fill(out: np.ndarray, sig: np.ndarray, shift: int, r0: int, r1: int) -> None:
    """``out[:] = sig[t - shift]`` for ``t`` in ``[r0, r1)``, zero where ``t < shift``."""
    lo = min(max(r0, shift), r1)
    if lo > r0:
        out[: lo - r0] = 0.0
    if lo < r1:
        out[lo - r0 :] = sig[lo - shift : r1 - shift]


def _block(parts: JacobianParts, e: np.ndarray | None, r0: int, r1: int, signed: bool):
    d = len(parts.columns)
    m = np.empty((r1 - r0, d + (e is not None)), order="F")
    for i, (s, k, sign) in enumerate(parts.columns):
        _fill(m[:, i], parts.signals[s], k, r0, r1)
        if signed and sign != 1.0:
            m[:, i] *= sign
    n0, length = parts.n0, parts.phi.shape[0]
    if length and r0 < n0 + length:
        hi = min(r1, n0 + length)
        corr = parts.phi[r0 - n0 : hi - n0] @ parts.beta
        if not signed:
            corr *= np.array([c[2] for c in parts.columns])
        m[: hi - r0, :d] -= corr
    if e is not None:
        m[:, d] = e[r0:r1]
    return m


def dense_jacobian(parts: JacobianParts, n: int) -> np.ndarray:
    """The dense Jacobian (for tests and small problems).

    Parameters
    ----------
    parts : JacobianParts
        From :func:`gradient_signals`.
    n : int
        Record length N.

    Returns
    -------
    ndarray, shape (N - n0, d)
        ``de/dtheta`` over the samples ``t >= n0`` of the loss.
    """
    return _block(parts, None, parts.n0, n, signed=True)


def triangularize(
    parts: JacobianParts,
    e: np.ndarray,
    chunk: int = QR_CHUNK,
    method: str = "auto",
    jit: bool | None = None,
) -> list[np.ndarray]:
    """Upper-triangular factors of ``[J, e]`` (rows ``t >= n0``) of one record.

    Parameters
    ----------
    parts : JacobianParts
        From :func:`gradient_signals`.
    e : ndarray, shape (N,)
        Prediction errors.
    chunk : int
        Rows per Householder QR.
    method : {"auto", "qr"}, optional
        ``"auto"``: the Cholesky factor of the Gram matrix (:func:`gram_triangle`) when it is
        accepted, else the chunked QR; ``"qr"``: always the chunked QR.
    jit : bool, optional
        Compiled Gram kernel (default :func:`sysdiag.identify.kernels.use_jit`).

    Returns
    -------
    list of ndarray
        One ``R`` factor (at most ``(d+1) x (d+1)``) per chunk (a single one from the Gram
        path), without the column signs (applied by :func:`combine`).
    """
    if method != "qr":
        r = gram_triangle(parts, e, jit)
        if r is not None:
            return [r]
    return [
        np.linalg.qr(_block(parts, e, r0, min(e.size, r0 + chunk), signed=False), mode="r")
        for r0 in range(parts.n0, e.size, chunk)
    ]


def gram_triangle(parts: JacobianParts, e: np.ndarray, jit: bool | None = None):
    """Cholesky factor of ``[J, e]^T [J, e]`` (unsigned columns), or None when refused.

    Rows from ``n0`` up to the last one that the start-up correction or a shift reaching
    before t = 0 touches are formed densely (:func:`_block`); the rest is the lagged products
    of the signals and ``e`` (one pass). None when the record is short or
    :func:`sysdiag.identify.arx.gram_factor` refuses the matrix (ill-conditioned, singular,
    an error almost in the span of the Jacobian): the caller then uses the QR.
    """
    from sysdiag.identify.arx import gram_factor
    from sysdiag.identify.regressors import gram_from_products, lag_products

    d = len(parts.columns)
    n = e.size
    shifts = [k for _, k, _ in parts.columns]
    dense_end = max(parts.n0, max(shifts, default=0), parts.n0 + parts.phi.shape[0])
    if n - dense_end <= 4 * (d + 1):
        return None
    head = _block(parts, e, parts.n0, dense_end, signed=False)
    ch = np.array([s for s, _, _ in parts.columns] + [len(parts.signals)], dtype=np.int64)
    lag = np.array([*shifts, 0], dtype=np.int64)
    chans = tuple(np.ascontiguousarray(x, dtype=np.float64) for x in (*parts.signals, e))
    cols = (ch, lag, np.ones(d + 1))
    gram = gram_from_products(lag_products([chans], ch, lag, dense_end, jit), cols, cols)
    got = gram_factor(gram + head.T @ head)
    return None if got is None else got[0]


def combine(blocks: list[np.ndarray], cols) -> tuple[np.ndarray, np.ndarray]:
    """Reduce the chunk factors of all records to one ``R`` and ``Q^T e``.

    Parameters
    ----------
    blocks : list of ndarray
        Factors from :func:`triangularize` (any number of records).
    cols : list of (int, int, float)
        The column map (for the signs).

    Returns
    -------
    r : ndarray, shape (d, d)
        Upper triangular, ``J = Q R`` with orthonormal ``Q``.
    qte : ndarray, shape (d,)
        ``Q^T e``, so that ``||e + J p||^2 = ||Q^T e + R p||^2 + const``.
    """
    d = len(cols)
    stack = blocks[0] if len(blocks) == 1 else np.vstack(blocks)
    r = np.linalg.qr(stack, mode="r") if len(blocks) > 1 or stack.shape[0] > d + 1 else stack
    full = np.zeros((d + 1, d + 1))
    full[: r.shape[0]] = r[: d + 1]
    signs = np.array([c[2] for c in cols])
    return full[:d, :d] * signs, full[:d, d].copy()
