"""From the R factor to ``(A, B, C, D, K)``: SVD, order, state sequences, least squares.

Notation: with ``H^T = Q R`` (see :mod:`sysdiag.identify.subspace.hankel`) every block row of
``H`` is ``L_i Q^T`` with ``L = R^T``. Any signal that is a linear combination of block rows is
therefore held by its coordinates (a row of length ``2s(m+l)``) in the orthonormal basis ``Q``;
inner products of signals are inner products of coordinates. All projections, state sequences
and least-squares problems below work on these coordinates, so their cost does not depend on the
number of samples.

* Order and observability matrix: SVD of ``L_32`` (the coordinates of ``Y_f`` on the part of
  ``[U_p; Y_p]`` orthogonal to ``U_f``), the matrix SLICOT IB01ND uses for both MOESP and N4SID.
  It equals the oblique projection of ``Y_f`` along ``U_f`` on ``W_p = [U_p; Y_p]``, weighted on
  the right by the projector orthogonal to ``U_f`` (Van Overschee and De Moor's unifying
  theorem: ``W1 = I``, ``W2 = Pi_Uf_perp``). ``Gamma_s = U_1 S_1^(1/2)``.
* States (Kalman-filter sequences): ``X_s = Gamma_s^+ O_s`` and
  ``X_(s+1) = Gamma_(s-1)^+ O_(s-1)`` from the oblique projections ``O_s = Y_f /_(U_f) W_p``
  and ``O_(s-1) = Y_f^- /_(U_f^-) W_p^+`` (one block row moved from the future to the past).
* MOESP: ``A, C`` from the shift invariance of ``Gamma_s`` (least squares), ``B, D`` from
  ``U_2^T L_31 = U_2^T T(B, D) L_11`` with ``T`` the block-Toeplitz matrix of Markov parameters
  (Verhaegen's approach; linear least squares in ``B, D``).
* N4SID: the robust combined algorithm of Van Overschee and De Moor (1996, sec. 4.3.3, fig.
  4.8), SLICOT IB01BD's ``METH = 'C'``. ``A, C`` as for MOESP (the algorithm's least-squares
  step for ``A, C`` on the orthogonal-projection states, with a free ``K U_f`` term, gives the
  shift-invariance solution), then ``Gamma`` is rebuilt from ``A, C`` and ``B, D`` solve,
  linearly, ``[Gamma_(s-1)^+ Z_(s+1); y_s] = [A; C] Gamma_s^+ Z_s + K(B, D) U_f + rho`` with
  the orthogonal projections ``Z_s = Y_f / [U_f; W_p]``, ``Z_(s+1) = Y_f^- / [U_f; W_p^+]``.
  The regression ``[X_(s+1); y_s] = [A B; C D] [X_s; u_s]`` on the two oblique-projection state
  sequences (their algorithm 1, used here before) is biased for coloured inputs, the two
  sequences coming from Kalman filters with different initial states: on real records it gave
  poles far outside the unit circle where the data are stable.
* ``Q, S, R`` are the sample covariances of the residuals ``w, v`` of the state equations
  (MOESP: on the oblique-projection states; N4SID: ``rho``) and ``K`` the steady-state Kalman
  gain from the filter Riccati equation.
* Poles outside the unit circle can be reflected inside (:func:`reflect_unstable`), ``B, D``
  then being refitted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg

#: Relative cut-off of singular values in the least-squares problems (rank decisions).
RANK_RTOL = 1e-10
#: Singular values below ``ZERO_SV_RTOL * sv[0]`` count as zero in the order selection.
ZERO_SV_RTOL = 1e-13
#: Tolerance on negative eigenvalues of the residual covariance (relative to its largest).
COV_PSD_RTOL = 1e-10
#: ``R`` counts as singular (noise-free data) below this fraction of the output power.
NOISE_FLOOR_RTOL = 1e-12


@dataclass
class Blocks:
    """Coordinates (rows of ``L = R^T``) of the block rows ``U_f, U_p, Y_p, Y_f``."""

    uf: np.ndarray
    up: np.ndarray
    yp: np.ndarray
    yf: np.ndarray
    s: int
    m: int
    l: int  # noqa: E741 - SLICOT's name for the number of outputs

    @classmethod
    def from_r(cls, r: np.ndarray, s: int, m: int, l: int) -> Blocks:  # noqa: E741
        """Split ``R^T`` by ``m s, m s, l s, l s`` rows."""
        low = r.T
        ms, ls = m * s, l * s
        return cls(
            low[:ms], low[ms : 2 * ms], low[2 * ms : 2 * ms + ls], low[2 * ms + ls :], s, m, l
        )


def lstsq_right(y: np.ndarray, x: np.ndarray, rtol: float = RANK_RTOL) -> np.ndarray:
    """Minimum-norm ``theta`` minimising ``||y - theta x||_F``.

    Parameters
    ----------
    y : ndarray, shape (p, k)
        Rows to explain.
    x : ndarray, shape (q, k)
        Regressor rows.
    rtol : float, optional
        Singular values of `x` below ``rtol`` times the largest count as zero.

    Returns
    -------
    ndarray, shape (p, q)
    """
    if x.shape[0] == 0:
        return np.zeros((y.shape[0], 0))
    return linalg.lstsq(x.T, y.T, cond=rtol, check_finite=False)[0].T


def projection_svd(b: Blocks) -> tuple[np.ndarray, np.ndarray]:
    """SVD of the weighted projection ``L_32`` (SLICOT IB01ND's matrix).

    Parameters
    ----------
    b : Blocks
        The split R factor.

    Returns
    -------
    u : ndarray, shape (l s, l s)
        Left singular vectors (``Gamma_s = u[:, :n] sv[:n]^(1/2)``, ``u[:, n:]`` its complement).
    sv : ndarray, shape (l s,)
        Singular values, decreasing (SLICOT's ``SV``).
    """
    ms, ls = b.m * b.s, b.l * b.s
    u, sv, _ = linalg.svd(b.yf[:, ms : 2 * ms + ls], full_matrices=True, check_finite=False)
    return u, sv


def largest_log_gap(sv: np.ndarray, n_max: int) -> int:
    """Order ``n`` in ``1..n_max`` maximising ``log(sv[n-1] / sv[n])`` (SLICOT IB01OD, TOL < 0).

    Singular values below ``ZERO_SV_RTOL * sv[0]`` are treated as zero: a gap to a zero value
    is infinite, so noise-free data give the numerical rank.

    Parameters
    ----------
    sv : ndarray
        Singular values, decreasing, ``sv[0] > 0``.
    n_max : int
        Largest admissible order (``ny (s - 1)``).

    Returns
    -------
    int
    """
    sv = np.asarray(sv, dtype=float)
    floor = ZERO_SV_RTOL * sv[0]
    n_max = min(n_max, len(sv) - 1)
    gaps = np.empty(n_max)
    for i in range(1, n_max + 1):
        if sv[i] <= floor:
            gaps[i - 1] = np.inf if sv[i - 1] > floor else -np.inf
        else:
            gaps[i - 1] = np.log(sv[i - 1] / sv[i])
    return int(np.argmax(gaps)) + 1


def oblique(yf: np.ndarray, uf: np.ndarray, wp: np.ndarray) -> np.ndarray:
    """Oblique projection of the rows of `yf` along the row space of `uf` on that of `wp`.

    Parameters
    ----------
    yf, uf, wp : ndarray
        Signal coordinates (rows) in the basis ``Q``.

    Returns
    -------
    ndarray, shape like `yf`
        ``theta_w wp`` where ``yf ~ theta_u uf + theta_w wp`` in least squares.
    """
    theta = lstsq_right(yf, np.vstack([uf, wp]))
    return theta[:, uf.shape[0] :] @ wp


def state_sequences(b: Blocks, gamma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """State sequences ``X_s = Gamma_s^+ O_s`` and ``X_(s+1) = Gamma_(s-1)^+ O_(s-1)``.

    Parameters
    ----------
    b : Blocks
        The split R factor.
    gamma : ndarray, shape (l s, n)
        Extended observability matrix.

    Returns
    -------
    xs, xs1 : ndarray, shape (n, 2s(m+l))
        Coordinates of the two state sequences in the basis ``Q``.
    """
    m, l = b.m, b.l  # noqa: E741
    o_s = oblique(b.yf, b.uf, np.vstack([b.up, b.yp]))
    wp_plus = np.vstack([b.up, b.uf[:m], b.yp, b.yf[:l]])
    o_s1 = oblique(b.yf[l:], b.uf[m:], wp_plus)
    xs = linalg.pinv(gamma, rtol=RANK_RTOL) @ o_s
    xs1 = linalg.pinv(gamma[:-l], rtol=RANK_RTOL) @ o_s1
    return xs, xs1


def ac_from_gamma(gamma: np.ndarray, l: int) -> tuple[np.ndarray, np.ndarray]:  # noqa: E741
    """``A, C`` from the shift invariance of the extended observability matrix.

    Parameters
    ----------
    gamma : ndarray, shape (l s, n)
        Extended observability matrix.
    l : int
        Number of outputs.

    Returns
    -------
    A : ndarray, shape (n, n)
        Least-squares solution of ``Gamma[:-l] A = Gamma[l:]``.
    C : ndarray, shape (l, n)
        First block row of ``Gamma``.
    """
    a = linalg.lstsq(gamma[:-l], gamma[l:], cond=RANK_RTOL, check_finite=False)[0]
    return a, gamma[:l].copy()


def _toeplitz(markov: np.ndarray) -> np.ndarray:
    """Block lower-triangular Toeplitz matrix from ``markov[k]`` (``s`` blocks ``l x m``)."""
    s, l, m = markov.shape  # noqa: E741
    r, c = np.indices((s, s))
    lag = r - c
    t = np.where((lag >= 0)[:, :, None, None], markov[np.clip(lag, 0, None)], 0.0)
    return t.transpose(0, 2, 1, 3).reshape(s * l, s * m)


def bd_moesp(b: Blocks, u2: np.ndarray, a: np.ndarray, c: np.ndarray):
    """``B, D`` minimising ``||U_2^T (L_31 - T(B, D) L_11)||_F`` given ``A, C``.

    Parameters
    ----------
    b : Blocks
        The split R factor.
    u2 : ndarray, shape (l s, l s - n)
        Orthogonal complement of ``Gamma_s`` (the trailing left singular vectors).
    a, c : ndarray
        ``A`` and ``C``.

    Returns
    -------
    B : ndarray, shape (n, m)
    D : ndarray, shape (l, m)
    """
    s, m, l, n = b.s, b.m, b.l, a.shape[0]  # noqa: E741
    ms = m * s
    target = (u2.T @ b.yf[:, :ms]).ravel()
    l11 = b.uf[:, :ms]
    obs = np.empty((s - 1, l, n))  # C A^(k-1), k = 1 .. s-1
    ca = c.copy()
    for k in range(s - 1):
        obs[k] = ca
        ca = ca @ a
    columns = []
    for p in range(l * m + n * m):
        markov = np.zeros((s, l, m))
        if p < l * m:
            markov[0].flat[p] = 1.0
        else:
            i, j = divmod(p - l * m, m)
            markov[1:, :, j] = obs[:, :, i]
        columns.append((u2.T @ _toeplitz(markov) @ l11).ravel())
    theta = linalg.lstsq(np.column_stack(columns), target, cond=RANK_RTOL, check_finite=False)[0]
    return theta[l * m :].reshape(n, m), theta[: l * m].reshape(l, m)


def extended_observability(a: np.ndarray, c: np.ndarray, s: int) -> np.ndarray:
    """``Gamma_s = [C; C A; ...; C A^(s-1)]``.

    Parameters
    ----------
    a, c : ndarray
        ``A`` (``n x n``) and ``C`` (``l x n``).
    s : int
        Block rows.

    Returns
    -------
    ndarray, shape (l s, n)
    """
    rows = [c]
    for _ in range(s - 1):
        rows.append(rows[-1] @ a)
    return np.vstack(rows)


def bd_n4sid(b: Blocks, a: np.ndarray, c: np.ndarray):
    """``B, D`` of the robust N4SID given ``A, C``, and the state-equation residuals.

    Minimises ``||T - K(B, D) U_f||_F`` with ``T = [Gamma_(s-1)^+ Z_(s+1) - A Gamma_s^+ Z_s;
    y_s - C Gamma_s^+ Z_s]`` and (Van Overschee and De Moor 1996, sec. 4.3.3)
    ``K = [[B, Gamma_(s-1)^+ H_(s-1)] - A Gamma_s^+ H_s; [D, 0] - C Gamma_s^+ H_s]``, where
    ``H_s`` is the block-Toeplitz matrix of the Markov parameters ``D, C B, C A B, ...`` and
    ``Gamma`` is rebuilt from ``A, C``. ``K`` is linear in ``(B, D)``.

    Parameters
    ----------
    b : Blocks
        The split R factor.
    a, c : ndarray
        ``A`` and ``C``.

    Returns
    -------
    B : ndarray, shape (n, m)
    D : ndarray, shape (l, m)
    w, v : ndarray, shape (n, 2s(m+l)) and (l, 2s(m+l))
        Coordinates of the residuals ``rho`` of the state and output equations.
    """
    s, m, l, n = b.s, b.m, b.l, a.shape[0]  # noqa: E741
    z_s = _orthogonal(b.yf, np.vstack([b.uf, b.up, b.yp]))
    z_s1 = _orthogonal(b.yf[l:], np.vstack([b.uf, b.up, b.yp, b.yf[:l]]))
    gamma = extended_observability(a, c, s)
    g_pinv = linalg.pinv(gamma, rtol=RANK_RTOL)
    g1_pinv = linalg.pinv(gamma[:-l], rtol=RANK_RTOL)
    x_s = g_pinv @ z_s
    target = np.vstack([g1_pinv @ z_s1 - a @ x_s, b.yf[:l] - c @ x_s])
    obs = gamma.reshape(s, l, n)
    left = np.vstack([a @ g_pinv, c @ g_pinv])  # (n + l, l s)
    columns = []
    for p in range(l * m + n * m):  # the entries of D, then those of B (row-major)
        markov = np.zeros((s, l, m))
        direct = np.zeros((n + l, m))
        if p < l * m:
            markov[0].flat[p] = 1.0
            direct[n:].flat[p] = 1.0
        else:
            i, j = divmod(p - l * m, m)
            markov[1:, :, j] = obs[:-1, :, i]
            direct[i, j] = 1.0
        h = _toeplitz(markov)
        gain = -left @ h
        gain[:, :m] += direct
        gain[:n, m:] += g1_pinv @ h[: l * (s - 1), : m * (s - 1)]
        columns.append((gain @ b.uf).ravel())
    design = np.column_stack(columns)
    theta = linalg.lstsq(design, target.ravel(), cond=RANK_RTOL, check_finite=False)[0]
    rho = (target.ravel() - design @ theta).reshape(target.shape)
    return theta[l * m :].reshape(n, m), theta[: l * m].reshape(l, m), rho[:n], rho[n:]


def _orthogonal(y: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Orthogonal projection of the rows of `y` on the row space of `x` (coordinates)."""
    return lstsq_right(y, x) @ x


def reflect_unstable(a: np.ndarray) -> tuple[np.ndarray, list[complex]]:
    """``A`` with every eigenvalue ``|p| > 1`` replaced by ``1 / conj(p)``.

    Works on the real Schur form ``A = Z T Z'``: a diagonal block (1 x 1, or 2 x 2 for a
    complex pair) whose eigenvalues lie outside the unit circle is divided by ``|p|^2``, which
    moves ``p`` to ``p / |p|^2 = 1 / conj(p)`` and leaves the other eigenvalues as they are
    (no eigenvector matrix is inverted).

    Parameters
    ----------
    a : ndarray, shape (n, n)

    Returns
    -------
    A : ndarray, shape (n, n)
        The reflected matrix (a copy of `a` when no eigenvalue is outside).
    reflected : list of complex
        The eigenvalues that were reflected, as they were before.
    """
    t, z = linalg.schur(a, output="real")
    n = t.shape[0]
    reflected: list[complex] = []
    k = 0
    while k < n:
        size = 2 if k + 1 < n and t[k + 1, k] != 0.0 else 1
        block = t[k : k + size, k : k + size]
        eig = np.linalg.eigvals(block)
        mag2 = float(np.max(np.abs(eig)) ** 2)
        if mag2 > 1.0:
            reflected.extend(complex(e) for e in eig)
            t[k : k + size, k : k + size] = block / mag2
        k += size
    if not reflected:
        return a.copy(), []
    return z @ t @ z.T, reflected


def residual_covariances(b: Blocks, xs, xs1, a, bb, c, d, n_columns: int):
    """Sample covariances of the residuals of the state equations.

    Parameters
    ----------
    b : Blocks
        The split R factor.
    xs, xs1 : ndarray
        State sequences from :func:`state_sequences`.
    a, bb, c, d : ndarray
        ``A, B, C, D``.
    n_columns : int
        Number of Hankel columns (the divisor).

    Returns
    -------
    Q, S, R : ndarray
        ``w w' / N``, ``w v' / N``, ``v v' / N`` with ``w = X_(s+1) - A X_s - B u_s`` and
        ``v = y_s - C X_s - D u_s``.
    """
    w = xs1 - a @ xs - bb @ b.uf[: b.m]
    v = b.yf[: b.l] - c @ xs - d @ b.uf[: b.m]
    k = max(int(n_columns), 1)
    return w @ w.T / k, w @ v.T / k, v @ v.T / k


def kalman_gain(a, c, q, s, r, output_power: float = 0.0) -> tuple[np.ndarray, np.ndarray, str]:
    """Steady-state Kalman gain of ``x+ = A x + w``, ``y = C x + v``, ``cov[w; v] = [Q S; S' R]``.

    Solves ``P = A P A' + Q - (A P C' + S)(C P C' + R)^-1 (A P C' + S)'`` with
    ``scipy.linalg.solve_discrete_are`` and returns ``K = (A P C' + S)(C P C' + R)^-1``, the
    innovation covariance ``C P C' + R`` and ``"riccati"``. When the joint covariance is not
    positive semi-definite, ``R`` is not positive definite (or its smallest eigenvalue is below
    ``NOISE_FLOOR_RTOL * output_power``: noise-free data), the Riccati equation has no
    stabilising solution or ``A - K C`` is not stable, returns ``K = 0``, ``R`` and the reason.

    Parameters
    ----------
    a, c : ndarray
        ``A`` and ``C``.
    q, s, r : ndarray
        Noise covariances ``Q, S, R``.
    output_power : float, optional
        Largest eigenvalue of the output's sample covariance (scale of the noise floor).

    Returns
    -------
    K : ndarray, shape (n, l)
    innovation_covariance : ndarray, shape (l, l)
    status : str
    """
    n, l = a.shape[0], c.shape[0]  # noqa: E741
    zero = np.zeros((n, l))
    joint = np.block([[q, s], [s.T, r]])
    eig = np.linalg.eigvalsh((joint + joint.T) / 2)
    if eig[0] < -COV_PSD_RTOL * max(eig[-1], np.finfo(float).tiny):
        return zero, r, "residual covariance [Q S; S' R] not positive semi-definite: K = 0"
    if np.linalg.eigvalsh(r)[0] <= NOISE_FLOOR_RTOL * output_power:
        return zero, r, "output residual covariance R is numerically singular (no noise): K = 0"
    try:
        linalg.cholesky(r)
        p = linalg.solve_discrete_are(a.T, c.T, q, r, s=s)
    except (linalg.LinAlgError, ValueError) as exc:
        return zero, r, f"no stabilising Riccati solution ({exc}): K = 0"
    re = c @ p @ c.T + r
    k = linalg.solve(re.T, (a @ p @ c.T + s).T, assume_a="pos").T
    if not np.all(np.isfinite(k)) or np.max(np.abs(np.linalg.eigvals(a - k @ c))) >= 1.0:
        return zero, r, "Riccati solution does not give a stable predictor: K = 0"
    return k, re, "riccati"
