"""Discrete state-space helpers: realisations, block simulation, MIMO assembly, input delays.

Every system here is ``x[k+1] = a x[k] + b u[k]``, ``y[k] = c x[k] + d u[k]`` with plain numpy
matrices; the plants, the subspace estimators and the model simulation share them.
"""

from __future__ import annotations

import math

import lazy_loader

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

#: Relative level to which the slowest free response decays inside the initial-state window.
X0_DECAY = 1e-8
#: Largest initial-state window in samples, and the least samples per unknown in it.
X0_WINDOW_MAX = 10_000
X0_MIN_FACTOR = 10


def companion_realization(num: np.ndarray, den: np.ndarray):
    """Controllable canonical realisation of a proper SISO ``num/den`` (descending powers).

    Parameters
    ----------
    num, den : ndarray
        Coefficients in descending powers, ``len(num) <= len(den)``, ``den[0] != 0``.

    Returns
    -------
    tuple of ndarray
        ``(a, b, c, d)``; a static gain (or a zero numerator) has no state.
    """
    num, den = num / den[0], den / den[0]
    n = den.size - 1
    num = np.concatenate([np.zeros(n + 1 - num.size), num])
    d = num[0]
    if n == 0 or not np.any(num):
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[d]])
    a = np.eye(n, k=-1)
    a[0, :] = -den[1:]
    b = np.zeros((n, 1))
    b[0, 0] = 1.0
    return a, b, (num[1:] - d * den[1:])[None, :], np.array([[d]])


def simulate_discrete_ss(a, b, c, d, u: np.ndarray, x0=None, block: int = 64, state_at=None):
    """Response of ``x[k+1] = a x + b u[k]``, ``y[k] = c x[k] + d u[k]`` from state `x0`.

    The record is cut in blocks of `block` samples: block start states follow a short
    recursion with ``a^block`` and the outputs inside all blocks are computed at once from
    Markov parameters, which is exact and vectorised.

    Parameters
    ----------
    a, b, c, d : ndarray
        Discrete state-space matrices.
    u : ndarray, shape (N, nu)
        Input.
    x0 : ndarray, shape (n,), optional
        Initial state (zeros by default).
    block : int, optional
        Block length.
    state_at : int, optional
        Sample index ``0 <= state_at <= N`` whose state is returned (default N).

    Returns
    -------
    y : ndarray, shape (N, ny)
        Output.
    x : ndarray, shape (n,)
        State at sample `state_at` (by default at N, after the last input).
    """
    n_samp, nu = u.shape
    n, ny = a.shape[0], c.shape[0]
    x0 = np.zeros(n) if x0 is None else np.asarray(x0, float)
    state_at = n_samp if state_at is None else int(state_at)
    if not 0 <= state_at <= n_samp:
        raise ValueError(f"state_at = {state_at} outside [0, {n_samp}]")
    if n == 0 or n_samp == 0:
        return u @ d.T, x0.copy()
    L = max(1, min(block, n_samp))
    nb = -(-n_samp // L)
    up = np.zeros((nb * L, nu))
    up[:n_samp] = u
    obs, ctrl, markov = np.empty((L, ny, n)), np.empty((L, n, nu)), np.empty((L, ny, nu))
    ca, ab = c.copy(), b.copy()
    markov[0] = d
    for i in range(L):
        obs[i], ctrl[L - 1 - i] = ca, ab  # obs[i] = c a^i, ctrl[j] = a^(L-1-j) b
        if i + 1 < L:
            markov[i + 1] = ca @ b
        ca, ab = ca @ a, a @ ab
    a_l = np.linalg.matrix_power(a, L)
    ub = up.reshape(nb, L * nu)
    w = ub @ ctrl.transpose(1, 0, 2).reshape(n, L * nu).T
    xs = np.empty((nb + 1, n))
    xs[0] = x0
    for k in range(nb):
        xs[k + 1] = a_l @ xs[k] + w[k]
    toep = np.zeros((L, ny, L, nu))
    for i in range(L):
        toep[i, :, : i + 1, :] = markov[i::-1].transpose(1, 0, 2)
    y = np.einsum("ipn,bn->bip", obs, xs[:nb]).reshape(nb, L * ny)
    y += ub @ toep.reshape(L * ny, L * nu).T
    k_last = state_at // L
    x = xs[k_last]
    for k in range(k_last * L, state_at):
        x = a @ x + b @ u[k]
    return y.reshape(nb * L, ny)[:n_samp], x


def assemble_tf_grid(elements) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Block-diagonal MIMO state space from a ``[ny][nu]`` grid of SISO ``(num, den)``.

    Parameters
    ----------
    elements : list of list of (ndarray, ndarray)
        ``elements[i][j]`` is input ``j`` to output ``i`` in descending powers.

    Returns
    -------
    tuple of ndarray
        ``(a, b, c, d)``, one companion block per element.
    """
    ny, nu = len(elements), len(elements[0])
    parts = [
        (i, j, companion_realization(*el))
        for i, row in enumerate(elements)
        for j, el in enumerate(row)
    ]
    n = sum(p[2][0].shape[0] for p in parts)
    a, b, c, d = np.zeros((n, n)), np.zeros((n, nu)), np.zeros((ny, n)), np.zeros((ny, nu))
    pos = 0
    for i, j, (ae, be, ce, de) in parts:
        s = slice(pos, pos + ae.shape[0])
        a[s, s], b[s, j], c[i, s], d[i, j] = ae, be[:, 0], ce[0], de[0, 0]
        pos += ae.shape[0]
    return a, b, c, d


def add_input_delay(a, b, c, d, nd: int):
    """Append a shift register of ``nd`` samples on every input of a discrete ``(a, b, c, d)``.

    Parameters
    ----------
    a, b, c, d : ndarray
        Discrete state-space matrices.
    nd : int
        Delay in samples (0 returns the matrices unchanged).

    Returns
    -------
    tuple of ndarray
        The delayed system (no direct feedthrough when ``nd > 0``).
    """
    n, nu = b.shape
    if nd == 0:
        return a, b, c, d
    na = n + nd * nu
    aa, ba, ca = np.zeros((na, na)), np.zeros((na, nu)), np.zeros((c.shape[0], na))
    aa[:n, :n], aa[:n, na - nu :] = a, b
    aa[n + nu :, n : na - nu] = np.eye((nd - 1) * nu)
    ba[n : n + nu] = np.eye(nu)
    ca[:, :n], ca[:, na - nu :] = c, d
    return aa, ba, ca, np.zeros_like(d)


def fit_initial_state(a: np.ndarray, c: np.ndarray, target: np.ndarray):
    """The initial state whose free response ``c a^t x0`` best fits `target` on its start.

    The window is the first samples until the slowest mode of ``a`` has decayed by
    ``X0_DECAY``, at least ``X0_MIN_FACTOR`` samples per state, at most ``X0_WINDOW_MAX``
    (the whole window when ``a`` is not strictly stable).

    Parameters
    ----------
    a : ndarray, shape (n, n)
        State matrix of the free response.
    c : ndarray, shape (ny, n)
        Output matrix.
    target : ndarray, shape (N, ny)
        What the free response should match.

    Returns
    -------
    tuple of ndarray, or None
        ``x0`` (shape (n,)) and the window's free-response basis (shape (nw * ny, n), rows
        ``c a^t`` sample by sample), or None without a state, without samples, or with a
        non-finite target in the window.
    """
    n, ny = a.shape[0], c.shape[0]
    nw = min(target.shape[0], X0_WINDOW_MAX)
    rho = float(np.max(np.abs(np.linalg.eigvals(a)))) if n else 0.0
    if 0 < rho < 1:
        nw = min(nw, max(X0_MIN_FACTOR * n, math.ceil(math.log(X0_DECAY) / math.log(rho))))
    if n == 0 or nw == 0 or not np.all(np.isfinite(target[:nw])):
        return None
    basis = np.empty((nw, ny, n))
    ca = c.copy()
    for t in range(nw):
        basis[t] = ca
        ca = ca @ a
    basis = basis.reshape(nw * ny, n)
    return np.linalg.lstsq(basis, target[:nw].ravel(), rcond=None)[0], basis


def state_space_response(a, b, c, d, z: np.ndarray) -> np.ndarray:
    """``C (z I - A)^-1 B + D`` at every ``z``, shape ``(n, ny, nu)``."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    nx = a.shape[0]
    d = np.asarray(d, dtype=float)
    if nx == 0:
        return np.broadcast_to(d.astype(complex), (z.shape[0], *d.shape)).copy()
    m = z[:, None, None] * np.eye(nx) - a
    x = np.linalg.solve(m, np.broadcast_to(np.asarray(b, dtype=complex), (z.shape[0], *b.shape)))
    return np.asarray(c, dtype=float) @ x + d
