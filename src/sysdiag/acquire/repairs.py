"""Streaming repairs of a recording: NaN interpolation, resampling, mean/trend removal, decimation.

Every stage maps an iterator of ``(t, x)`` blocks (time stamps and an ``(n, k)`` array of all
channels) to another, holding only a block (plus a short carry) at a time, except
:func:`resample_record` which loads the whole record.
"""

from __future__ import annotations

from collections.abc import Iterator

import lazy_loader
from pydantic import Field

from sysdiag.config.base import StrictModel

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

Blocks = Iterator[tuple["np.ndarray", "np.ndarray"]]  # strings: np is loaded on first use
_EMIT = 65536


class RepairConfig(StrictModel):
    """Repairs applied to an imported or streamed record (``acquire.repair``)."""

    remove_mean: bool = False
    detrend: bool = False
    decimate: int = Field(default=1, ge=1)
    resample_ts: float | None = Field(default=None, gt=0, allow_inf_nan=False)


def grid_count(t0: float, t_last: float, ts: float) -> int:
    """Number of points of the grid ``t0 + k*ts`` up to ``t_last`` (at least 1)."""
    return int(np.floor((t_last - t0) / ts + 1e-9)) + 1


def fill_nan(blocks: Blocks) -> Blocks:
    """Replace NaN/inf by linear interpolation in time across block boundaries.

    Leading and trailing non-finite samples take the nearest finite value. A block is held back
    only from the first row a channel cannot resolve yet (its next finite value is still ahead).
    A channel without any finite value stays NaN (the checks reject it before).

    Parameters
    ----------
    blocks : iterator of (t, x)
        Time stamps ``(n,)`` (increasing) and samples ``(n, k)``.

    Yields
    ------
    (t, x)
        The same samples with every non-finite value replaced.
    """
    pend_t = pend_x = None
    last_t = last_v = None
    for t, x in blocks:
        if pend_t is not None and len(pend_t):
            t = np.concatenate([pend_t, t])
            x = np.concatenate([pend_x, x])
        if last_t is None:
            last_t = np.full(x.shape[1], np.nan)
            last_v = np.full(x.shape[1], np.nan)
        fin = np.isfinite(x)
        n = len(t)
        last_idx = np.where(fin.any(axis=0), n - 1 - np.argmax(fin[::-1], axis=0), -1)
        stop = int(last_idx.min()) + 1 if x.shape[1] else n
        if stop > 0:
            yield t[:stop], _interp(t, x, fin, stop, last_t, last_v)
        pend_t, pend_x = t[stop:], x[stop:]
    if pend_t is not None and len(pend_t):
        yield pend_t, _interp(pend_t, pend_x, np.isfinite(pend_x), len(pend_t), last_t, last_v)


def _interp(t, x, fin, stop, last_t, last_v) -> np.ndarray:
    """Rows ``:stop`` of ``x`` with gaps filled; updates the carried last finite points."""
    out = np.array(x[:stop], dtype=float)
    for c in range(x.shape[1]):
        good = fin[:, c]
        if not good[:stop].all():
            tv, vv = t[good], x[good, c]
            if np.isfinite(last_v[c]):
                tv = np.concatenate([[last_t[c]], tv])
                vv = np.concatenate([[last_v[c]], vv])
            bad = ~good[:stop]
            if len(tv):
                out[bad, c] = np.interp(t[:stop][bad], tv, vv)
        seen = np.flatnonzero(good[:stop])
        if len(seen):
            last_t[c], last_v[c] = t[seen[-1]], x[seen[-1], c]
    return out


def resample_uniform(blocks: Blocks, t0: float, ts: float, n_out: int) -> Blocks:
    """Linear interpolation of a non-uniformly sampled stream onto ``t0 + k*ts``, ``k < n_out``.

    Parameters
    ----------
    blocks : iterator of (t, x)
        Increasing time stamps and samples.
    t0, ts : float
        Grid start and step in s.
    n_out : int
        Number of grid points (:func:`grid_count`); exactly that many are yielded.
    """
    k = 0
    prev_t = prev_x = None
    for t, x in blocks:
        if not len(t):
            continue
        if prev_t is not None:
            t = np.concatenate([[prev_t], t])
            x = np.concatenate([prev_x[None, :], x])
        k_hi = min(n_out, int(np.floor((t[-1] - t0) / ts)) + 1)
        if k_hi > k:
            g = t0 + ts * np.arange(k, k_hi, dtype=float)
            yield g, _lerp(g, t, x)
            k = k_hi
        prev_t, prev_x = t[-1], x[-1]
    if k < n_out and prev_t is not None:
        g = t0 + ts * np.arange(k, n_out, dtype=float)
        yield g, np.repeat(prev_x[None, :], len(g), axis=0)


def _lerp(g: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    out = np.empty((len(g), x.shape[1]))
    for c in range(x.shape[1]):
        out[:, c] = np.interp(g, t, x[:, c])
    return out


def resample_record(blocks: Blocks, ts_in: float, ts_out: float) -> Blocks:
    """Resample the whole record onto a uniform grid of step ``ts_out`` (loads it whole).

    When ``ts_out > ts_in``, an order-8 Butterworth low-pass at 80 % of the new Nyquist
    frequency is applied forward and backward (zero phase) first; then cubic-spline
    interpolation evaluates the grid ``t[0] + k*ts_out`` up to the last time stamp.

    Parameters
    ----------
    blocks : iterator of (t, x)
        Uniformly sampled record.
    ts_in, ts_out : float
        Present and wanted sample times in s.
    """
    from scipy.interpolate import CubicSpline
    from scipy.signal import butter, sosfiltfilt

    parts = list(blocks)
    if not parts:
        return
    t = np.concatenate([p[0] for p in parts])
    x = np.concatenate([p[1] for p in parts])
    del parts
    if ts_out > ts_in * (1 + 1e-9) and len(t) > 1:
        sos = butter(8, 0.8 * ts_in / ts_out, output="sos")
        padlen = min(3 * (2 * len(sos) + 1), len(t) - 1)
        x = sosfiltfilt(sos, x, axis=0, padlen=padlen)
    n_out = grid_count(t[0], t[-1], ts_out)
    k = x.shape[1]
    splines = [CubicSpline(t, x[:, c]) for c in range(k)] if len(t) >= 4 else None
    for s in range(0, n_out, _EMIT):
        g = t[0] + ts_out * np.arange(s, min(s + _EMIT, n_out), dtype=float)
        if splines is None:
            yield g, _lerp(g, t, x)
        else:
            yield g, np.column_stack([sp(g) for sp in splines]).reshape(len(g), k)


class TrendFit:
    """Whole-record mean (and least-squares line over the sample index) accumulated by blocks.

    Parameters
    ----------
    n : int
        Number of samples the record will have.
    k : int
        Number of channels.
    linear : bool
        Fit a line (detrend) rather than only the mean.
    """

    def __init__(self, n: int, k: int, linear: bool):
        self.n, self.linear = int(n), linear
        self.kc = (self.n - 1) / 2.0
        self.s = np.zeros(k)
        self.sk = np.zeros(k)
        self.seen = 0

    def feed(self, x: np.ndarray) -> None:
        """Add a block of samples (in record order)."""
        kk = np.arange(self.seen, self.seen + len(x), dtype=float) - self.kc
        self.s += x.sum(axis=0)
        if self.linear:
            self.sk += (kk[:, None] * x).sum(axis=0)
        self.seen += len(x)

    def coefficients(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean and slope per sample of each channel (slope 0 unless ``linear``)."""
        n = max(self.seen, 1)
        mean = self.s / n
        denom = n * (n * n - 1) / 12.0
        sk = self.sk + (self.kc - (n - 1) / 2.0) * self.s
        slope = sk / denom if self.linear and denom > 0 else np.zeros_like(mean)
        return mean, slope

    def apply(self, blocks: Blocks) -> Blocks:
        """Subtract the fitted mean (and line) from a stream of the same record."""
        mean, slope = self.coefficients()
        kc = (self.seen - 1) / 2.0
        idx = 0
        for t, x in blocks:
            kk = np.arange(idx, idx + len(x), dtype=float) - kc
            yield t, x - mean - kk[:, None] * slope
            idx += len(x)


def decimation_filter(q: int) -> np.ndarray:
    """Anti-alias low-pass of :func:`scipy.signal.decimate`: Chebyshev I, order 8, 0.05 dB,
    cut-off at 0.8/q of the Nyquist frequency, as second-order sections."""
    from scipy.signal import cheby1

    return cheby1(8, 0.05, 0.8 / q, output="sos")


def decimate_blocks(blocks: Blocks, q: int) -> Blocks:
    """Low-pass (causal, :func:`scipy.signal.sosfilt` with carried state) and keep every q-th.

    The filter starts in steady state at the first sample (``sosfilt_zi * x[0]``), so the result
    equals ``sosfilt(sos, x, axis=0, zi=sosfilt_zi(sos)[:, :, None] * x[0])[::q]`` on the whole
    record, whatever the block boundaries. The same filter on every channel keeps the
    input/output relation. Time stamps are those of the kept samples.

    Parameters
    ----------
    blocks : iterator of (t, x)
        Uniformly sampled record.
    q : int
        Decimation factor.
    """
    from scipy.signal import sosfilt, sosfilt_zi

    sos = decimation_filter(q)
    zi = None
    idx = 0
    for t, x in blocks:
        if not len(t):
            continue
        if zi is None:
            zi = sosfilt_zi(sos)[:, :, None] * x[0][None, None, :]
        y, zi = sosfilt(sos, x, axis=0, zi=zi)
        first = (-idx) % q
        yield t[first::q], y[first::q]
        idx += len(t)
