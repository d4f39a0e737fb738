"""Sample-by-sample update loops of the recursive estimators (see :mod:`.recursive`).

Each kernel is one tight function over preallocated numpy arrays, updated in place, that
processes the samples ``t0 <= t < t1`` of a record; the caller runs it chunk by chunk (for
progress reports) with the state carried in the arrays. The same source runs as plain Python
or, when ``numba`` is importable, compiled with ``numba.njit(cache=True)``: it only uses the
numpy subset numba supports, and every state array is written, never rebound.

Both kernels use the symmetric covariance update ``P <- (P - g g^T) / lambda + Q / sigma^2``
with ``g = P phi / sqrt(lambda + phi^T P phi)``, which keeps ``P`` exactly symmetric in floating
point, and estimate the noise variance from the normalised innovations
``lambda eps^2 / (lambda + phi^T P phi)`` (an unbiased estimate of the innovation variance for
the Kalman-filter reading of the recursion), averaged with the same forgetting ``lambda``.
"""

from __future__ import annotations

import numpy as np

try:  # optional accelerator; everything runs without it
    import numba
except ImportError:  # pragma: no cover - depends on the environment
    numba = None

#: Smallest noise variance (normalised data) used to scale the random-walk drift.
SIGMA2_FLOOR = 1e-12

# indices into the small float state vector shared by the kernels
_S_SIGMA2, _S_WEIGHT, _S_REJECTED = 0, 1, 2
STATE_SIZE = 3


def arx_kernel(
    phi_all, y, theta, P, lam, q, r_fixed, state, t0, t1, theta_out, pdiag_out, sigma2_out, eps_out
):
    """RLS / Kalman-filter update over the precomputed regressor rows ``phi_all[t0:t1]``.

    Parameters
    ----------
    phi_all : ndarray, shape (N, d)
        Regressor rows (equation-error: past outputs and inputs).
    y : ndarray, shape (N,)
        Output.
    theta : ndarray, shape (d,)
        Parameter estimate, updated in place.
    P : ndarray, shape (d, d)
        Covariance in units of the noise variance, updated in place.
    lam : float
        Forgetting factor.
    q : ndarray, shape (d,)
        Random-walk variance per parameter (zero for plain RLS).
    r_fixed : float
        Given noise variance, or a value <= 0 to use the running estimate.
    state : ndarray, shape (STATE_SIZE,)
        Running noise-variance estimate and its weight, updated in place.
    t0, t1 : int
        Sample range to process.
    theta_out, pdiag_out : ndarray, shape (N, d)
        Estimate and ``diag(P)`` after each sample.
    sigma2_out, eps_out : ndarray, shape (N,)
        Noise variance in use and a priori prediction error at each sample.
    """
    d = theta.shape[0]
    has_q = False
    for i in range(d):
        if q[i] > 0.0:
            has_q = True
    inv_lam = 1.0 / lam
    for t in range(t0, t1):
        phi = phi_all[t]
        p_phi = P @ phi
        den = lam + phi @ p_phi
        eps = y[t] - phi @ theta
        theta += (eps / den) * p_phi
        # noise variance: weighted mean of the normalised squared innovations
        weight = lam * state[_S_WEIGHT] + 1.0
        state[_S_SIGMA2] += (lam * eps * eps / den - state[_S_SIGMA2]) / weight
        state[_S_WEIGHT] = weight
        sigma2 = max(state[_S_SIGMA2], SIGMA2_FLOOR)
        if r_fixed > 0.0:
            sigma2 = r_fixed
        g = p_phi * (1.0 / np.sqrt(den))
        P -= np.outer(g, g)
        P *= inv_lam
        if has_q:
            for i in range(d):
                P[i, i] += q[i] / sigma2
        theta_out[t] = theta
        pdiag_out[t] = np.diag(P)
        sigma2_out[t] = sigma2
        eps_out[t] = eps


def oe_kernel(
    u,
    y,
    nb,
    nk,
    nf,
    boff,
    foff,
    pad,
    theta,
    P,
    lam,
    state,
    w,
    uf,
    wf,
    phi,
    psi,
    theta_new,
    work,
    t0,
    t1,
    theta_out,
    pdiag_out,
    sigma2_out,
    eps_out,
):
    """Recursive prediction-error (output-error) update over the samples ``t0:t1``.

    The model is ``y(t) = sum_j B_j(q) / F_j(q) u_j(t - nk_j) + e(t)``. Arrays ``u`` (shape
    ``(N + pad, nu)``), ``w``, ``uf``, ``wf`` are padded with ``pad`` leading rows of zeros (the
    record starts from rest): ``w`` holds each input's simulated contribution ``B_j/F_j u_j``
    (a posteriori), ``uf`` and ``wf`` the input and ``w`` filtered by ``1/F_j`` with the current
    ``F_j``, from which the gradient ``psi`` is formed. An update that would put a root of some
    ``F_j`` on or outside the unit circle is skipped (``state[2]`` counts them); ``P`` is updated
    in any case. ``phi``, ``psi``, ``theta_new`` (shape ``(d,)``) and ``work`` (shape
    ``(2, max nf + 1)``) are scratch buffers. The other arguments are as in :func:`arx_kernel`.
    """
    nu = nb.shape[0]
    inv_lam = 1.0 / lam
    for t in range(t0, t1):
        p = t + pad
        for j in range(nu):
            acc = u[p, j]
            for k in range(1, nf[j] + 1):
                acc -= theta[foff[j] + k - 1] * uf[p - k, j]
            uf[p, j] = acc
            for i in range(nb[j]):
                phi[boff[j] + i] = u[p - nk[j] - i, j]
                psi[boff[j] + i] = uf[p - nk[j] - i, j]
            for k in range(1, nf[j] + 1):
                phi[foff[j] + k - 1] = -w[p - k, j]
                psi[foff[j] + k - 1] = -wf[p - k, j]
        eps = y[t] - phi @ theta
        p_psi = P @ psi
        den = lam + psi @ p_psi
        theta_new[:] = theta + (eps / den) * p_psi
        # stability projection: Schur-Cohn step-down of every F_j, all reflection
        # coefficients strictly inside (-1, 1)
        stable = True
        a = work[0]
        b = work[1]
        for j in range(nu):
            a[0] = 1.0
            for i in range(nf[j]):
                a[i + 1] = theta_new[foff[j] + i]
            for k in range(nf[j], 0, -1):
                kk = a[k]
                if not abs(kk) < 1.0:  # also rejects NaN
                    stable = False
                    break
                scale = 1.0 / (1.0 - kk * kk)
                for i in range(k):
                    b[i] = (a[i] - kk * a[k - i]) * scale
                for i in range(k):
                    a[i] = b[i]
        if stable:
            theta[:] = theta_new
        else:
            state[_S_REJECTED] += 1.0
        # noise variance: weighted mean of the normalised squared innovations
        weight = lam * state[_S_WEIGHT] + 1.0
        state[_S_SIGMA2] += (lam * eps * eps / den - state[_S_SIGMA2]) / weight
        state[_S_WEIGHT] = weight
        sigma2 = max(state[_S_SIGMA2], SIGMA2_FLOOR)
        g = p_psi * (1.0 / np.sqrt(den))
        P -= np.outer(g, g)
        P *= inv_lam
        for j in range(nu):
            acc = 0.0
            for i in range(nb[j]):
                acc += theta[boff[j] + i] * phi[boff[j] + i]
            for k in range(nf[j]):
                acc += theta[foff[j] + k] * phi[foff[j] + k]
            w[p, j] = acc
            for k in range(1, nf[j] + 1):
                acc -= theta[foff[j] + k - 1] * wf[p - k, j]
            wf[p, j] = acc
        theta_out[t] = theta
        pdiag_out[t] = np.diag(P)
        sigma2_out[t] = sigma2
        eps_out[t] = eps


PY_KERNELS = {"arx": arx_kernel, "oe": oe_kernel}
_JIT_KERNELS: dict = {}


def numba_available() -> bool:
    """Whether ``numba`` is importable (the compiled kernels can be used)."""
    return numba is not None


def kernels(jit: bool) -> dict:
    """The kernels as plain Python (``jit=False``) or compiled with numba (``jit=True``).

    Raises
    ------
    RuntimeError
        ``jit=True`` without numba installed.
    """
    if not jit:
        return PY_KERNELS
    if numba is None:
        raise RuntimeError("numba is not installed")
    if not _JIT_KERNELS:
        njit = numba.njit(cache=True)
        _JIT_KERNELS["arx"] = njit(arx_kernel)
        _JIT_KERNELS["oe"] = njit(oe_kernel)
    return _JIT_KERNELS
