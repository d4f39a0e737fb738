"""Passes over long records: aligned blocks of every estimation record, the pooled levels, and
lagged moments accumulated block by block.

A streamed estimator never holds a record: it walks the records' blocks once per pass (a
block source such as :class:`sysdiag.artifacts.stream.RecordStream`, which the runner opens: the
core does not import the artifact layer) and keeps only sums whose size
does not depend on the record length. The first pass (:func:`moment_pass`) accumulates the
lagged cross-products of the raw channels shifted by a provisional level (the mean of each
record's first block), their window sums and the records' raw sums; the pooled means then
correct the products exactly (:meth:`LaggedMoments.gram`), so that one pass gives both the
means the model stores as offsets and the Gram matrix of the centred data. The provisional
shift keeps the correction well conditioned whatever the signals' levels (a level of 1e3 on a
signal of unit variance costs nothing).

Channel order everywhere: the outputs ``y_1 .. y_ny`` then the inputs ``u_1 .. u_nu``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Sequence
from typing import Any, Protocol

import numpy as np

from sysdiag.data import same_ts
from sysdiag.errors import InputDataError
from sysdiag.identify.kernels import use_jit
from sysdiag.identify.regressors import gram_from_products, lag_products

#: A column ``sign * x_channel(t - lag)`` of a regressor or Jacobian.
Column = tuple[int, int, float]
#: Records (all together) from which the passes use the compiled lag-product kernel. Per
#: block the plain-Python kernel is a few BLAS dot products (ARX(10,10,1): 3-9 ms a block of
#: 2^18 samples on one thread, the compiled one 2.4 ms), while loading the compiled kernel
#: costs about 1.2 s a process: it pays off only beyond some 1e8 samples.
STREAM_JIT_MIN_SAMPLES = 100_000_000


def stream_jit(n_samples: int) -> bool:
    """Whether the passes over `n_samples` samples use the compiled kernels."""
    return n_samples >= STREAM_JIT_MIN_SAMPLES and use_jit(None)


class BlockSource(Protocol):
    """What a streamed estimator reads a record through (:class:`~sysdiag.artifacts.stream.
    RecordStream` is one): channels, sample time, length, blocks with a lead, digest."""

    path: Any
    inputs: list
    outputs: list
    ts: float
    block_samples: int

    @property
    def n_samples(self) -> int: ...

    def blocks(self, lead: int = 0) -> Iterator[Any]: ...

    def digest(self, u_hash=None) -> str: ...


class StreamedRecords:
    """The estimation records of one streamed fit, one block source per record.

    Parameters
    ----------
    sources : sequence of BlockSource
        The records (several: a multi-experiment fit, rows never straddling two records);
        each block has ``start``, ``lead``, ``n``, ``u`` and ``y`` (the ``lead`` samples before
        ``start`` first).

    Attributes
    ----------
    levels : tuple of ndarray or None
        ``(u0, y0)`` removed from every block by :meth:`centred` (set after the first pass:
        the pooled means, or zeros for a model of the absolute signals).
    passes : int
        Passes over the records made so far.
    """

    def __init__(self, sources: Sequence[BlockSource]):
        if not sources:
            raise InputDataError("no dataset given")
        self.streams = list(sources)
        first = self.streams[0]
        self.inputs, self.outputs, self.ts = list(first.inputs), list(first.outputs), first.ts
        self.nu, self.ny = len(self.inputs), len(self.outputs)
        for k, s in enumerate(self.streams):
            if not s.inputs:
                raise InputDataError(f"dataset {k + 1}: has no input channel to identify from")
            if not s.outputs:
                raise InputDataError(f"dataset {k + 1}: has no output channel to identify")
            if (len(s.inputs), len(s.outputs)) != (self.nu, self.ny) or not same_ts(s.ts, self.ts):
                raise InputDataError(
                    f"dataset {k + 1} ({s.path}): {len(s.inputs)} input(s), "
                    f"{len(s.outputs)} output(s) and ts = {s.ts:g} s differ from dataset 1's "
                    f"({self.nu}, {self.ny}, ts = {self.ts:g} s)"
                )
        self.levels: tuple[np.ndarray, np.ndarray] | None = None
        self.passes = 0

    @property
    def lengths(self) -> list[int]:
        """Samples of every record."""
        return [s.n_samples for s in self.streams]

    @property
    def block_samples(self) -> int:
        """Samples per block."""
        return self.streams[0].block_samples

    def blocks(self, lead: int = 0) -> Iterator[tuple[int, Any]]:
        """``(record index, block)`` over every record in turn (one pass)."""
        self.passes += 1
        for r, stream in enumerate(self.streams):
            for block in stream.blocks(lead=lead):
                yield r, block

    def centred(self, block) -> tuple[np.ndarray, np.ndarray]:
        """The block's ``u``, ``y`` (lead included) less :attr:`levels`."""
        u0, y0 = self.levels
        return block.u - u0, block.y - y0


def first_row(block_start: int, lead: int, n_start: int) -> int:
    """Block-local index of the first regression row ``t >= n_start`` of a block whose row 0 is
    sample ``block_start - lead``."""
    return max(lead, n_start - (block_start - lead))


class LaggedMoments:
    """Lagged cross-products and window sums of a few channels, accumulated block by block.

    Parameters
    ----------
    ch, lag : array_like of int
        Channel and lag of every column the moments will serve (their union: per channel the
        lags from its smallest to its largest are kept).
    n_channels : int
        Channels of the blocks.
    jit : bool
        Compiled lag-product kernel.
    """

    def __init__(self, ch, lag, n_channels: int, jit: bool):
        self.ch = np.asarray(ch, dtype=np.int64)
        self.lag = np.asarray(lag, dtype=np.int64)
        self.jit = bool(jit)
        size = int(self.lag.max()) + 1 if self.lag.size else 1
        self.products = np.zeros((n_channels, n_channels, size, size))
        self.sums = np.zeros((n_channels, size))
        self.rows = 0
        self._lags = {
            int(c): range(int(self.lag[self.ch == c].min()), int(self.lag[self.ch == c].max()) + 1)
            for c in np.unique(self.ch)
        }

    def add(self, chans: tuple[np.ndarray, ...], n0: int) -> None:
        """Add the rows ``n0 <= t < n`` of one block (``n0`` at least the largest lag)."""
        n = chans[0].shape[0]
        if n <= n0:
            return
        self.products += lag_products([chans], self.ch, self.lag, int(n0), self.jit)
        for c, lags in self._lags.items():
            x = chans[c]
            for k in lags:
                self.sums[c, k] += float(np.sum(x[n0 - k : n - k]))
        self.rows += n - n0

    def gram(self, left: Sequence[Column], right: Sequence[Column], delta=None) -> np.ndarray:
        """``sum_t l(t) r(t)^T`` of the columns, of the channels less ``delta`` (per channel)."""
        lc, rc = _as_arrays(left), _as_arrays(right)
        g = gram_from_products(self.products, lc, rc)
        if delta is None:
            return g
        delta = np.asarray(delta, dtype=float)
        a_l, w_l = lc[2] * delta[lc[0]], lc[2] * self.sums[lc[0], lc[1]]
        a_r, w_r = rc[2] * delta[rc[0]], rc[2] * self.sums[rc[0], rc[1]]
        return (
            g
            - a_l[:, None] * w_r[None, :]
            - w_l[:, None] * a_r[None, :]
            + self.rows * a_l[:, None] * a_r[None, :]
        )

    def column_sums(self, cols: Sequence[Column], delta=None) -> np.ndarray:
        """``sum_t c(t)`` of every column, of the channels less ``delta``."""
        c = _as_arrays(cols)
        s = self.sums[c[0], c[1]]
        if delta is not None:
            s = s - self.rows * np.asarray(delta, dtype=float)[c[0]]
        return c[2] * s


def _as_arrays(cols: Sequence[Column]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return (
        np.array([c[0] for c in cols], dtype=np.int64),
        np.array([c[1] for c in cols], dtype=np.int64),
        np.array([c[2] for c in cols], dtype=float),
    )


class FirstPass:
    """What :func:`moment_pass` gathers: per record its moments, shift, raw sums and digest."""

    def __init__(self, moments, shifts, raw_sums, counts, digests):
        self.moments: list[LaggedMoments] = moments
        self.shifts: list[np.ndarray] = shifts
        self.raw_sums: list[np.ndarray] = raw_sums
        self.counts: list[int] = counts
        self.digests: list[str] = digests

    def pooled_means(self) -> np.ndarray:
        """Sample-weighted means of every channel over all records (outputs first)."""
        return sum(self.raw_sums) / sum(self.counts)

    def deltas(self, levels: np.ndarray) -> list[np.ndarray]:
        """Per record ``levels - shift``: the correction from the shifted to the centred data."""
        return [levels - s for s in self.shifts]


def moment_pass(records: StreamedRecords, ch, lag, n_start: int, digest: bool = True) -> FirstPass:
    """One pass: lagged moments of the shifted raw channels, raw sums, and the data digests.

    Parameters
    ----------
    records : StreamedRecords
        The records.
    ch, lag : array_like of int
        Columns the moments must serve (channels: the outputs, then the inputs).
    n_start : int
        First row of each record (at least the largest lag).
    digest : bool
        Also compute every record's :func:`sysdiag.data.data_digest` (``u`` hashed during the
        pass, ``y`` read again alone).

    Returns
    -------
    FirstPass
    """
    nr = len(records.streams)
    nch = records.ny + records.nu
    jit = stream_jit(sum(records.lengths))
    moments = [LaggedMoments(ch, lag, nch, jit) for _ in range(nr)]
    shifts: list = [None] * nr
    raw = [np.zeros(nch) for _ in range(nr)]
    counts = [0] * nr
    hashes = [hashlib.sha256() for _ in range(nr)]
    for r, b in records.blocks(lead=n_start):
        own_u, own_y = b.u[b.lead :], b.y[b.lead :]
        if shifts[r] is None:
            shifts[r] = np.concatenate([own_y.mean(axis=0), own_u.mean(axis=0)])
        if digest:
            hashes[r].update(np.ascontiguousarray(own_u).data)
        raw[r] += np.concatenate([own_y.sum(axis=0), own_u.sum(axis=0)])
        counts[r] += b.n
        cols = [*(b.y[:, i] for i in range(records.ny)), *(b.u[:, j] for j in range(records.nu))]
        chans = tuple(np.subtract(x, c) for x, c in zip(cols, shifts[r], strict=True))
        moments[r].add(chans, first_row(b.start, b.lead, n_start))
    digests = [s.digest(h) for s, h in zip(records.streams, hashes, strict=True)] if digest else []
    return FirstPass(moments, shifts, raw, counts, digests)
