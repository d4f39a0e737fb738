"""Long records read a block at a time: one reader for every command that streams.

A record longer than :data:`LONG_RECORD_SAMPLES` is not loaded whole: the commands that stream
(``identify``, ``validate``, ``bode --data``, ``diagnose``) walk it in aligned ``(start, u, y)``
blocks through :class:`RecordStream`, each block checked like a whole read (finite values, time
steps, channel counts), and read a bounded slice as :class:`~sysdiag.data.IOData` where an
algorithm needs random access (a window after an alarm, a plot).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from sysdiag.artifacts.dataset import CHUNK_SAMPLES, DatasetReader
from sysdiag.data import IOData
from sysdiag.errors import InputDataError

#: Records with more samples than this are streamed; shorter ones are read into memory (the
#: in-memory paths are the reference). 1e6 samples of one input and one output are 16 MB of
#: float64; read whole, a 2e6-sample record took 117-200 MB of traced memory in identify, bode
#: and validate (copies and segments of the record), streamed under 96 MB
#: (tests/perf/test_memory_bounds.py), at no cost in time (ARX at 1e7: 0.94x a numpy script).
LONG_RECORD_SAMPLES = 1_000_000
#: Samples per block of a streamed pass: 2^20, 16 MB of float64 for a SISO pair.
STREAM_BLOCK_SAMPLES = 1 << 20


@dataclass(frozen=True)
class Block:
    """Samples ``start .. start + n - 1`` of a record, with ``lead`` earlier samples before them.

    ``u``/``y`` hold ``lead + n`` rows: the ``lead`` samples that precede ``start`` (fewer at the
    record's beginning) then the block's own ``n``; ``lead`` lets a filter or a lagged regressor
    see the history it needs across the block boundary.
    """

    start: int
    lead: int
    u: np.ndarray
    y: np.ndarray

    @property
    def n(self) -> int:
        """Samples of the block itself (without the lead)."""
        return self.u.shape[0] - self.lead


class RecordStream:
    """A dataset artifact read in blocks.

    Parameters
    ----------
    path : path-like
        A ``.h5``/``.hdf5`` or ``.csv`` dataset written by sysdiag.
    block_samples : int
        Samples per block.
    """

    def __init__(self, path: str | os.PathLike, block_samples: int = STREAM_BLOCK_SAMPLES):
        self.path = path
        self.reader = DatasetReader(path)
        self.block_samples = max(int(block_samples), 1)
        self.ts = self.reader.ts
        self.inputs = list(self.reader.inputs)
        self.outputs = list(self.reader.outputs)
        self.meta = dict(self.reader.meta)
        self._n = self.reader.n_samples
        self._t0 = None if self._n is None else self.reader.t0
        self._means = None

    @property
    def n_samples(self) -> int:
        """Number of samples (a CSV record is counted in one pass the first time)."""
        if self._n is None:
            self._scan()
        return self._n

    @property
    def t0(self) -> float:
        """Time of the first sample in seconds."""
        if self._t0 is None:
            self._scan()
        return self._t0

    def _scan(self) -> None:
        n, t0 = 0, None
        for t, _u, _y in self.reader.iter_chunks(CHUNK_SAMPLES):
            if t0 is None and t.size:
                t0 = float(t[0])
            n += t.size
        if n == 0:
            raise InputDataError(f"{self.path}: the dataset holds no samples")
        self._n, self._t0 = n, t0

    def blocks(self, lead: int = 0) -> Iterator[Block]:
        """The record in blocks of ``block_samples``, each with up to ``lead`` earlier samples."""
        lead = max(int(lead), 0)
        nu, ny = len(self.inputs), len(self.outputs)
        tail_u, tail_y = np.zeros((0, nu)), np.zeros((0, ny))
        start = 0
        for _t, u, y in self.reader.iter_chunks(self.block_samples):
            if not u.shape[0]:
                continue
            bu = np.concatenate([tail_u, u]) if tail_u.shape[0] else u
            by = np.concatenate([tail_y, y]) if tail_y.shape[0] else y
            yield Block(start, tail_u.shape[0], bu, by)
            start += u.shape[0]
            if lead:
                tail_u, tail_y = bu[-lead:].copy(), by[-lead:].copy()
        if start == 0:
            raise InputDataError(f"{self.path}: the dataset holds no samples")
        if self._n is None:
            self._n = start

    def means(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean of every input and output column over the record (one pass, then cached)."""
        if self._means is None:
            su = np.zeros(len(self.inputs))
            sy = np.zeros(len(self.outputs))
            n = 0
            for b in self.blocks():
                su += b.u.sum(axis=0)
                sy += b.y.sum(axis=0)
                n += b.n
            self._means = (su / n, sy / n)
        return self._means

    def digest(self, u_hash=None) -> str:
        """sha256 of the record's ``u`` then ``y`` arrays: :func:`sysdiag.data.data_digest` of
        the whole record, without reading it whole.

        Parameters
        ----------
        u_hash : hashlib object, optional
            A sha256 that already holds every ``u`` byte (fed block by block during a pass, as
            ``b.u[b.lead:]``); then only ``y`` is read again. None: both are read here.
        """
        import hashlib

        h = u_hash
        if h is None:
            h = hashlib.sha256()
            for b in self.blocks():
                h.update(np.ascontiguousarray(b.u).tobytes())
        if self.reader.format == "hdf5":
            import h5py

            with h5py.File(self.reader.path, "r") as f:
                ds = f["y"]
                for start in range(0, ds.shape[0], self.block_samples):
                    h.update(np.ascontiguousarray(ds[start : start + self.block_samples]).data)
        else:
            for b in self.blocks():
                h.update(np.ascontiguousarray(b.y).tobytes())
        return h.hexdigest()

    def read(self, start: int = 0, stop: int | None = None) -> IOData:
        """Samples ``start:stop`` as an in-memory record (checked like a whole read)."""
        n = self.n_samples
        stop = n if stop is None else min(int(stop), n)
        start = max(int(start), 0)
        if stop <= start:
            raise InputDataError(f"{self.path}: samples {start}:{stop} hold no data")
        if self.reader.format == "hdf5":
            import h5py

            with h5py.File(self.reader.path, "r") as f:
                t, u, y = f["time"][start:stop], f["u"][start:stop], f["y"][start:stop]
            self.reader._check_block(t, u, y, start, None)
        else:
            us, ys, k = [], [], 0
            for _t, u, y in self.reader.iter_chunks(self.block_samples):
                lo, hi = max(start - k, 0), min(stop - k, u.shape[0])
                if hi > lo:
                    us.append(u[lo:hi])
                    ys.append(y[lo:hi])
                k += u.shape[0]
                if k >= stop:
                    break
            u, y = np.concatenate(us), np.concatenate(ys)
        return IOData(
            u, y, self.ts, list(self.inputs), list(self.outputs), self.t0 + start * self.ts,
            dict(self.meta),
        )  # fmt: skip


def is_long(path: str | os.PathLike) -> bool:
    """Whether a dataset file holds more than :data:`LONG_RECORD_SAMPLES` samples.

    HDF5 records are sized from their header; CSV records by their file size (a sysdiag CSV row
    takes at least 10 bytes a column), so that no short CSV is read twice.
    """
    reader = DatasetReader(path)
    if reader.n_samples is not None:
        return reader.n_samples > LONG_RECORD_SAMPLES
    columns = 1 + len(reader.inputs) + len(reader.outputs)
    return os.path.getsize(path) > 10 * columns * LONG_RECORD_SAMPLES
