"""Starting points for the prediction-error search.

A plain ARX fit is biased whenever the noise is not ``1/A e`` and starts the search in the wrong
basin at low SNR, so each structure has a consistent initialiser:

* ``"smb"`` -- Steiglitz-McBride iterations for ``B/F`` (OE; the instrumental-variable
  variant, SRIV, for BJ and for the ``B/A`` part of ARMAX, which stays consistent under coloured
  noise); several inputs by back-fitting (each input refitted on the output minus the others'
  current contributions) or by one joint fit with a common denominator, whichever leaves the
  smaller output error (:func:`transfer_start`).
* ``"hannan_rissanen"`` -- ARMAX: a long ARX model estimates the innovations ``e``, then one
  least-squares fit of ``A y = B u + C e`` on the lagged estimated innovations.
* ``"iv"`` -- instrumental variables with instruments simulated from an ARX fit (the second
  stage of IV4), and SRIV for OE/BJ.
* ``"arx"`` -- least squares ARX; ``F = A_arx`` for output-error type structures.
* ``"sriv_split"`` -- general model with ``na > 0`` and ``nf`` or ``nd``: SRIV for
  ``B/(A F)``, an ARMA fit for ``C/(A D)``, and ``A`` from the roots the two denominators share
  (starting ``A`` or ``F`` at 1 lands in the basin where ``A`` and ``F`` swap roots).

Noise polynomials of BJ (and of the other structures when started by IV/SM) come from a
Hannan-Rissanen ARMA fit of the residual ``A y - sum B/F u``. All records are lists of
``(u_rows (nu, N), y (N,))`` pairs; regressions use the samples after the largest lag.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from sysdiag.errors import SysdiagError
from sysdiag.identify.pem.predictor import stabilize_poly
from sysdiag.model.predictor import simulate_input
from sysdiag.model.types import PolyBlock, PolyOrders

#: Largest number of Steiglitz-McBride iterations, and their relative stopping tolerance.
SMB_MAX_ITER = 10
SMB_TOL = 1e-7
#: Back-fitting sweeps over the inputs of a multi-input output-error start.
MISO_SWEEPS = 4
#: Long ARX / AR order: LONG_ORDER_FACTOR times the model order, within these bounds, and at
#: most a fraction LONG_ORDER_SAMPLES of the samples per regressor.
LONG_ORDER_MIN = 10
LONG_ORDER_MAX = 40
LONG_ORDER_FACTOR = 4
LONG_ORDER_SAMPLES = 0.05
#: Relative imaginary part below which a root counts as real.
COMPLEX_TOL = 1e-8


Col = tuple[int, int, float]


def _at(x: np.ndarray, t: int) -> float:
    return float(x[t]) if 0 <= t < x.size else 0.0


def _cross(sigs: list[np.ndarray], left: list[Col], right: list[Col], start: int) -> np.ndarray:
    """``sum_{t >= start} l_i(t) r_j(t)`` for columns ``sign * x_s(t - k)`` of one record.

    Entries of equal lag difference are walked along with the exact one-sample update
    ``S(k+1, m+1) = S(k, m) + x(start-1-k) z(start-1-m) - x(N-1-k) z(N-1-m)``, so the cost is
    one dot product per (signal pair, lag difference) instead of one per entry.
    """
    n = sigs[0].size
    out = np.zeros((len(left), len(right)))
    groups: dict[tuple[int, int, int], list[tuple[int, int, int]]] = {}
    for i, (sa, ka, _) in enumerate(left):
        for j, (sb, kb, _) in enumerate(right):
            # the sum is symmetric: an entry and its mirror share one group
            lo, hi = ((sa, ka), (sb, kb)) if (sa, ka) <= (sb, kb) else ((sb, kb), (sa, ka))
            groups.setdefault((lo[0], hi[0], hi[1] - lo[1]), []).append((lo[1], i, j))
    for (sa, sb, delta), items in groups.items():
        xa, xb = sigs[sa], sigs[sb]
        items.sort()
        cur = items[0][0]
        lo = max(start, cur, cur + delta)
        val = float(np.dot(xa[lo - cur : n - cur], xb[lo - cur - delta : n - cur - delta]))
        val = val if lo < n else 0.0
        for ka, i, j in items:
            while cur < ka:
                val += _at(xa, start - 1 - cur) * _at(xb, start - 1 - cur - delta)
                val -= _at(xa, n - 1 - cur) * _at(xb, n - 1 - cur - delta)
                cur += 1
            out[i, j] = val
    sl = np.array([c[2] for c in left])
    sr = np.array([c[2] for c in right])
    return out * sl[:, None] * sr[None, :]


def _regress(records, cols: list[Col], start: int, inst: list[Col] | None = None) -> np.ndarray:
    """Least squares (or IV with instrument columns `inst`) of signal 0 on `cols`.

    Parameters
    ----------
    records : list of list of ndarray
        Per record, the signals the columns refer to; signal 0 is the regressand.
    cols : list of (signal, shift, sign)
        Regressor columns ``sign * x_signal(t - shift)``.
    start : int
        First sample of the regression (the largest lag).
    inst : list of (signal, shift, sign), optional
        Instruments, as many as `cols`.

    Returns
    -------
    ndarray
        Parameters. The (cross-)moment matrices come from :func:`_cross` in ``O(N d)``; the
        small system is equilibrated and solved by SVD least squares. This squares the
        condition number, acceptable for a start point that the PEM search refines.
    """
    if not cols:
        return np.zeros(0)
    left = cols if inst is None else inst
    g = sum(_cross(sigs, left, [*cols, (0, 0, 1.0)], start) for sigs in records)
    return solve_moments(g)


def solve_moments(g: np.ndarray) -> np.ndarray:
    """The parameters of :func:`_regress` from its moments ``g = [L^T Phi | L^T y]`` (the
    instruments or regressors ``L``): equilibrated, solved by SVD least squares.

    Parameters
    ----------
    g : ndarray, shape (d, d + 1)
        Cross-moments of the instrument (or regressor) columns with the regressor columns and
        the regressand, summed over the samples of the regression (also accumulated block by
        block by the streamed estimators, :mod:`sysdiag.identify.streamed`).

    Returns
    -------
    ndarray, shape (d,)
    """
    lhs, rhs = g[:, :-1], g[:, -1]
    sl = np.linalg.norm(lhs, axis=1)
    sl[sl == 0] = 1.0
    sr = np.linalg.norm(lhs / sl[:, None], axis=0)
    sr[sr == 0] = 1.0
    theta = np.linalg.lstsq(lhs / sl[:, None] / sr[None, :], rhs / sl, rcond=None)[0]
    return theta / sr


def _lag_cols(sig: int, shifts, sign: float = 1.0) -> list[Col]:
    return [(sig, k, sign) for k in shifts]


def _input_cols(first_sig: int, nb, nk) -> list[Col]:
    cols = []
    for j, (n, k) in enumerate(zip(nb, nk, strict=True)):
        cols += _lag_cols(first_sig + j, range(k, k + n))
    return cols


def _input_start(nb, nk) -> int:
    """Largest input lag ``nk_j + nb_j - 1`` (0 without inputs)."""
    return max([0, *(k + n - 1 for n, k in zip(nb, nk, strict=True) if n)])


def arx(records, na: int, nb, nk) -> tuple[np.ndarray, list[np.ndarray]]:
    """Least-squares ARX ``A y = sum_j B_j q^-nk_j u_j + e``.

    Parameters
    ----------
    records : list of (ndarray, ndarray)
        ``(u_rows (nu, N), y (N,))`` per record.
    na : int
        Order of ``A``.
    nb, nk : sequence of int
        Number of ``B_j`` coefficients and delay per input.

    Returns
    -------
    A : ndarray
        Monic ``A``.
    B : list of ndarray
        ``B_j`` per input.
    """
    start = max(na, _input_start(nb, nk))
    cols = _lag_cols(0, range(1, na + 1), -1.0) + _input_cols(1, nb, nk)
    th = _regress([[y, *u] for u, y in records], cols, start)
    return np.concatenate([[1.0], th[:na]]), _split(th[na:], nb)


def _long_order(n_samples: int, model_order: int, n_signals: int) -> int:
    cap = min(LONG_ORDER_MAX, LONG_ORDER_SAMPLES * n_samples / n_signals)
    order = int(np.clip(LONG_ORDER_FACTOR * model_order, LONG_ORDER_MIN, cap))
    return max(order, model_order, 1)


def arma(records: list[np.ndarray], n_ar: int, n_ma: int) -> tuple[np.ndarray, np.ndarray]:
    """Hannan-Rissanen ARMA fit ``D v = C e`` of time series.

    A long AR model gives innovation estimates ``e_hat``; ``v(t) = -sum d_k v(t-k) +
    sum c_k e_hat(t-k) + e(t)`` is then solved by least squares.

    Parameters
    ----------
    records : list of ndarray
        One series per record.
    n_ar, n_ma : int
        Orders of ``D`` and ``C``.

    Returns
    -------
    D, C : ndarray
        Monic polynomials, both stabilised.
    """
    if n_ar == 0 and n_ma == 0:
        return np.ones(1), np.ones(1)
    n_long = _long_order(sum(v.size for v in records), n_ar + n_ma, 1)
    sigs = [[v] for v in records]
    start = n_ar
    if n_ma:
        ar = np.concatenate(
            [[1.0], _regress(sigs, _lag_cols(0, range(1, n_long + 1), -1.0), n_long)]
        )
        sigs = [[v, lfilter(ar, [1.0], v)] for v in records]
        start = max(n_ar, n_long)
    cols = _lag_cols(0, range(1, n_ar + 1), -1.0) + _lag_cols(1, range(1, n_ma + 1))
    th = _regress(sigs, cols, start)
    d = stabilize_poly(np.concatenate([[1.0], th[:n_ar]]))[0]
    c = stabilize_poly(np.concatenate([[1.0], th[n_ar:]]))[0]
    return d, c


def steiglitz_mcbride(
    records, inputs, nb, nf: int, nk, targets=None, instrumental: bool = False
) -> tuple[list[np.ndarray], np.ndarray]:
    """Steiglitz-McBride estimate of ``y = sum_j B_j/F q^-nk_j u_j + noise`` (common ``F``).

    Each iteration filters inputs and output by ``1/F`` of the previous iterate and solves the
    ARX equation ``F (y/F) = sum_j B_j (u_j/F)`` by least squares, or with the simulated
    noise-free output as instruments (SRIV) when `instrumental`. Starts from ARX; ``F`` is
    stabilised after every iteration.

    Parameters
    ----------
    records : list of (ndarray, ndarray)
        ``(u_rows, y)`` per record.
    inputs : sequence of int
        Indices of the inputs in the model.
    nb, nk : sequence of int
        Number of ``B_j`` coefficients and delay, one per entry of `inputs`.
    nf : int
        Order of the common denominator.
    targets : list of ndarray, optional
        Replaces each record's ``y`` (for back-fitting several inputs).
    instrumental : bool
        Use the SRIV instruments.

    Returns
    -------
    B : list of ndarray
        One per entry of `inputs`.
    F : ndarray
        Monic, stable.
    """
    ys = [y for _, y in records] if targets is None else targets
    us = [u[list(inputs)] for u, _ in records]
    pairs = list(zip(us, ys, strict=True))
    f, bs = arx(pairs, nf, nb, nk)
    f = stabilize_poly(f)[0]
    if nf == 0 or sum(nb) == 0:
        return bs, f if sum(nb) else _unit(nf)
    start = max(nf, _input_start(nb, nk))
    m = len(nb)
    cols = _lag_cols(0, range(1, nf + 1), -1.0) + _input_cols(1, nb, nk)
    inst = _lag_cols(m + 1, range(1, nf + 1), -1.0) + _input_cols(1, nb, nk)
    theta = np.concatenate([f[1:], *bs])
    for _ in range(SMB_MAX_ITER):
        recs = []
        for u, y in pairs:
            sig = [lfilter([1.0], f, y), *(lfilter([1.0], f, u[i]) for i in range(m))]
            if instrumental:
                x = sum(simulate_input(b, f, k, ui) for b, k, ui in zip(bs, nk, u, strict=True))
                sig.append(lfilter([1.0], f, x))
            recs.append(sig)
        new = _regress(recs, cols, start, inst if instrumental else None)
        f = stabilize_poly(np.concatenate([[1.0], new[:nf]]))[0]
        bs = _split(new[nf:], nb)
        new = np.concatenate([f[1:], *bs])
        change = np.linalg.norm(new - theta) / max(np.linalg.norm(new), 1e-300)
        theta = new
        if change < SMB_TOL:
            break
    return bs, f


def _unit(n: int) -> np.ndarray:
    """The monic polynomial ``1 + 0 q^-1 + ... + 0 q^-n``."""
    return np.concatenate([[1.0], np.zeros(n)])


def _split(th: np.ndarray, sizes) -> list[np.ndarray]:
    out, pos = [], 0
    for n in sizes:
        out.append(th[pos : pos + n].copy())
        pos += n
    return out


def transfer_start(records, orders: PolyOrders, instrumental: bool) -> tuple[list, list]:
    """``B_j, F_j`` of every input by Steiglitz-McBride over several inputs.

    Two candidates when the inputs share one ``nf``: back-fitting (:func:`_backfit`, right
    when the ``F_j`` differ) and one joint fit with a common denominator ``F_j = F`` (right
    for any plant with one set of modes, e.g. a state-space MIMO plant, where back-fitting
    treats the other inputs' coloured responses as noise and plain Steiglitz-McBride is then
    biased: the search from it stalled far from the minimum). The candidate with the smaller
    output-error sum of squares is the start.

    Parameters
    ----------
    records : list of (ndarray, ndarray)
        ``(u_rows, y)`` per record.
    orders : PolyOrders
        ``nb``, ``nf``, ``nk`` are used.
    instrumental : bool
        SRIV instead of plain Steiglitz-McBride.

    Returns
    -------
    B, F : list of ndarray
        One per input (``F_j`` stable).
    """
    bs, fs = _backfit(records, orders, instrumental)
    nu, nf = orders.n_inputs, orders.nf[0]
    if nu == 1 or nf == 0 or len(set(orders.nf)) > 1 or not all(orders.nb):
        return bs, fs
    best, best_sse = (bs, fs), _output_sse(records, bs, fs, orders)
    # SRIV's joint fit can land in a worse basin than the plain one: both are candidates.
    for iv in sorted({instrumental, False}, reverse=True):
        jb, jf = steiglitz_mcbride(records, range(nu), orders.nb, nf, orders.nk, instrumental=iv)
        joint = (jb, [jf.copy() for _ in range(nu)])
        sse = _output_sse(records, *joint, orders)
        if sse < best_sse:
            best, best_sse = joint, sse
    return best


def _output_sse(records, bs, fs, orders: PolyOrders) -> float:
    """``sum ||y - sum_j B_j/F_j u_j||^2`` over the records (inf when not finite)."""
    with np.errstate(all="ignore"):
        sse = sum(float(np.dot(v, v)) for v in _residuals(records, np.ones(1), bs, fs, orders))
    return sse if np.isfinite(sse) else np.inf


def _backfit(records, orders: PolyOrders, instrumental: bool) -> tuple[list, list]:
    """Each input's ``B_j/F_j`` refitted on the output minus the others' current responses."""
    nu = orders.n_inputs
    ws = [[np.zeros_like(y) for _, y in records] for _ in range(nu)]
    bs, fs = [np.zeros(n) for n in orders.nb], [_unit(n) for n in orders.nf]
    for _ in range(MISO_SWEEPS if nu > 1 else 1):
        for j in range(nu):
            if orders.nb[j] == 0:
                continue
            targets = [
                y - sum(ws[i][r] for i in range(nu) if i != j) for r, (_, y) in enumerate(records)
            ]
            (bs[j],), fs[j] = steiglitz_mcbride(
                records, [j], [orders.nb[j]], orders.nf[j], [orders.nk[j]], targets, instrumental
            )
            ws[j] = [simulate_input(bs[j], fs[j], orders.nk[j], u[j]) for u, _ in records]
    return bs, fs


def hannan_rissanen(records, orders: PolyOrders) -> tuple[np.ndarray, list, np.ndarray]:
    """ARMAX start: long ARX innovations ``e_hat``, then least squares of ``A y = B u + C e``.

    Parameters
    ----------
    records : list of (ndarray, ndarray)
        ``(u_rows, y)`` per record.
    orders : PolyOrders
        ``na``, ``nb``, ``nc``, ``nk`` are used.

    Returns
    -------
    A : ndarray
    B : list of ndarray
    C : ndarray
        Stabilised.
    """
    na, nc, nb, nk = orders.na, orders.nc, orders.nb, orders.nk
    n_tot = sum(y.size for _, y in records)
    n_long = _long_order(n_tot, na + nc + max(nb, default=0), 1 + orders.n_inputs)
    a_l, b_l = arx(records, n_long, tuple(max(n_long, n) if n else 0 for n in nb), nk)
    recs = []
    for u, y in records:
        e = lfilter(a_l, [1.0], y)
        for j in range(orders.n_inputs):
            e -= simulate_input(b_l[j], np.ones(1), nk[j], u[j])
        recs.append([y, *u, e])
    start = max(na, nc, n_long, _input_start(nb, nk))
    cols = _lag_cols(0, range(1, na + 1), -1.0) + _input_cols(1, nb, nk)
    cols += _lag_cols(1 + orders.n_inputs, range(1, nc + 1))
    th = _regress(recs, cols, start)
    bs = _split(th[na:], nb)
    c = stabilize_poly(np.concatenate([[1.0], th[na + sum(nb) :]]))[0]
    return np.concatenate([[1.0], th[:na]]), bs, c


def iv_armax(records, orders: PolyOrders) -> tuple[np.ndarray, list]:
    """``A, B_j`` by IV with instruments simulated from an ARX fit (``x = B_arx/A_arx u``).

    Parameters
    ----------
    records : list of (ndarray, ndarray)
        ``(u_rows, y)`` per record.
    orders : PolyOrders
        ``na``, ``nb``, ``nk`` are used.

    Returns
    -------
    A : ndarray
    B : list of ndarray
    """
    na, nb, nk, nu = orders.na, orders.nb, orders.nk, orders.n_inputs
    a0, b0 = arx(records, na, nb, nk)
    a0 = stabilize_poly(a0)[0]
    recs = []
    for u, y in records:
        x = sum((simulate_input(b0[j], a0, nk[j], u[j]) for j in range(nu)), np.zeros_like(y))
        recs.append([y, *u, x])
    cols = _lag_cols(0, range(1, na + 1), -1.0) + _input_cols(1, nb, nk)
    inst = _lag_cols(1 + nu, range(1, na + 1), -1.0) + _input_cols(1, nb, nk)
    th = _regress(recs, cols, max(na, _input_start(nb, nk)), inst)
    return np.concatenate([[1.0], th[:na]]), _split(th[na:], nb)


def _poly_from_roots(roots) -> np.ndarray:
    return np.real(np.poly(np.asarray(roots, dtype=complex))) if len(roots) else np.ones(1)


def _take_closest(pool: list, root: complex) -> None:
    if pool:
        pool.pop(int(np.argmin([abs(r - root) for r in pool])))


def split_common(g_roots, h_roots, na: int) -> tuple[list, list, list]:
    """Split off the ``na`` roots shared by a transfer and a noise denominator (the ``A``).

    Pairs of roots (one of each set) are taken closest first, complex ones together with their
    conjugates; the shared root is the pair's mean.

    Parameters
    ----------
    g_roots, h_roots : array_like of complex
        Roots of the transfer and of the noise denominator.
    na : int
        Number of shared roots wanted.

    Returns
    -------
    shared, rest_g, rest_h : list of complex
    """
    g, h, shared = list(g_roots), list(h_roots), []
    while len(shared) < na and g and h:
        pairs = sorted((abs(a - b), i, k) for i, a in enumerate(g) for k, b in enumerate(h))
        for _, i, k in pairs:
            a, b = g[i], h[k]
            cplx = abs(a.imag) > COMPLEX_TOL * max(abs(a), 1.0)
            if len(shared) + 1 + cplx > na:
                continue
            both = cplx == (abs(b.imag) > COMPLEX_TOL * max(abs(b), 1.0))
            root = (a + b) / 2 if both else a
            for pool, idx in sorted(((g, i), (h, k)), key=lambda t: -t[1]):
                pool.pop(idx)
            shared.append(root if cplx else complex(root.real))
            if cplx:
                _take_closest(g, np.conj(a))
                _take_closest(h, np.conj(b))
                shared.append(np.conj(root))
            break
        else:
            best = g.pop(int(np.argmin([abs(r.imag) for r in g])))
            shared.append(complex(best.real))
    return shared, g, h


def poly_start(
    records, orders: PolyOrders
) -> tuple[np.ndarray, list, np.ndarray, np.ndarray, list]:
    """General-model start ``A, B_j, C, D, F_j`` when ``na > 0`` and ``nf`` or ``nd`` > 0.

    SRIV estimates each ``B_j / (A F_j)`` (denominator order ``na + nf_j``), a Hannan-Rissanen
    ARMA fit of the output minus the simulated inputs estimates ``C / (A D)`` (AR order
    ``na + nd``), and ``A`` gets the ``na`` roots the noise denominator shares with the first
    input's denominator (:func:`split_common`).

    Parameters
    ----------
    records : list of (ndarray, ndarray)
        ``(u_rows, y)`` per record.
    orders : PolyOrders
        Orders of the general model.

    Returns
    -------
    A, B, C, D, F
        ``B`` and ``F`` lists over the inputs; ``C``, ``D``, ``F_j`` stabilised.
    """
    na, nu = orders.na, orders.n_inputs
    joint = PolyOrders(0, orders.nb, 0, 0, tuple(na + n for n in orders.nf), orders.nk)
    bs, fgs = transfer_start(records, joint, instrumental=True)
    v = _residuals(records, np.ones(1), bs, fgs, orders)
    dh, c = arma(v, na + orders.nd, orders.nc)
    first = next((j for j in range(nu) if orders.nb[j]), None)
    g0 = np.roots(fgs[first]) if first is not None else np.zeros(0)
    shared, rest_g, rest_h = split_common(g0, np.roots(dh), na)
    shared += [0j] * (na - len(shared))  # too few pairs (no input): the rest of A starts at 0
    fs = []
    for j in range(nu):
        rest = rest_g if j == first else list(np.roots(fgs[j]))
        if j != first:
            for r in shared:
                _take_closest(rest, r)
        fs.append(stabilize_poly(_poly_from_roots(rest[: orders.nf[j]]))[0])
    a = _poly_from_roots(shared)
    d = stabilize_poly(_poly_from_roots(rest_h[: orders.nd]))[0]
    return a, bs, c, d, fs


def _residuals(records, a, bs, fs, orders: PolyOrders) -> list[np.ndarray]:
    out = []
    for u, y in records:
        v = lfilter(a, [1.0], y)
        for j in range(orders.n_inputs):
            v -= simulate_input(bs[j], fs[j], orders.nk[j], u[j])
        out.append(v)
    return out


def initial_polys(
    structure: str, orders: PolyOrders, records, method: str
) -> tuple[PolyBlock, str]:
    """Starting polynomials for :func:`sysdiag.identify.pem.estimator.fit_pem`.

    Parameters
    ----------
    structure : {"armax", "oe", "bj", "poly"}
        Model structure.
    orders : PolyOrders
        Orders of the block.
    records : list of (ndarray, ndarray)
        ``(u_rows (nu, N), y (N,))`` per record.
    method : {"auto", "smb", "iv", "arx"}
        Requested initialiser. ``"auto"``: Hannan-Rissanen when ``na > 0`` (ARMAX),
        Steiglitz-McBride otherwise (plain for OE, SRIV when a noise model is estimated).
        A general model with ``na > 0`` and ``nf`` or ``nd`` uses ``"sriv_split"`` unless
        ``"arx"`` is asked for.

    Returns
    -------
    PolyBlock
        Start point (``C``, ``D``, ``F`` stabilised; unused polynomials ``[1]``).
    str
        The initialiser actually used: ``"hannan_rissanen"``, ``"smb"``, ``"sriv"``,
        ``"sriv_split"``, ``"iv"`` or ``"arx"``.
    """
    nu = orders.n_inputs
    unit, c0, d0 = [_unit(n) for n in orders.nf], _unit(orders.nc), _unit(orders.nd)
    if method == "arx":
        n_den = orders.na if orders.na else max(orders.nf, default=0)
        a, bs = arx(records, n_den, orders.nb, orders.nk)
        if orders.na:
            return PolyBlock(a, bs, c0, d0, unit, orders.nk), "arx"
        fs = [stabilize_poly(np.concatenate([[1.0], a[1 : n + 1]]))[0] for n in orders.nf]
        return PolyBlock(np.ones(1), bs, c0, d0, fs, orders.nk), "arx"
    if orders.na and (orders.nd or any(orders.nf)):
        a, bs, c, d, fs = poly_start(records, orders)
        return PolyBlock(a, bs, c, d, fs, orders.nk), "sriv_split"
    if orders.na:
        if method == "auto" or structure == "poly":
            a, bs, c = hannan_rissanen(records, orders)
            return PolyBlock(a, bs, c, d0, unit, orders.nk), "hannan_rissanen"
        if method == "iv":
            a, bs = iv_armax(records, orders)
            used = "iv"
        else:
            bs, a = steiglitz_mcbride(
                records, range(nu), orders.nb, orders.na, orders.nk, instrumental=True
            )
            used = "sriv"
        v = _residuals(records, a, bs, [np.ones(1)] * nu, orders)
        c = arma(v, 0, orders.nc)[1]
        return PolyBlock(a, bs, c, d0, unit, orders.nk), used
    instrumental = method == "iv" or orders.has_noise_filter
    bs, fs = transfer_start(records, orders, instrumental)
    used = "iv" if method == "iv" else ("sriv" if instrumental else "smb")
    d, c = d0, c0
    if orders.has_noise_filter:
        v = _residuals(records, np.ones(1), bs, fs, orders)
        d, c = arma(v, orders.nd, orders.nc)
    return PolyBlock(np.ones(1), bs, c, d, fs, orders.nk), used


#: Structures (and orders) where ``starts: auto`` tries every start: a transfer denominator
#: (``nf``) of at least this order, where the Steiglitz-McBride start can end in a local minimum
#: of the output-error loss (lightly damped modes of high-order OE and BJ models).
MULTI_START_MIN_ORDER = 3
#: Initialisers tried, in this order, by ``starts: all`` (duplicates of the default dropped).
ALTERNATIVE_STARTS = ("smb", "iv", "arx", "subspace")


def wants_multi_start(orders: PolyOrders, starts: str) -> bool:
    """Whether `starts` (``identify.starts``) asks for several starts at these orders.

    Parameters
    ----------
    orders : PolyOrders
        Orders of the block.
    starts : {"auto", "single", "all"}
        ``auto``: several starts when some ``nf_j >= MULTI_START_MIN_ORDER``.

    Returns
    -------
    bool
    """
    if starts == "single":
        return False
    if starts == "all":
        return True
    return max(orders.nf, default=0) >= MULTI_START_MIN_ORDER


def subspace_start(structure: str, orders: PolyOrders, records) -> PolyBlock:
    """Start from a MOESP model of the transfer order: its common denominator and numerators.

    The state dimension is ``na`` (ARMAX) or the common ``nf``; the transfer
    ``C (zI - A)^-1 B_j + D_j`` is written as ``N_j(q^-1) / F(q^-1)`` and ``B_j`` keeps the
    coefficients of ``q^-nk_j .. q^-(nk_j + nb_j - 1)`` of ``N_j``. Noise polynomials come from
    an ARMA fit of the residual, as for the other starts.

    Parameters
    ----------
    structure : {"armax", "oe", "bj", "poly"}
        Model structure.
    orders : PolyOrders
        Orders of the block (one ``nf`` for all inputs with ``nb > 0``).
    records : list of (ndarray, ndarray)
        ``(u_rows, y)`` per record.

    Returns
    -------
    PolyBlock

    Raises
    ------
    ValueError
        Orders this start does not cover (different ``nf_j``, or ``na`` and ``nf`` together).
    """
    from scipy.signal import ss2tf

    from sysdiag.data import IOData
    from sysdiag.identify.config import IdentifyConfig
    from sysdiag.identify.subspace.estimators import fit_subspace

    nfs = {f for f, b in zip(orders.nf, orders.nb, strict=True) if b}
    if (orders.na and any(orders.nf)) or len(nfs) > 1 or (not orders.na and not nfs):
        raise ValueError("the subspace start needs one transfer denominator order")
    n = orders.na or nfs.pop()
    datas = [IOData(np.asarray(u).T, np.asarray(y)[:, None], 1.0) for u, y in records]
    cfg = IdentifyConfig(structure="moesp", order=n, bootstrap=0)
    ss = fit_subspace(datas, cfg).ss
    den = None
    bs = []
    for j in range(orders.n_inputs):
        num, den = ss2tf(ss.A, ss.B, ss.C, ss.D, input=j)
        num = np.concatenate([np.ravel(num), np.zeros(orders.nk[j] + orders.nb[j])])
        bs.append(num[orders.nk[j] : orders.nk[j] + orders.nb[j]].copy())
    den = stabilize_poly(np.asarray(den, dtype=float) / den[0])[0]
    unit, c0, d0 = [_unit(k) for k in orders.nf], _unit(orders.nc), _unit(orders.nd)
    if orders.na:
        a = den
        fs = unit
    else:
        a = np.ones(1)
        fs = [den.copy() if b else _unit(0) for b in orders.nb]
    c, d = c0, d0
    if orders.nc or orders.nd:
        v = _residuals(records, a, bs, fs, orders)
        d, c = arma(v, orders.nd, orders.nc)
    return PolyBlock(a, bs, c, d, fs, orders.nk)


def start_candidates(
    structure: str, orders: PolyOrders, records, method: str, starts: str
) -> list[tuple[PolyBlock, str]]:
    """The start points the search is run from: the requested one first, then the others.

    Parameters
    ----------
    structure : {"armax", "oe", "bj", "poly"}
        Model structure.
    orders : PolyOrders
        Orders of the block.
    records : list of (ndarray, ndarray)
        ``(u_rows, y)`` per record.
    method : {"auto", "smb", "iv", "arx"}
        ``identify.init``: the first start (:func:`initial_polys`).
    starts : {"auto", "single", "all"}
        ``identify.starts`` (:func:`wants_multi_start`). Several starts: the ARX, IV and
        Steiglitz-McBride starts of :func:`initial_polys` and :func:`subspace_start`, each
        once (a start that reproduces one already listed by name is dropped; one that fails to
        compute is left out).

    Returns
    -------
    list of (PolyBlock, str)
        Start points and the name of each initialiser.
    """
    first = initial_polys(structure, orders, records, method)
    out = [first]
    if not wants_multi_start(orders, starts):
        return out
    for alt in ALTERNATIVE_STARTS:
        try:
            if alt == "subspace":
                cand = (subspace_start(structure, orders, records), "subspace")
            else:
                cand = initial_polys(structure, orders, records, alt)
        except (SysdiagError, ValueError, np.linalg.LinAlgError):
            continue  # a start that cannot be computed is one fewer start, not a failed fit
        if cand[1] in {name for _, name in out}:
            continue
        theta = cand[0].parameter_vector()
        if np.all(np.isfinite(theta)):
            out.append(cand)
    return out
