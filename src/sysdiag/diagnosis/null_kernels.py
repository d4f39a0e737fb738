"""Compiled record maxima of the change detectors' null simulations.

The Monte Carlo nulls of :mod:`sysdiag.diagnosis.change` need, for each simulated white record,
only the largest CUSUM value or the largest GLR over the record. The numpy forms
(:func:`~sysdiag.diagnosis.change.cusum_paths`, :func:`~sysdiag.diagnosis.change.glr_surface`)
build the whole path or surface per record, a dozen temporaries of the block's size; the loops
here keep a handful of scalars per record (CUSUM) or the block sums at the grid's edges (GLR),
so a null costs about its random draws. They follow the numpy forms operation for operation
(the same sums in the same order), so the maxima agree to rounding of ``log`` (tested to
1e-12), and the thresholds of a seed do not depend on which form ran.

Used compiled (numba, a default dependency); without numba the numpy forms run instead.
"""

from __future__ import annotations

import math

import numpy as np


def cusum_max_kernel(e, warm, rho, nu, out):
    """``out[r]`` = largest ``g`` of the three CUSUMs of record ``e[r]`` (see
    :func:`~sysdiag.diagnosis.change.cusum_paths`)."""
    runs, n = e.shape
    log_rho = math.log(rho)
    a = 1.0 - 1.0 / rho
    half_nu2 = 0.5 * nu * nu
    for r in range(runs):
        x = e[r]
        csum = 0.0
        for t in range(warm):
            csum += x[t] * x[t]
        s0 = s1 = s2 = 0.0
        m0 = m1 = m2 = np.inf
        best = -np.inf
        for t in range(warm, n):
            prev = csum / t
            z = x[t] / math.sqrt(prev) if prev > 0.0 else 0.0
            if not math.isfinite(z):
                z = 0.0
            csum += x[t] * x[t]
            s0 += 0.5 * (a * z * z - log_rho)
            s1 += nu * z - half_nu2
            s2 += -nu * z - half_nu2
            m0 = min(m0, s0)
            m1 = min(m1, s1)
            m2 = min(m2, s2)
            g = max(s0 - min(m0, 0.0), s1 - min(m1, 0.0), s2 - min(m2, 0.0))
            if g > best:
                best = g
        out[r] = best


def glr_max_kernel(e, edges, seg, out):
    """``out[r]`` = largest ``G(j, k)`` of record ``e[r]`` over the block edges (see
    :func:`~sysdiag.diagnosis.change.glr_surface`; ``-inf`` when no pair is valid)."""
    runs = e.shape[0]
    nb = edges.shape[0]
    s1 = np.empty(nb)
    s2 = np.empty(nb)
    l0 = np.empty(nb)
    for r in range(runs):
        x = e[r]
        acc1 = acc2 = 0.0
        t = 0
        for i in range(nb):
            while t < edges[i]:
                acc1 += x[t]
                acc2 += x[t] * x[t]
                t += 1
            s1[i] = acc1
            s2[i] = acc2
            c = float(edges[i])
            cc = c if c > 0 else 1.0
            v0 = (acc2 - acc1 * acc1 / cc) / cc
            l0[i] = c * math.log(max(v0, 1e-300))
        best = -np.inf
        for j in range(nb):
            cj = float(edges[j])
            if cj < seg:
                continue
            for k in range(j + 1, nb):
                njk = float(edges[k]) - cj
                if njk < seg:
                    continue
                d1 = s1[k] - s1[j]
                d2 = s2[k] - s2[j]
                vjk = (d2 - d1 * d1 / njk) / njk
                g = 0.5 * (l0[k] - l0[j] - njk * math.log(max(vjk, 1e-300)))
                if g > best:
                    best = g
        out[r] = best


def null_kernels(jit: bool | None = None):
    """The two kernels compiled, or ``None`` when the numpy forms should run (numba missing, or
    ``jit=False``).

    Raises
    ------
    RuntimeError
        ``jit=True`` without numba installed.
    """
    from sysdiag.identify.kernels import compile_kernel, use_jit

    if not use_jit(jit):
        return None
    return (
        compile_kernel(cusum_max_kernel, {}, fastmath=False),
        compile_kernel(glr_max_kernel, {}, fastmath=False),
    )
