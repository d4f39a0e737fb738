"""Fused loops of the linear-regression estimators (ARX, IV, the ARX order grid).

Two kernels, each one function whose source runs as plain Python (numpy slices: already
vectorised, so the fallback is fast too) or compiled with ``numba.njit`` (:func:`kernel`):

* :func:`lag_products_kernel` forms every lagged cross-product ``sum_t x_a(t - l1) x_b(t - l2)``
  that a Gram matrix of lagged columns needs, in one pass over the channels and without a
  regressor matrix. Only the products with one lag at its smallest value are summed over the
  samples (``|L_a| + |L_b| - 1`` dot products per channel pair instead of ``|L_a| |L_b|``); the
  others follow exactly from the shift identity

      S(l1, l2) = S(l1 - 1, l2 - 1) + x_a(n0 - l1) x_b(n0 - l2) - x_a(N - l1) x_b(N - l2)

  (the window ``n0 <= t < N`` moved by one sample), so that an ARX(10,10,1) Gram costs 41
  products per sample where the outer product of the regressor row costs 231.
* :func:`lagged_residual_kernel` computes ``e(t) = y(t) - sum_c w_c x_ch(c)(t - lag_c)`` (the
  ARX equation error) and its sum of squares; :func:`centered_ss_kernel` the centred sum of
  squares of a signal (the denominator of the NRMSE fit) without a centred copy.

Both work in blocks of samples (``block``): the compiled form keeps a block in cache and sums
the products block by block (partial sums, more accurate than one running sum); the Python
form uses one block per record. The two forms agree to rounding (tested to 1e-12).

This module is the one home of the numba helper for these estimators (:func:`kernel`):
``numba`` is a default dependency, and everything runs without it.
"""

from __future__ import annotations

import types
from functools import lru_cache

import numpy as np

#: Samples per block of the compiled kernels (a few channels of it stay in L1/L2 cache).
JIT_BLOCK = 4096
#: Below this many samples the plain-Python kernels are used by default: they are numpy
#: slices, within 2x of the compiled ones, and spare a short run numba's import and the first
#: compilation (seconds, once per machine; about half a second per process from the cache).
JIT_MIN_SAMPLES = 200_000
#: LLVM flags of the compiled kernels: reassociation (vectorised reductions) and fused
#: multiply-add, but no "finite math" flags, so that NaN and inf still propagate to the Gram
#: matrix, where the callers look for them.
FASTMATH = {"reassoc", "contract", "nsz"}


def dot_range(a, ia, b, ib, n):
    """``sum_k a[ia + k] b[ib + k]`` for ``k < n``."""
    return float(np.dot(a[ia : ia + n], b[ib : ib + n]))


def axpy_range(alpha, x, ix, y, iy, n):
    """``y[iy : iy + n] += alpha x[ix : ix + n]`` in place."""
    y[iy : iy + n] += alpha * x[ix : ix + n]


def dot_range_loop(a, ia, b, ib, n):
    """Loop form of :func:`dot_range` (compiled with reassociation: vectorised).

    The loop runs over slices: indexed by the non-negative loop counter alone, numba drops
    the negative-index wraparound test that ``a[ia + k]`` needs and LLVM can vectorise.
    """
    aa = a[ia : ia + n]
    bb = b[ib : ib + n]
    s = 0.0
    for k in range(n):
        s += aa[k] * bb[k]
    return s


def axpy_range_loop(alpha, x, ix, y, iy, n):
    """Loop form of :func:`axpy_range` (over slices, as :func:`dot_range_loop`)."""
    xx = x[ix : ix + n]
    yy = y[iy : iy + n]
    for k in range(n):
        yy[k] += alpha * xx[k]


def lag_products_kernel(chans, lo, hi, n0, n, block, out):
    """Lagged cross-products of the channels over the samples ``n0 <= t < n``.

    Parameters
    ----------
    chans : tuple of ndarray, shape (n,) each
        The channels (contiguous float64).
    lo, hi : ndarray of int, shape (nc,)
        Per channel the smallest and largest lag used (``hi < lo``: channel not used);
        ``hi <= n0``.
    n0, n : int
        Sample window: ``n0 >=`` every ``hi``, ``n > n0``.
    block : int
        Samples per partial sum.
    out : ndarray, shape (nc, nc, L, L)
        Zeroed on entry, ``L > max(hi)``; on return ``out[a, b, l1, l2] = sum_t x_a(t - l1)
        x_b(t - l2)`` for every used pair of lags (both orders of ``a, b``).
    """
    nc = lo.shape[0]
    for t0 in range(n0, n, block):
        m = min(block, n - t0)
        for a in range(nc):
            if hi[a] < lo[a]:
                continue
            xa = chans[a]
            for b in range(a, nc):
                if hi[b] < lo[b]:
                    continue
                xb = chans[b]
                for l2 in range(lo[b], hi[b] + 1):
                    out[a, b, lo[a], l2] += dot_range(xa, t0 - lo[a], xb, t0 - l2, m)
                if a != b:
                    for l1 in range(lo[a] + 1, hi[a] + 1):
                        out[a, b, l1, lo[b]] += dot_range(xa, t0 - l1, xb, t0 - lo[b], m)
    for a in range(nc):
        if hi[a] < lo[a]:
            continue
        xa = chans[a]
        for b in range(a, nc):
            if hi[b] < lo[b]:
                continue
            xb = chans[b]
            for l1 in range(lo[a] + 1, hi[a] + 1):
                for l2 in range(lo[b] + 1, hi[b] + 1):
                    if a == b and l2 < l1:
                        continue
                    out[a, b, l1, l2] = (
                        out[a, b, l1 - 1, l2 - 1]
                        + xa[n0 - l1] * xb[n0 - l2]
                        - xa[n - l1] * xb[n - l2]
                    )
            for l1 in range(lo[a], hi[a] + 1):
                for l2 in range(lo[b], hi[b] + 1):
                    if a == b:
                        if l2 > l1:
                            out[a, a, l2, l1] = out[a, a, l1, l2]
                    else:
                        out[b, a, l2, l1] = out[a, b, l1, l2]


def lagged_residual_kernel(chans, ch, lag, w, n0, n, block, e):
    """``e(t - n0) = x_0(t) - sum_c w_c x_ch[c](t - lag_c)`` for ``n0 <= t < n``; returns
    ``sum e^2``.

    Parameters
    ----------
    chans : tuple of ndarray, shape (n,) each
        The channels; channel 0 is the output.
    ch, lag : ndarray of int, shape (d,)
        Channel and lag of each regressor column (``lag_c <= n0``).
    w : ndarray, shape (d,)
        Weight of each column (the parameter times the column's sign).
    n0, n, block : int
        Sample window and block size, as in :func:`lag_products_kernel`.
    e : ndarray, shape (n - n0,)
        Output.
    """
    y = chans[0]
    sse = 0.0
    for t0 in range(n0, n, block):
        m = min(block, n - t0)
        i0 = t0 - n0
        e[i0 : i0 + m] = y[t0 : t0 + m]
        for c in range(ch.shape[0]):
            axpy_range(-w[c], chans[ch[c]], t0 - lag[c], e, i0, m)
        sse += dot_range(e, i0, e, i0, m)
    return sse


def centered_ss_kernel(x, block):
    """``sum (x - mean(x))^2`` in two passes, without a centred copy of ``x``."""
    n = x.shape[0]
    total = 0.0
    for t0 in range(0, n, block):
        total += sum_range(x, t0, min(block, n - t0), 0.0)
    mean = total / max(n, 1)
    ss = 0.0
    for t0 in range(0, n, block):
        ss += centered_ss_range(x, t0, min(block, n - t0), mean)
    return ss


def sum_range(x, ix, n, shift):
    """``sum_k (x[ix + k] - shift)`` for ``k < n``."""
    return float(np.sum(x[ix : ix + n])) - n * shift


def centered_ss_range(x, ix, n, mean):
    """``sum_k (x[ix + k] - mean)^2`` for ``k < n``."""
    c = x[ix : ix + n] - mean
    return float(np.dot(c, c))


def sum_range_loop(x, ix, n, shift):
    """Loop form of :func:`sum_range`."""
    xx = x[ix : ix + n]
    s = 0.0
    for k in range(n):
        s += xx[k] - shift
    return s


def centered_ss_range_loop(x, ix, n, mean):
    """Loop form of :func:`centered_ss_range`."""
    xx = x[ix : ix + n]
    s = 0.0
    for k in range(n):
        c = xx[k] - mean
        s += c * c
    return s


_PY_KERNELS = {
    "lag_products": lag_products_kernel,
    "lagged_residual": lagged_residual_kernel,
    "centered_ss": centered_ss_kernel,
}
_LOOPS = {
    "dot_range": dot_range_loop,
    "axpy_range": axpy_range_loop,
    "sum_range": sum_range_loop,
    "centered_ss_range": centered_ss_range_loop,
}
_JIT_KERNELS: dict = {}


@lru_cache(maxsize=1)
def _numba():
    """The numba module, imported on first need (about half a second, which a run of short
    records that uses the plain-Python kernels never pays), or None when it is missing: a
    default dependency, but the plain-Python path must keep working without it."""
    try:
        import numba
    except ImportError:  # pragma: no cover - depends on the environment
        return None
    return numba


def numba_available() -> bool:
    """Whether ``numba`` is importable (the compiled kernels can be used)."""
    return _numba() is not None


def use_jit(jit: bool | None, n_samples: int | None = None) -> bool:
    """The path to take: ``jit`` when given (True without numba raises); by default compiled
    when numba is importable and the data have at least :data:`JIT_MIN_SAMPLES` samples.

    Parameters
    ----------
    jit : bool or None
        Forced choice, or None for the default.
    n_samples : int, optional
        Samples the kernel will run over (None: large).

    Raises
    ------
    RuntimeError
        ``jit=True`` without numba installed.
    """
    if jit is None:
        big = n_samples is None or n_samples >= JIT_MIN_SAMPLES
        return big and numba_available()
    if jit and not numba_available():
        raise RuntimeError("numba is not installed")
    return bool(jit)


def kernel(name: str, jit: bool | None = None, n_samples: int | None = None):
    """The kernel ``lag_products``, ``lagged_residual`` or ``centered_ss``, compiled or plain
    Python (:func:`compile_kernel`).

    Parameters
    ----------
    name : str
        Kernel name.
    jit : bool, optional
        Compiled or plain Python; default :func:`use_jit`.
    n_samples : int, optional
        Samples the kernel will run over (for the default).
    """
    fn = _PY_KERNELS[name]
    return compile_kernel(fn, _LOOPS) if use_jit(jit, n_samples) else fn


def compile_kernel(fn, loops: dict, fastmath: bool = True):
    """``fn`` compiled with numba, its helpers replaced by compiled loop forms.

    The same function is rebuilt over a namespace where each name of ``loops`` (a range helper
    such as ``dot_range`` that the Python form implements with numpy slices) is its loop form,
    compiled inline with :data:`FASTMATH` (reassociation lets LLVM vectorise the reductions);
    compiled once per process (cached here) and on disk by numba. ``fastmath=False`` keeps
    IEEE semantics, for kernels that must reproduce a numpy computation bit for bit.

    Raises
    ------
    RuntimeError
        numba not installed.
    """
    use_jit(True)
    numba = _numba()
    key = (fn.__module__, fn.__qualname__, fastmath)
    flags = FASTMATH if fastmath else False
    if key not in _JIT_KERNELS:
        inline = numba.njit(inline="always", fastmath=flags)
        compiled = {name: inline(loop) for name, loop in loops.items()}
        clone = types.FunctionType(
            fn.__code__, {**fn.__globals__, **compiled}, fn.__name__, fn.__defaults__
        )
        clone.__qualname__ = fn.__qualname__
        _JIT_KERNELS[key] = numba.njit(cache=True, fastmath=flags)(clone)
    return _JIT_KERNELS[key]


def block_size(jit: bool, n: int) -> int:
    """Samples per block: :data:`JIT_BLOCK` compiled, the whole record in Python."""
    return JIT_BLOCK if jit else max(int(n), 1)
