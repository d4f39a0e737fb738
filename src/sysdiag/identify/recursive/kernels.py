"""Sample-by-sample update loops of the recursive estimators (see :mod:`.recursive`).

Each kernel is one tight function over preallocated numpy arrays, updated in place, that
processes the samples ``t0 <= t < t1`` of a record; the caller runs it chunk by chunk (for
progress reports) with the state carried in the arrays. Kernels: :func:`arx_kernel` (rls and
kalman), :func:`oe_prefiltered_kernel` and, in :mod:`.recursive_gradient`,
``oe_gradient_kernel`` (the two rpem forms).

The same kernel source runs as plain Python or, when ``numba`` is importable, compiled with
``numba.njit(cache=True)`` (:func:`kernels`). Its O(d^2) linear-algebra steps (``_matvec``,
``_axpy``, ``_downdate``, ``_store``) are numpy calls in plain Python and allocation-free loops
(their ``_loop`` twins) in the compiled kernels; everything else uses the numpy subset numba
supports. The two differ only by rounding (summation order of ``P phi``).

All kernels use the symmetric covariance update ``P <- (P - g g^T) / lambda + Q / sigma^2``
with ``g = P phi / sqrt(lambda + phi^T P phi)``, which keeps ``P`` exactly symmetric in floating
point, and estimate the noise variance from the normalised innovations
``lambda eps^2 / (lambda + phi^T P phi)`` (an unbiased estimate of the innovation variance for
the Kalman-filter reading of the recursion), averaged with the same forgetting ``lambda``.
"""

from __future__ import annotations

import types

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
    u,
    y,
    na,
    nb,
    nk,
    boff,
    pad,
    theta,
    P,
    lam,
    q,
    r_fixed,
    state,
    phi,
    t0,
    t1,
    theta_out,
    pdiag_out,
    sigma2_out,
    eps_out,
):
    """RLS / Kalman-filter update on the ARX regressor over the samples ``t0:t1``.

    Parameters
    ----------
    u : ndarray, shape (N + pad, nu)
        Inputs after ``pad`` leading rows of zeros (the record starts from rest).
    y : ndarray, shape (N + pad,)
        Output, padded likewise.
    na : int
        Number of past outputs in the regressor.
    nb, nk, boff : ndarray of int, shape (nu,)
        Per input: number of coefficients, delay, offset of its block after the ``a`` block.
    pad : int
        Leading zero rows, at least the deepest look-back ``max(na, nk + nb - 1)``.
    theta : ndarray, shape (d,)
        Parameter estimate ``[a_1 .. a_na, b_j ..]``, updated in place.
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
    phi : ndarray, shape (d,)
        Scratch: the regressor ``[-y(t-1) .. -y(t-na), u_j(t-nk_j) .. u_j(t-nk_j-nb_j+1)]``.
    t0, t1 : int
        Sample range to process.
    theta_out, pdiag_out : ndarray, shape (N, d)
        Estimate and ``diag(P)`` after each sample.
    sigma2_out, eps_out : ndarray, shape (N,)
        Noise variance in use and a priori prediction error at each sample.
    """
    d = theta.shape[0]
    nu = nb.shape[0]
    has_q = False
    for i in range(d):
        if q[i] > 0.0:
            has_q = True
    inv_lam = 1.0 / lam
    p_phi = np.empty(d)
    g = np.empty(d)
    for t in range(t0, t1):
        p = t + pad
        for k in range(na):
            phi[k] = -y[p - 1 - k]
        for j in range(nu):
            for i in range(nb[j]):
                phi[na + boff[j] + i] = u[p - nk[j] - i, j]
        _matvec(P, phi, p_phi)
        den = lam + phi @ p_phi
        eps = y[p] - phi @ theta
        _axpy(eps / den, p_phi, theta)
        # noise variance: weighted mean of the normalised squared innovations
        weight = lam * state[_S_WEIGHT] + 1.0
        state[_S_SIGMA2] += (lam * eps * eps / den - state[_S_SIGMA2]) / weight
        state[_S_WEIGHT] = weight
        sigma2 = max(state[_S_SIGMA2], SIGMA2_FLOOR)
        if r_fixed > 0.0:
            sigma2 = r_fixed
        _downdate(P, p_phi, 1.0 / np.sqrt(den), inv_lam, g)
        if has_q:
            for i in range(d):
                P[i, i] += q[i] / sigma2
        _store(theta_out, pdiag_out, t, theta, P)
        sigma2_out[t] = sigma2
        eps_out[t] = eps


def oe_prefiltered_kernel(
    u,
    y,
    nb,
    nk,
    nf,
    pad,
    rho,
    theta,
    P,
    lam,
    state,
    uc,
    yc,
    c,
    phi,
    theta_new,
    work,
    t0,
    t1,
    theta_out,
    pdiag_out,
    sigma2_out,
    eps_out,
):
    """Recursive output-error update, prefiltered (Steiglitz-McBride) form, one input.

    The prediction error is the equation error of the model prefiltered by the contracted
    current denominator ``C(q) = F(q / rho)`` (coefficients ``c_k = f_k rho^k``)::

        eps(t) = (F(q) y(t) - B(q) u(t - nk)) / C(q) = yc(t) - phi^T theta,
        phi = [uc(t-nk) .. uc(t-nk-nb+1), -yc(t-1) .. -yc(t-nf)],  uc = u / C, yc = y / C

    which, for ``C = F``, is the simulation error ``y - B/F u`` of the current model, and whose
    regression is linear in ``theta`` for a given ``C``: the recursion is RLS on ``phi`` with
    ``C`` following the estimate. ``rho < 1`` lets the prefilter forget its past within a few
    dozen samples, so that a change of ``F`` does not leave a long transient in ``uc``, ``yc``.
    Stability projection: an update that would put a root of ``F`` on or outside the unit
    circle (Schur-Cohn step-down: every reflection coefficient strictly inside ``(-1, 1)``) is
    skipped and counted in ``state[2]``; ``P`` is updated in any case. ``u``, ``y``, ``uc``,
    ``yc`` have shape ``(N + pad,)`` with ``pad`` leading zeros; ``c`` (``(nf,)``) is the
    prefilter, ``phi``, ``theta_new`` (``(d,)``) and ``work`` (``(2, nf + 1)``) are scratch.
    The other arguments are as in :func:`arx_kernel`.
    """
    inv_lam = 1.0 / lam
    p_phi = np.empty(theta.shape[0])
    g = np.empty(theta.shape[0])
    a = work[0]
    b = work[1]
    for t in range(t0, t1):
        p = t + pad
        acc_u = u[p]
        acc_y = y[p]
        for k in range(1, nf + 1):
            acc_u -= c[k - 1] * uc[p - k]
            acc_y -= c[k - 1] * yc[p - k]
        uc[p] = acc_u
        yc[p] = acc_y
        for i in range(nb):
            phi[i] = uc[p - nk - i]
        for k in range(1, nf + 1):
            phi[nb + k - 1] = -yc[p - k]
        eps = yc[p] - phi @ theta
        _matvec(P, phi, p_phi)
        den = lam + phi @ p_phi
        theta_new[:] = theta
        _axpy(eps / den, p_phi, theta_new)
        stable = True
        a[0] = 1.0
        for i in range(nf):
            a[i + 1] = theta_new[nb + i]
        for k in range(nf, 0, -1):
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
            r = rho
            for k in range(nf):
                c[k] = theta[nb + k] * r
                r *= rho
        else:
            state[_S_REJECTED] += 1.0
        weight = lam * state[_S_WEIGHT] + 1.0
        state[_S_SIGMA2] += (lam * eps * eps / den - state[_S_SIGMA2]) / weight
        state[_S_WEIGHT] = weight
        sigma2 = max(state[_S_SIGMA2], SIGMA2_FLOOR)
        _downdate(P, p_phi, 1.0 / np.sqrt(den), inv_lam, g)
        _store(theta_out, pdiag_out, t, theta, P)
        sigma2_out[t] = sigma2
        eps_out[t] = eps


# --- linear-algebra steps: numpy here, plain loops (``_loop`` twins) in the compiled kernels
def _matvec(P, x, out):
    """``out = P x``."""
    np.dot(P, x, out)


def _axpy(a, x, y):
    """``y += a x``."""
    y += a * x


def _downdate(P, v, s, inv_lam, g):
    """``P = (P - g g^T) / lambda`` with ``g = s v`` (``g`` is written): exactly symmetric."""
    np.multiply(v, s, g)
    P -= np.outer(g, g)
    P *= inv_lam


def _store(theta_out, pdiag_out, t, theta, P):
    """Row ``t`` of the trajectory: the estimate and ``diag(P)``."""
    theta_out[t] = theta
    pdiag_out[t] = np.diag(P)


_STEPS = ("_matvec", "_axpy", "_downdate", "_store")


def _matvec_loop(P, x, out):
    n = x.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += P[i, j] * x[j]
        out[i] = acc


def _axpy_loop(a, x, y):
    for i in range(x.shape[0]):
        y[i] += a * x[i]


def _downdate_loop(P, v, s, inv_lam, g):
    n = v.shape[0]
    for i in range(n):
        g[i] = v[i] * s
    for i in range(n):
        gi = g[i]
        for j in range(n):
            P[i, j] = (P[i, j] - gi * g[j]) * inv_lam


def _store_loop(theta_out, pdiag_out, t, theta, P):
    for i in range(theta.shape[0]):
        theta_out[t, i] = theta[i]
        pdiag_out[t, i] = P[i, i]


_JIT_KERNELS: dict = {}


def numba_available() -> bool:
    """Whether ``numba`` is importable (the compiled kernels can be used)."""
    return numba is not None


def kernels(jit: bool) -> dict:
    """The kernels ``arx``, ``oe_gradient``, ``oe_prefiltered``: plain Python (``jit=False``)
    or compiled with numba (``jit=True``).

    Raises
    ------
    RuntimeError
        ``jit=True`` without numba installed.
    """
    from sysdiag.identify.recursive.gradient import oe_gradient_kernel

    py_kernels = {
        "arx": arx_kernel,
        "oe_gradient": oe_gradient_kernel,
        "oe_prefiltered": oe_prefiltered_kernel,
    }
    if not jit:
        return py_kernels
    if numba is None:
        raise RuntimeError("numba is not installed")
    if not _JIT_KERNELS:
        njit = numba.njit(cache=True)
        # the same kernel code, its linear-algebra steps bound to compiled loops: numba
        # resolves globals at compile time, so each kernel is rebuilt over a namespace where
        # the step names point at the ``_loop`` twins (allocation-free, unlike the numpy ones)
        loops = {name: njit(globals()[name + "_loop"]) for name in _STEPS}
        for name, fn in py_kernels.items():
            namespace = {**fn.__globals__, **loops}
            clone = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__)
            clone.__qualname__ = fn.__qualname__
            _JIT_KERNELS[name] = njit(clone)
    return _JIT_KERNELS
