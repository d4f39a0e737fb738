"""Sample-by-sample update loops of the recursive estimators (see :mod:`.estimators`).

Each kernel is one tight function over preallocated numpy arrays, updated in place, that
processes the samples ``t0 <= t < t1`` of a record; the caller runs it chunk by chunk (for
progress reports) with the state carried in the arrays. Kernels: :func:`arx_kernel` (rls and
kalman), :func:`oe_prefiltered_kernel` and, in :mod:`.gradient`, ``oe_gradient_kernel`` (the
two rpem forms).

The same kernel source runs as plain Python or, when ``numba`` is importable, compiled with
``numba.njit(cache=True)`` (:func:`kernels`). The steps the kernels share (covariance
downdate, noise-variance estimate, stability test, trajectory rows) are in :mod:`.steps`;
everything else uses the numpy subset numba supports. All kernels add the random-walk term
``Q / sigma^2`` (when any) after the symmetric downdate ``P <- (P - g g^T) / lambda``.
"""

from __future__ import annotations

import types

import numpy as np

from sysdiag.identify.recursive import steps
from sysdiag.identify.recursive.gradient import oe_gradient_kernel
from sysdiag.identify.recursive.steps import (
    S_REJECTED,
    axpy,
    downdate,
    matvec,
    noise_variance_step,
    schur_stable,
    store_row,
)

try:  # optional accelerator; everything runs without it
    import numba
except ImportError:  # pragma: no cover - depends on the environment
    numba = None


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
    trajectory,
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
    trajectory : tuple of ndarray
        Written at each sample: the estimate and ``diag(P)`` (shape (N, d) each), the noise
        variance in use and the a priori prediction error (shape (N,) each).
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
        matvec(P, phi, p_phi)
        den = lam + phi @ p_phi
        eps = y[p] - phi @ theta
        axpy(eps / den, p_phi, theta)
        sigma2 = noise_variance_step(state, lam, eps, den)
        if r_fixed > 0.0:
            sigma2 = r_fixed
        downdate(P, p_phi, 1.0 / np.sqrt(den), inv_lam, g)
        if has_q:
            for i in range(d):
                P[i, i] += q[i] / sigma2
        store_row(trajectory, t, theta, P, sigma2, eps)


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
    trajectory,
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
    circle (:func:`~sysdiag.identify.recursive.steps.schur_stable`) is skipped and counted in
    ``state[2]``; ``P`` is updated in any case. ``u``, ``y``, ``uc``,
    ``yc`` have shape ``(N + pad,)`` with ``pad`` leading zeros; ``c`` (``(nf,)``) is the
    prefilter, ``phi``, ``theta_new`` (``(d,)``) and ``work`` (``(2, nf + 1)``) are scratch.
    The other arguments are as in :func:`arx_kernel`.
    """
    inv_lam = 1.0 / lam
    p_phi = np.empty(theta.shape[0])
    g = np.empty(theta.shape[0])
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
        matvec(P, phi, p_phi)
        den = lam + phi @ p_phi
        theta_new[:] = theta
        axpy(eps / den, p_phi, theta_new)
        if schur_stable(theta_new, nb, nf, work):
            theta[:] = theta_new
            r = rho
            for k in range(nf):
                c[k] = theta[nb + k] * r
                r *= rho
        else:
            state[S_REJECTED] += 1.0
        sigma2 = noise_variance_step(state, lam, eps, den)
        downdate(P, p_phi, 1.0 / np.sqrt(den), inv_lam, g)
        store_row(trajectory, t, theta, P, sigma2, eps)


def to_physical(theta_out, std_out, sigma2_out, eps_out, scale, sy):
    """The trajectory from normalised to physical units, in place: ``theta * scale``,
    ``std = sqrt(max(diag P, 0) sigma2) * scale``, ``sigma2 * sy^2``, ``eps * sy``."""
    theta_out *= scale
    np.maximum(std_out, 0.0, out=std_out)
    std_out *= sigma2_out[:, None]
    np.sqrt(std_out, out=std_out)
    std_out *= scale
    sigma2_out *= sy * sy
    eps_out *= sy


def to_physical_loop(theta_out, std_out, sigma2_out, eps_out, scale, sy):
    # the same arithmetic in one pass over the rows (the arrays are N x d: five numpy passes
    # over them cost a fifth of a compiled RLS run)
    n, d = theta_out.shape
    for t in range(n):
        s2 = sigma2_out[t]
        for i in range(d):
            theta_out[t, i] *= scale[i]
            v = std_out[t, i]
            if v < 0.0:
                v = 0.0
            std_out[t, i] = np.sqrt(v * s2) * scale[i]
        sigma2_out[t] = s2 * (sy * sy)
        eps_out[t] *= sy


_JIT_KERNELS: dict = {}


def numba_available() -> bool:
    """Whether ``numba`` is importable (the compiled kernels can be used)."""
    return numba is not None


def kernels(jit: bool) -> dict:
    """The kernels ``arx``, ``oe_gradient``, ``oe_prefiltered`` and the unit conversion
    ``to_physical``: plain Python (``jit=False``) or compiled with numba (``jit=True``).

    Raises
    ------
    RuntimeError
        ``jit=True`` without numba installed.
    """
    py_kernels = {
        "arx": arx_kernel,
        "oe_gradient": oe_gradient_kernel,
        "oe_prefiltered": oe_prefiltered_kernel,
    }
    if not jit:
        return {**py_kernels, "to_physical": to_physical}
    if numba is None:
        raise RuntimeError("numba is not installed")
    if not _JIT_KERNELS:
        njit = numba.njit(cache=True)
        # the same kernel code, its shared steps compiled: numba resolves globals at compile
        # time, so each kernel is rebuilt over a namespace where the linear-algebra step names
        # point at their ``_loop`` twins (allocation-free, unlike the numpy ones) and the
        # scalar steps at versions inlined into the kernel (as a call they cost the gradient
        # kernel a fifth of its speed)
        compiled = {name: njit(getattr(steps, name + "_loop")) for name in steps.LINALG_STEPS}
        inline = numba.njit(inline="always")
        compiled.update({name: inline(getattr(steps, name)) for name in steps.SCALAR_STEPS})
        for name, fn in py_kernels.items():
            namespace = {**fn.__globals__, **compiled}
            clone = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__)
            clone.__qualname__ = fn.__qualname__
            _JIT_KERNELS[name] = njit(clone)
        _JIT_KERNELS["to_physical"] = njit(to_physical_loop)
    return _JIT_KERNELS
