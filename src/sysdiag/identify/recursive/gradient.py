"""Recursive prediction-error update of the output-error model in its gradient form.

Part of the kernels of :mod:`.kernels` (same conventions: plain Python, or compiled with numba
when available, over preallocated arrays updated in place; shared steps from :mod:`.steps`).
"""

from __future__ import annotations

import numpy as np

from sysdiag.identify.recursive.steps import (
    S_REJECTED,
    axpy,
    downdate,
    matvec,
    noise_variance_step,
    schur_stable,
    store_row,
)

#: Gradient rpem: largest step (relative to the estimate) whose first-order model-state
#: correction is applied; larger steps (the initial transient) leave the state as simulated.
STEP_SMALL = 0.01


def oe_gradient_kernel(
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
    trajectory,
):
    """Recursive prediction-error update of the output-error model, gradient form.

    The model is ``y(t) = sum_j B_j(q) / F_j(q) u_j(t - nk_j) + e(t)``. Arrays ``u`` (shape
    ``(N + pad, nu)``), ``w``, ``uf``, ``wf`` are padded with ``pad`` leading rows of zeros (the
    record starts from rest): ``w`` holds each input's simulated contribution ``B_j/F_j u_j``
    (a posteriori), ``uf`` and ``wf`` the input and ``w`` filtered by ``1/F_j`` with the current
    ``F_j``, from which the gradient ``psi = d yhat / d theta`` is formed. An update that would
    put a root of some ``F_j`` on or outside the unit circle is skipped (``state[2]`` counts
    them); ``P`` is updated in any case. After an accepted update ``delta`` with
    ``|delta| <= STEP_SMALL |theta|``, the simulated outputs still used by the recursion,
    ``w(t-k)`` for ``k = 1..nf_j``, get their first-order change ``psi(t-k)^T delta``, so that
    the model state is that of the current parameters rather than a record of past estimates
    (larger steps, in the initial transient, would make the first-order change meaningless).
    ``phi``, ``psi``, ``theta_new`` (shape ``(d,)``) and ``work`` (shape ``(2, max nf + 1)``)
    are scratch buffers; the other arguments are as in
    :func:`~sysdiag.identify.recursive.kernels.arx_kernel`.
    """
    nu = nb.shape[0]
    inv_lam = 1.0 / lam
    p_psi = np.empty(theta.shape[0])
    g = np.empty(theta.shape[0])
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
        matvec(P, psi, p_psi)
        den = lam + psi @ p_psi
        theta_new[:] = theta
        axpy(eps / den, p_psi, theta_new)
        stable = True
        for j in range(nu):
            if not schur_stable(theta_new, foff[j], nf[j], work):
                stable = False
        if stable:
            theta_new -= theta  # the accepted step
            step2 = theta_new @ theta_new
            theta += theta_new
            correct = step2 <= STEP_SMALL * STEP_SMALL * (theta @ theta)
            for j in range(nu if correct else 0):
                for k in range(1, nf[j] + 1):
                    acc = 0.0
                    for i in range(nb[j]):
                        acc += uf[p - k - nk[j] - i, j] * theta_new[boff[j] + i]
                    for m in range(1, nf[j] + 1):
                        acc -= wf[p - k - m, j] * theta_new[foff[j] + m - 1]
                    w[p - k, j] += acc
                    phi[foff[j] + k - 1] = -w[p - k, j]
        else:
            state[S_REJECTED] += 1.0
        sigma2 = noise_variance_step(state, lam, eps, den)
        downdate(P, p_psi, 1.0 / np.sqrt(den), inv_lam, g)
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
        store_row(trajectory, t, theta, P, sigma2, eps)
