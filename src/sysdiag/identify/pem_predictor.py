"""One-step predictor of the general polynomial model and its exact gradient.

For one output of the model ``A y = sum_j B_j / F_j q^-nk_j u_j + C / D e`` the prediction
error is::

    w_j = B_j / F_j q^-nk_j u_j        (simulated contribution of input j)
    v   = A y - sum_j w_j
    e   = D / C v

computed with ``scipy.signal.lfilter`` from zero initial conditions, record by record. Its
derivatives with respect to the parameters (ordered ``a, b_j, c, d, f_j`` as in
:mod:`sysdiag.model`) are shifted copies of a few filtered signals::

    de/da_k  =  q^-k  D/C y              de/dc_k = -q^-k  e / C
    de/db_jk = -q^-(nk_j + k) D/(C F_j) u_j
    de/dd_k  =  q^-k  v / C              de/df_jk = q^-k  D/(C F_j) w_j

so one gradient evaluation costs at most ``1 + 2 nu + 2`` filter passes whatever the orders;
the columns are obtained by shifting arrays, and zero initial conditions make the shifted
filtered signals the exact derivatives of the finite-record errors. The Jacobian is never held
as an ``N x d`` matrix: it is triangularised chunk by chunk (TSQR), which gives the ``R`` factor
and ``Q^T e`` that the Gauss-Newton/Levenberg-Marquardt step needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter

#: Rows of the Jacobian triangularised at a time (keeps the work in cache and memory bounded).
QR_CHUNK = 8192
#: Largest root radius allowed in C, D and F; roots beyond are reflected or pulled inside.
STABILITY_RADIUS = 1.0 - 1e-7


@dataclass(frozen=True)
class Orders:
    """Orders of one output block (``nb``, ``nf``, ``nk`` one entry per input)."""

    na: int
    nb: tuple[int, ...]
    nc: int
    nd: int
    nf: tuple[int, ...]
    nk: tuple[int, ...]

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return len(self.nb)

    @property
    def n_params(self) -> int:
        """Number of free parameters of the block."""
        return self.na + sum(self.nb) + self.nc + self.nd + sum(self.nf)

    @property
    def has_noise_filter(self) -> bool:
        """Whether the predictor filters through ``D / C``."""
        return self.nc > 0 or self.nd > 0


@dataclass
class Polys:
    """The polynomials of one block (monic ``A, C, D, F_j``; ``B_j`` from its first tap)."""

    A: np.ndarray
    B: list[np.ndarray]
    C: np.ndarray
    D: np.ndarray
    F: list[np.ndarray]


def unpack(theta: np.ndarray, orders: Orders) -> Polys:
    """Split a parameter vector ``a, b_j, c, d, f_j`` into polynomials.

    Parameters
    ----------
    theta : ndarray, shape (d,)
        Parameters in the order of :mod:`sysdiag.model`.
    orders : Orders
        Orders of the block.

    Returns
    -------
    Polys
        Polynomial coefficient arrays (copies).
    """
    theta = np.asarray(theta, dtype=float)
    pos = 0

    def take(n: int) -> np.ndarray:
        nonlocal pos
        out = theta[pos : pos + n].copy()
        pos += n
        return out

    one = np.ones(1)
    a = np.concatenate([one, take(orders.na)])
    b = [take(n) for n in orders.nb]
    c = np.concatenate([one, take(orders.nc)])
    d = np.concatenate([one, take(orders.nd)])
    f = [np.concatenate([one, take(n)]) for n in orders.nf]
    return Polys(a, b, c, d, f)


def pack(p: Polys) -> np.ndarray:
    """Inverse of :func:`unpack`: the free parameters ``a, b_j, c, d, f_j`` as one vector."""
    parts = [p.A[1:], *p.B, p.C[1:], p.D[1:], *(f[1:] for f in p.F)]
    return np.concatenate([np.asarray(x, dtype=float) for x in parts])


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


def stabilize(p: Polys) -> tuple[Polys, bool]:
    """Stabilise ``C``, ``D`` and every ``F_j`` (the filters the predictor inverts or uses).

    Returns
    -------
    Polys
        Stabilised polynomials.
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
    return Polys(p.A, p.B, c, d, fs), ch_c or ch_d or ch_f


def simulate_input(b: np.ndarray, f: np.ndarray, nk: int, u: np.ndarray) -> np.ndarray:
    """``B / F q^-nk u`` from rest (zeros when ``b`` is empty)."""
    n = u.size
    w = np.zeros(n)
    if b.size and nk < n:
        w[nk:] = lfilter(b, f, u[: n - nk])
    return w


def errors(
    p: Polys, orders: Orders, u_rows: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Prediction errors of one record.

    Parameters
    ----------
    p : Polys
        Model polynomials (``C`` must be stable for the errors to stay bounded).
    orders : Orders
        Orders of the block.
    u_rows : ndarray, shape (nu, N)
        Inputs, one row per input.
    y : ndarray, shape (N,)
        Output.

    Returns
    -------
    e : ndarray, shape (N,)
        One-step prediction errors ``D/C (A y - sum_j w_j)``.
    w : list of ndarray
        ``w_j = B_j / F_j q^-nk_j u_j``.
    v : ndarray
        ``A y - sum_j w_j``.
    """
    ws = [
        simulate_input(p.B[j], p.F[j], orders.nk[j], u_rows[j]) for j in range(orders.n_inputs)
    ]
    v = lfilter(p.A, [1.0], y) if orders.na else y.copy()
    for w in ws:
        v -= w
    e = lfilter(p.D, p.C, v) if orders.has_noise_filter else v
    return e, ws, v


def gradient_signals(
    p: Polys, orders: Orders, u_rows: np.ndarray, y: np.ndarray, e, ws, v
) -> tuple[list[np.ndarray], list[tuple[int, int, float]]]:
    """The filtered signals whose shifts are the Jacobian columns, and the column map.

    Returns
    -------
    signals : list of ndarray
        Filtered signals, each of length N.
    columns : list of (signal_index, shift, sign)
        Column ``i`` of the Jacobian is ``sign * q^-shift signals[signal_index]``, in the
        parameter order ``a, b_j, c, d, f_j``.
    """
    noise = orders.has_noise_filter
    sigs: list[np.ndarray] = []
    cols: list[tuple[int, int, float]] = []
    if orders.na:
        sigs.append(lfilter(p.D, p.C, y) if noise else y)
        cols += [(len(sigs) - 1, k, 1.0) for k in range(1, orders.na + 1)]
    f_cols = []
    for j in range(orders.n_inputs):
        den = np.convolve(p.C, p.F[j]) if noise else p.F[j]
        trivial = den.size == 1 and p.D.size == 1
        if orders.nb[j]:
            sigs.append(u_rows[j] if trivial else lfilter(p.D, den, u_rows[j]))
            cols += [(len(sigs) - 1, orders.nk[j] + k, -1.0) for k in range(orders.nb[j])]
        if orders.nf[j]:
            sigs.append(lfilter(p.D, den, ws[j]))
            f_cols += [(len(sigs) - 1, k, 1.0) for k in range(1, orders.nf[j] + 1)]
    if orders.nc:
        sigs.append(lfilter([1.0], p.C, e))
        cols += [(len(sigs) - 1, k, -1.0) for k in range(1, orders.nc + 1)]
    if orders.nd:
        sigs.append(lfilter([1.0], p.C, v))
        cols += [(len(sigs) - 1, k, 1.0) for k in range(1, orders.nd + 1)]
    return sigs, cols + f_cols


def _fill(out: np.ndarray, sig: np.ndarray, shift: int, r0: int, r1: int) -> None:
    """``out[:] = sig[t - shift]`` for ``t`` in ``[r0, r1)``, zero where ``t < shift``."""
    lo = min(max(r0, shift), r1)
    if lo > r0:
        out[: lo - r0] = 0.0
    if lo < r1:
        out[lo - r0 :] = sig[lo - shift : r1 - shift]


def dense_jacobian(sigs, cols, n: int) -> np.ndarray:
    """The ``N x d`` Jacobian ``de/dtheta`` (for tests and small problems)."""
    jac = np.empty((n, len(cols)), order="F")
    for i, (s, k, sign) in enumerate(cols):
        _fill(jac[:, i], sigs[s], k, 0, n)
        jac[:, i] *= sign
    return jac


def triangularize(sigs, cols, e: np.ndarray, chunk: int = QR_CHUNK) -> list[np.ndarray]:
    """Upper-triangular factors of ``[J, e]`` for one record, one per chunk of rows.

    Column signs are left out (they are applied to the final ``R``); see :func:`combine`.
    """
    n, d = e.size, len(cols)
    blocks = []
    for r0 in range(0, n, chunk):
        r1 = min(n, r0 + chunk)
        m = np.empty((r1 - r0, d + 1), order="F")
        for i, (s, k, _) in enumerate(cols):
            _fill(m[:, i], sigs[s], k, r0, r1)
        m[:, d] = e[r0:r1]
        blocks.append(np.linalg.qr(m, mode="r"))
    return blocks


def combine(blocks: list[np.ndarray], cols) -> tuple[np.ndarray, np.ndarray]:
    """Reduce the chunk factors to ``R`` (d x d) and ``Q^T e`` (d,), column signs applied.

    ``J = Q R`` with ``Q`` orthonormal columns, so that
    ``||e + J p||^2 = ||Q^T e + R p||^2 + const``.
    """
    d = len(cols)
    stack = blocks[0] if len(blocks) == 1 else np.vstack(blocks)
    r = np.linalg.qr(stack, mode="r") if len(blocks) > 1 or stack.shape[0] > d + 1 else stack
    full = np.zeros((d + 1, d + 1))
    full[: r.shape[0]] = r[: d + 1]
    signs = np.array([c[2] for c in cols])
    return full[:d, :d] * signs, full[:d, d].copy()
