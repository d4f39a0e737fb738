"""Welch spectra, H1/H2/Hv and coherence of long records, accumulated block by block.

A record longer than :data:`sysdiag.artifacts.stream.LONG_RECORD_SAMPLES` is never loaded: its
blocks (a :class:`~sysdiag.artifacts.stream.RecordStream`, or anything with its ``blocks()``,
``n_samples``, ``inputs``, ``outputs``, ``ts`` and ``path``) feed a :class:`WelchAccumulator`,
which transforms every complete segment of the samples it holds and keeps the last
``nperseg - step`` samples (one segment less its step: the start of the segment that straddles
the next block boundary) for the next block. The segments, their order and the kernels are
those of :func:`sysdiag.frequency.spectra.welch_spectra`, so the streamed spectral matrices
equal the in-memory ones to rounding (the tests hold them to 1e-12 relative, and to
``scipy.signal.csd``/``welch``/``coherence``); memory is one block, one tail and the spectral
sums, whatever the record's length.

Default segment of a long record
--------------------------------
The in-memory default segment is ``N / 4.5`` samples (lengthened for the modes): on 1e8
samples a 22-million-sample segment, whose transform alone is 350 MB a channel and whose
0.00005 Hz resolution nobody asks of a day-long record. A long record's default is that of a
record of :data:`STREAM_SEGMENT_BASIS` samples (the longest record read into memory), the same
rule on the capped length: its resolution stops improving past that length while the averages
(and so the coherence and the random-error band) keep growing with the record.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sysdiag.errors import ConfigError, InputDataError
from sysdiag.frequency.response import DEFAULT_CONFIDENCE, FrequencyResponse
from sysdiag.frequency.spectra import (
    JIT_MAX_NPERSEG,
    JIT_MIN_SEGMENTS,
    SpectralMatrices,
    _segment_sums,
    _window,
    spectral_sums_matrices,
    welch_matrices,
    welch_settings,
)

#: A long record's default Welch segment is the default of a record of this many samples: the
#: longest record read into memory (``sysdiag.artifacts.stream.LONG_RECORD_SAMPLES``, which this
#: core module may not import; a test checks that the two agree).
STREAM_SEGMENT_BASIS = 1_000_000
#: Samples per block read for the spectra: the segment sums' buffers, not the blocks, are then
#: most of the memory (2^18 samples: 4 MB a channel).
SPECTRA_BLOCK_SAMPLES = 1 << 16
#: The methods that stream (the Welch ones); etfe, spa, periodic and impact need the record.
STREAMED_METHODS = ("h1", "h2", "hv")


class WelchAccumulator:
    """Welch segment sums of one record fed as consecutive blocks of samples.

    Parameters
    ----------
    n_channels : int
        Channels of every block (inputs first, then outputs, as :func:`welch_spectra`).
    window : str, tuple or ndarray
        Welch window (``scipy.signal.get_window`` specification or ``nperseg`` samples).
    nperseg, noverlap : int
        Segment length and overlap in samples (checked by the caller).
    detrend : {"constant", "linear", False}
        Per-segment detrending.
    jit : bool, optional
        Compiled or plain kernels; default compiled from :data:`JIT_MIN_SEGMENTS` channel
        segments of at most :data:`JIT_MAX_NPERSEG` samples over the ``n_samples`` of the record
        (otherwise each block's share would decide).
    n_samples : int, optional
        Length of the record (for the default of ``jit``).
    """

    def __init__(
        self,
        n_channels: int,
        window,
        nperseg: int,
        noverlap: int,
        detrend="constant",
        jit: bool | None = None,
        n_samples: int | None = None,
    ):
        self.window = _window(window, int(nperseg))
        self.nperseg = int(nperseg)
        self.step = self.nperseg - int(noverlap)
        self.detrend = detrend
        if jit is None and n_samples is not None:  # decided once for the record
            segments = max((int(n_samples) - self.nperseg) // self.step + 1, 0)
            few = segments * n_channels < JIT_MIN_SEGMENTS
            if few or self.nperseg > JIT_MAX_NPERSEG:
                jit = False
            else:  # every block on the same kernels, however few segments it holds
                from sysdiag.identify.kernels import use_jit

                jit = use_jit(None)
        self.jit = jit
        self._acc = np.zeros((n_channels, n_channels, self.nperseg // 2 + 1), dtype=complex)
        self.n_channels = n_channels
        self.n_segments = 0
        self._tail = np.zeros((n_channels, 0))
        self._pending: list[list[np.ndarray]] = []
        self._n_pending = 0

    def update(self, x: np.ndarray) -> None:
        """Add the next samples, shape (channels, n), right after the previous ones."""
        self._add([x])

    def update_block(self, u: np.ndarray, y: np.ndarray) -> None:
        """Add a block's ``u`` (n, nu) and ``y`` (n, ny): channels ``u`` then ``y``."""
        self._add([u.T, y.T])

    def _add(self, rows: list[np.ndarray]) -> None:
        # Blocks wait until a segment is complete; then one copy into a contiguous buffer: the
        # tail, then the waiting samples of every channel.
        self._pending.append([np.asarray(r, dtype=float) for r in rows])
        self._n_pending += rows[0].shape[1]
        n_tail = self._tail.shape[1]
        if n_tail + self._n_pending < self.nperseg:
            return
        buf = np.empty((self.n_channels, n_tail + self._n_pending))
        buf[:, :n_tail] = self._tail
        t = n_tail
        for parts in self._pending:
            c = 0
            for r in parts:
                buf[c : c + r.shape[0], t : t + r.shape[1]] = r
                c += r.shape[0]
            t += parts[0].shape[1]
        self._pending, self._n_pending = [], 0
        k = (buf.shape[1] - self.nperseg) // self.step + 1
        # _segment_sums cuts the same k segments from the contiguous buffer
        _segment_sums(buf, self.window, self.step, self.detrend, self.jit, self._acc)
        self.n_segments += k
        self._tail = buf[:, k * self.step :].copy()

    def auto_sums(self) -> np.ndarray:
        """``sum_k |X_k|^2`` of every channel so far, shape (nperseg // 2, channels), 0 Hz
        dropped (the diagonal of :attr:`sums`, without the cross terms' copy)."""
        return np.real(np.diagonal(self._acc, axis1=0, axis2=1))[1:].copy()

    @property
    def sums(self) -> np.ndarray:
        """``sum_k X_k conj(X_k)^T`` so far, shape (nperseg // 2, channels, channels), 0 Hz
        dropped (as :func:`~sysdiag.frequency.spectra._segment_sums` returns them)."""
        return spectral_sums_matrices(self._acc.copy())


def stream_lengths(streams: Sequence) -> list[int]:
    """Samples of each record."""
    return [s.n_samples for s in streams]


def default_stream_segment(
    streams: Sequence, window="hann", bandwidths_hz: Sequence[float] = ()
) -> tuple[int, int, str]:
    """Default ``(nperseg, noverlap, basis)`` of long records: the in-memory default
    (:func:`~sysdiag.frequency.resolution.default_welch_segment`) for the records' lengths
    capped at :data:`STREAM_SEGMENT_BASIS` (see the module docstring)."""
    from sysdiag.frequency.resolution import default_welch_segment

    lengths = [min(n, STREAM_SEGMENT_BASIS) for n in stream_lengths(streams)]
    n_inputs = len(streams[0].inputs)
    return default_welch_segment(lengths, streams[0].ts, window, bandwidths_hz, n_inputs)


def streamed_welch_spectra(
    streams: Sequence,
    window="hann",
    nperseg: int | None = None,
    noverlap: int | None = None,
    detrend="constant",
    jit: bool | None = None,
) -> SpectralMatrices:
    """:func:`~sysdiag.frequency.spectra.welch_spectra` of records read block by block.

    Parameters
    ----------
    streams : sequence of RecordStream
        Records with the same channels and sample time (checked as the in-memory path does).
    window, nperseg, noverlap, detrend : optional
        As :func:`welch_spectra`; the default segment is :func:`default_stream_segment`'s
        record-based one.
    jit : bool, optional
        Compiled or plain kernels (default: :class:`WelchAccumulator`'s).

    Returns
    -------
    SpectralMatrices
        Equal to ``welch_spectra`` of the records read whole (to rounding).
    """
    streams = _checked(streams)
    n_min = min(stream_lengths(streams))
    if nperseg is None:
        nperseg, noverlap_default, _ = default_stream_segment(streams, window)
        noverlap = noverlap_default if noverlap is None else noverlap
    nperseg, noverlap = welch_settings(n_min, nperseg, noverlap)
    sums, counts, w = 0.0, [], None
    nu = len(streams[0].inputs)
    for stream in streams:
        acc = None
        for block in stream.blocks():
            if acc is None:
                n_ch = block.u.shape[1] + block.y.shape[1]
                acc = WelchAccumulator(
                    n_ch, window, nperseg, noverlap, detrend, jit, stream.n_samples
                )
            acc.update_block(block.u, block.y)  # the reader checked the block (finite, time steps)
        sums = sums + acc.sums
        counts.append(acc.n_segments)
        w = acc.window
    settings = (window, nperseg, noverlap, detrend)
    return welch_matrices(sums, counts, nu, streams[0].ts, w, settings)


def streamed_spectral_estimate(
    streams: Sequence,
    method: str = "h1",
    window="hann",
    nperseg: int | None = None,
    noverlap: int | None = None,
    detrend="constant",
    confidence: float = DEFAULT_CONFIDENCE,
    bandwidths_hz: Sequence[float] = (),
) -> FrequencyResponse:
    """:func:`~sysdiag.frequency.spectral.spectral_estimate` (h1, h2, hv) of long records.

    Parameters
    ----------
    streams : sequence of RecordStream
        One or several records, averaged together.
    method : {"h1", "h2", "hv"}
        The Welch estimates (the others need the whole record: a ConfigError).
    window, nperseg, noverlap, detrend, confidence, bandwidths_hz : optional
        As ``spectral_estimate``; the default segment is :func:`default_stream_segment`.

    Returns
    -------
    FrequencyResponse
        As ``spectral_estimate``; ``info["streamed"] = True``.

    Raises
    ------
    ConfigError
        A method that does not stream, bad settings.
    """
    from sysdiag.frequency.spectral import frf_from_spectra

    if method not in STREAMED_METHODS:
        raise ConfigError(
            f"the {method} estimate needs the whole record, and this one is long enough to be "
            "read block by block",
            hint=f"use one of {', '.join(STREAMED_METHODS)}, or a shorter record",
        )
    streams = _checked(streams)
    setting_from = "given"
    if nperseg is None:
        by_name = isinstance(window, str | tuple)
        nperseg, overlap, setting_from = default_stream_segment(
            streams, window, bandwidths_hz if by_name else ()
        )
        noverlap = overlap if noverlap is None else noverlap
    sp = streamed_welch_spectra(streams, window, nperseg, noverlap, detrend)
    sp.info["setting_from"] = setting_from
    sp.info["streamed"] = True
    first = streams[0]
    return frf_from_spectra(
        sp,
        method,
        inputs=[c.column for c in first.inputs],
        outputs=[c.column for c in first.outputs],
        confidence=confidence,
        ts=float(first.ts),
    )


def _checked(streams: Sequence) -> list:
    """The records' channel counts and sample times agree (as ``as_record_list``)."""
    from sysdiag.data import same_ts

    streams = list(streams)
    if not streams:
        raise InputDataError("no data record given")
    first = streams[0]
    if not first.inputs or not first.outputs:
        raise InputDataError("a frequency response needs at least one input and one output")
    for k, s in enumerate(streams[1:], 2):
        if (len(s.inputs), len(s.outputs)) != (len(first.inputs), len(first.outputs)):
            raise InputDataError(
                f"record {k} has {len(s.inputs)} inputs and {len(s.outputs)} outputs, "
                f"record 1 {len(first.inputs)} and {len(first.outputs)}"
            )
        if not same_ts(s.ts, first.ts):
            raise InputDataError(f"record {k}: sample time {s.ts} s differs from {first.ts} s")
    return streams
