"""The steps every recursive kernel shares, in two forms: numpy calls and plain loops.

The kernels of :mod:`sysdiag.identify.recursive.kernels` and
:mod:`sysdiag.identify.recursive.gradient` call these functions by their global names. Plain
Python runs them as written; the compiled kernels (:func:`~sysdiag.identify.recursive.kernels.
kernels` with ``jit=True``) rebind every name of :data:`LINALG_STEPS` to its allocation-free
``_loop`` twin and every name of :data:`SCALAR_STEPS` to its own compiled form. The two forms of
a linear-algebra step differ only by rounding (summation order of ``P phi``).

The covariance update is the symmetric ``P <- (P - g g^T) / lambda`` with ``g = P phi /
sqrt(lambda + phi^T P phi)``, which keeps ``P`` exactly symmetric in floating point, and the
noise variance is the forgetting-weighted mean of the normalised innovations ``lambda eps^2 /
(lambda + phi^T P phi)`` (an unbiased estimate of the innovation variance for the
Kalman-filter reading of the recursion).
"""

from __future__ import annotations

import numpy as np

#: Smallest noise variance (normalised data) used to scale the random-walk drift.
SIGMA2_FLOOR = 1e-12

#: Indices into the small float state vector every kernel carries: the running noise-variance
#: estimate, its forgetting weight and the number of rejected (unstable) updates.
S_SIGMA2, S_WEIGHT, S_REJECTED = 0, 1, 2
STATE_SIZE = 3


def matvec(P, x, out):
    """``out = P x``."""
    np.dot(P, x, out)


def axpy(a, x, y):
    """``y += a x``."""
    y += a * x


def downdate(P, v, s, inv_lam, g):
    """``P = (P - g g^T) / lambda`` with ``g = s v`` (``g`` is written): exactly symmetric."""
    np.multiply(v, s, g)
    P -= np.outer(g, g)
    P *= inv_lam


def store_row(trajectory, t, theta, P, sigma2, eps):
    """Row ``t`` of the trajectory ``(theta, diag(P), sigma2, eps)`` arrays."""
    trajectory[0][t] = theta
    trajectory[1][t] = np.diag(P)
    trajectory[2][t] = sigma2
    trajectory[3][t] = eps


#: Steps with a ``_loop`` twin used by the compiled kernels.
LINALG_STEPS = ("matvec", "axpy", "downdate", "store_row")


def matvec_loop(P, x, out):
    n = x.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += P[i, j] * x[j]
        out[i] = acc


def axpy_loop(a, x, y):
    for i in range(x.shape[0]):
        y[i] += a * x[i]


def downdate_loop(P, v, s, inv_lam, g):
    n = v.shape[0]
    for i in range(n):
        g[i] = v[i] * s
    for i in range(n):
        gi = g[i]
        for j in range(n):
            P[i, j] = (P[i, j] - gi * g[j]) * inv_lam


def store_row_loop(trajectory, t, theta, P, sigma2, eps):
    theta_out, pdiag_out = trajectory[0], trajectory[1]
    for i in range(theta.shape[0]):
        theta_out[t, i] = theta[i]
        pdiag_out[t, i] = P[i, i]
    trajectory[2][t] = sigma2
    trajectory[3][t] = eps


def noise_variance_step(state, lam, eps, den):
    """Fold the normalised innovation ``lam eps^2 / den`` into the running estimate.

    Returns
    -------
    float
        The estimate to use at this sample (at least ``SIGMA2_FLOOR``).
    """
    weight = lam * state[S_WEIGHT] + 1.0
    state[S_SIGMA2] += (lam * eps * eps / den - state[S_SIGMA2]) / weight
    state[S_WEIGHT] = weight
    return max(state[S_SIGMA2], SIGMA2_FLOOR)


def schur_stable(coef, off, n, work):
    """Whether ``1 + coef[off] q^-1 + ... + coef[off+n-1] q^-n`` has all roots inside |z| = 1.

    Schur-Cohn step-down: every reflection coefficient must lie strictly inside ``(-1, 1)``
    (which also rejects NaN). ``work`` (shape ``(2, >= n + 1)``) is scratch.
    """
    a = work[0]
    b = work[1]
    a[0] = 1.0
    for i in range(n):
        a[i + 1] = coef[off + i]
    for k in range(n, 0, -1):
        kk = a[k]
        if not abs(kk) < 1.0:
            return False
        scale = 1.0 / (1.0 - kk * kk)
        for i in range(k):
            b[i] = (a[i] - kk * a[k - i]) * scale
        for i in range(k):
            a[i] = b[i]
    return True


#: Steps compiled as they are for the compiled kernels.
SCALAR_STEPS = ("noise_variance_step", "schur_stable")
