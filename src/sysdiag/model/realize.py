"""State-space realisation of any model in innovations form, without python-control or Slycot.

A polynomial model (see :mod:`sysdiag.model.types`) is, output by output::

    y_i = sum_j B_ij q^-nk_ij / (A_i F_ij) u_j + C_i / (A_i D_i) e_i

Each output's terms are grouped by their denominator (``A_i F_ij`` for an input, ``A_i D_i`` for
the noise; equal polynomials share one group, so an ARX or ARMAX row is a single group with
denominator ``A_i``). Each group is one observer-canonical block driven by the inputs of its
terms: for ``y = sum_k N_k(q^-1) / L(q^-1) w_k`` with ``L = 1 + l_1 q^-1 + ... + l_n q^-n``
and every ``N_k`` padded to ``n + 1`` coefficients (``n`` is the longest of them less one)::

    A = [-l | I_(n-1) over 0],   B[:, k] = N_k[1:] - l N_k[0],   C = e_1^T,   D[k] = N_k[0]

The blocks are stacked block-diagonally. The result is the innovations form
``x+ = A x + B u + K e``, ``y = C x + D u + e`` (the noise column of a block is its ``K``
column; the noise feedthrough is 1 because ``C_i``, ``A_i`` and ``D_i`` are monic). It
reproduces every ``G_ij`` and ``H_i`` exactly; it is not minimal when two outputs share a mode
(each row has its own states) or when ``A_i`` enters several groups (OE/BJ-like rows with a
non-trivial ``A``). A state-space model is already in this form (``K = 0`` when it has none).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from sysdiag.model.types import Model, PolyBlock, StateSpaceBlock


def observer_block(den: np.ndarray, nums: list[np.ndarray]):
    """Observer-canonical realisation of ``sum_k nums[k] / den`` driven by one input per term.

    Parameters
    ----------
    den : ndarray
        Monic denominator in ascending powers of ``q^-1`` (``den[0] == 1``).
    nums : list of ndarray
        Numerators in ascending powers of ``q^-1``, one per input; they may be longer than
        `den` (the missing denominator coefficients are zero: poles at the origin).

    Returns
    -------
    tuple of ndarray
        ``(a, b, c, d)`` with shapes ``(n, n)``, ``(n, m)``, ``(1, n)``, ``(1, m)``; ``n = 0``
        for a static gain.
    """
    n = max([len(den), *(len(v) for v in nums)]) - 1
    den = np.pad(np.asarray(den, dtype=float), (0, n + 1 - len(den)))
    padded = np.array([np.pad(np.asarray(v, dtype=float), (0, n + 1 - len(v))) for v in nums])
    padded = padded.reshape(len(nums), n + 1)
    d = padded[:, 0][None, :]
    if n == 0:
        return np.zeros((0, 0)), np.zeros((0, len(nums))), np.zeros((1, 0)), d
    a = np.zeros((n, n))
    a[:, 0] = -den[1:]
    a[:-1, 1:] = np.eye(n - 1)
    b = (padded[:, 1:] - np.outer(padded[:, 0], den[1:])).T
    c = np.zeros((1, n))
    c[0, 0] = 1.0
    return a, b, c, d


def _row_terms(block: PolyBlock) -> list[tuple[np.ndarray, list[tuple[int, np.ndarray]]]]:
    """The block's terms grouped by denominator: ``[(den, [(column, num), ...]), ...]``.

    Column ``j < nu`` is input ``j``; column ``nu`` is the output's innovation. A term with a
    zero numerator is left out (it adds states but no response).
    """
    nu = len(block.B)
    terms = [
        (np.polymul(block.A, block.F[j]), j, np.concatenate([np.zeros(block.nk[j]), block.B[j]]))
        for j in range(nu)
    ]
    terms.append((np.polymul(block.A, block.D), nu, block.C))
    groups: list[tuple[np.ndarray, list[tuple[int, np.ndarray]]]] = []
    for den, col, num in terms:
        if not np.any(num):
            continue
        for gden, members in groups:
            if gden.shape == den.shape and np.array_equal(gden, den):
                members.append((col, num))
                break
        else:
            groups.append((den, [(col, num)]))
    return groups


def realize_poly(blocks: list[PolyBlock]) -> StateSpaceBlock:
    """Innovations-form state space of polynomial blocks (one per output), see the module notes.

    Parameters
    ----------
    blocks : list of PolyBlock
        One block per output, all with the same number of inputs.

    Returns
    -------
    StateSpaceBlock
        ``A, B, C, D, K`` with ``G(z) = C (zI - A)^-1 B + D`` equal to ``B_ij q^-nk_ij /
        (A_i F_ij)`` and ``H(z) = C (zI - A)^-1 K + I`` equal to ``diag(C_i / (A_i D_i))``.
    """
    ny, nu = len(blocks), len(blocks[0].B)
    parts = []  # (output, columns, (a, b, c, d))
    for i, block in enumerate(blocks):
        for den, members in _row_terms(block):
            cols = [col for col, _ in members]
            parts.append((i, cols, observer_block(den, [num for _, num in members])))
    n = sum(p[2][0].shape[0] for p in parts)
    a, b, c = np.zeros((n, n)), np.zeros((n, nu)), np.zeros((ny, n))
    d, k = np.zeros((ny, nu)), np.zeros((n, ny))
    pos = 0
    for i, cols, (ab, bb, cb, db) in parts:
        s = slice(pos, pos + ab.shape[0])
        a[s, s], c[i, s] = ab, cb[0]
        for m, col in enumerate(cols):
            if col < nu:
                b[s, col], d[i, col] = bb[:, m], db[0, m]
            else:  # the innovation: its feedthrough is C_i[0] = 1, the implicit identity
                k[s, i] = bb[:, m]
        pos += ab.shape[0]
    return StateSpaceBlock(a, b, c, d, k)


def realize(model: Model) -> StateSpaceBlock:
    """The model as an innovations-form state space ``(A, B, C, D, K)``.

    Parameters
    ----------
    model : Model
        Polynomial or state-space model.

    Returns
    -------
    StateSpaceBlock
        :func:`realize_poly` of a polynomial model; a state-space model's own matrices (``K``
        zeros when it has none).
    """
    if model.poly is not None:
        return realize_poly(model.poly)
    ss = model.ss
    k = np.zeros((ss.A.shape[0], ss.C.shape[0])) if ss.K is None else ss.K
    return StateSpaceBlock(ss.A, ss.B, ss.C, ss.D, k)


def noise_transfer(model: Model) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """The noise model ``H`` (innovation ``e_j`` to output ``i``) as a grid of (num, den).

    Parameters
    ----------
    model : Model
        Polynomial or state-space model.

    Returns
    -------
    list of list of (ndarray, ndarray)
        ``[ny][ny]`` pairs in descending powers of ``z``, num and den of the same length:
        ``C_i / (A_i D_i)`` on the diagonal of a polynomial model (``0 / 1`` off it); for a
        state-space model ``C (zI - A)^-1 K + I`` column by column.
    """
    ny = model.n_outputs
    if model.poly is not None:
        grid = [[(np.zeros(1), np.ones(1)) for _ in range(ny)] for _ in range(ny)]
        for i, b in enumerate(model.poly):
            num, den = b.C, np.polymul(b.A, b.D)
            n = max(len(num), len(den))
            grid[i][i] = (np.pad(num, (0, n - len(num))), np.pad(den, (0, n - len(den))))
        return grid
    ss = realize(model)
    grid = [[None] * ny for _ in range(ny)]
    for j in range(ny):
        if ss.A.shape[0] == 0:
            num, den = np.eye(ny)[:, j : j + 1], np.ones(1)
        else:
            num, den = signal.ss2tf(ss.A, ss.K, ss.C, np.eye(ny), input=j)
        for i in range(ny):
            grid[i][j] = (np.atleast_1d(num[i]), np.atleast_1d(den))
    return grid
