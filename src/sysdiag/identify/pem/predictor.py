"""One-step predictor of the general polynomial model and its exact gradient.

For one output of the model ``A y = sum_j B_j / F_j q^-nk_j u_j + C / D e`` the prediction
error is::

    w_j = B_j / F_j q^-nk_j u_j        (simulated contribution of input j, from rest)
    v   = A y - sum_j w_j
    g   = D v,  set to 0 for t < n0 = na + nd
    e   = g / C                         (from rest)

all with ``scipy.signal.lfilter`` and zero initial conditions, record by record. The first
``n0 = na + nd`` samples of ``D A y`` would need outputs from before the record; rather than
inventing zeros for them (which injects a start-up error of the size of the *output* noise,
not of the innovations, and drags ``C`` towards the unit circle when the noise is strongly
coloured), the predictor starts at ``t = n0`` with ``1/C`` at rest and ``e(t < n0) = 0``.
The loss is the sum of ``e(t)^2`` over ``t >= n0`` (only ``N - n0`` samples count). OE has
``n0 = 0``: plain zero initial conditions.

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
filter passes whatever the orders. The Jacobian is never held as an ``N x d`` matrix: it is
triangularised chunk by chunk (TSQR), which gives the ``R`` factor and ``Q^T e`` that the
Gauss-Newton/Levenberg-Marquardt step needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter, lfiltic

#: Rows of the Jacobian triangularised at a time (keeps the work in cache and memory bounded).
QR_CHUNK = 8192
#: Largest root radius allowed in C, D and F; roots beyond are reflected or pulled inside.
STABILITY_RADIUS = 1.0 - 1e-7
#: Relative size below which the free responses of 1/C count as decayed.
PHI_TOL = 1e-18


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

    @property
    def n_start(self) -> int:
        """First sample ``n0 = na + nd`` of the prediction errors (see the module docstring)."""
        return self.na + self.nd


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
        Parameters in the order of :mod:`sysdiag.model.types`.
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
    """``B / F q^-nk u`` from rest.

    Parameters
    ----------
    b, f : ndarray
        Numerator (from its first tap) and monic denominator in ``q^-1``.
    nk : int
        Delay in samples.
    u : ndarray, shape (N,)
        Input.

    Returns
    -------
    ndarray, shape (N,)
        The filtered, delayed input (zeros when ``b`` is empty).
    """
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
        One-step prediction errors; zero for ``t < n0`` (not part of the loss).
    w : list of ndarray
        ``w_j = B_j / F_j q^-nk_j u_j``.
    v : ndarray
        ``A y - sum_j w_j``.
    """
    ws = [simulate_input(p.B[j], p.F[j], orders.nk[j], u_rows[j]) for j in range(orders.n_inputs)]
    v = lfilter(p.A, [1.0], y) if orders.na else y.copy()
    for w in ws:
        v -= w
    g = lfilter(p.D, [1.0], v) if orders.nd else v.copy()
    g[: orders.n_start] = 0.0
    e = lfilter([1.0], p.C, g) if orders.nc else g
    return e, ws, v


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


def gradient_signals(
    p: Polys, orders: Orders, u_rows: np.ndarray, y: np.ndarray, e, ws, v
) -> JacobianParts:
    """The filtered signals whose shifts make the Jacobian, and the start-up correction.

    Parameters
    ----------
    p, orders, u_rows, y
        As for :func:`errors`.
    e, ws, v
        The outputs of :func:`errors` at ``p``.

    Returns
    -------
    JacobianParts
        Columns in the parameter order ``a, b_j, c, d, f_j``.
    """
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


def triangularize(parts: JacobianParts, e: np.ndarray, chunk: int = QR_CHUNK) -> list[np.ndarray]:
    """Upper-triangular factors of ``[J, e]`` (rows ``t >= n0``) of one record, per chunk.

    Parameters
    ----------
    parts : JacobianParts
        From :func:`gradient_signals`.
    e : ndarray, shape (N,)
        Prediction errors.
    chunk : int
        Rows per Householder QR.

    Returns
    -------
    list of ndarray
        One ``R`` factor (at most ``(d+1) x (d+1)``) per chunk, without the column signs
        (applied by :func:`combine`).
    """
    return [
        np.linalg.qr(_block(parts, e, r0, min(e.size, r0 + chunk), signed=False), mode="r")
        for r0 in range(parts.n0, e.size, chunk)
    ]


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
