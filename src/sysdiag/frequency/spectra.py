"""Averaged spectral matrices from data: Welch segments, whole-record periodograms (ETFE) and
Blackman-Tukey lag-window estimates (spa); see :mod:`sysdiag.frequency.spectral` for the
conventions and the estimates built on them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sysdiag.data import IOData, check_records
from sysdiag.errors import ConfigError, InputDataError
from sysdiag.frequency.response import check_frequencies

DETRENDS = ("constant", "linear", False, None)
#: MATLAB ``tfestimate``-like default segment: 8 segments with 50 % overlap, ``N / 4.5``.
DEFAULT_SEGMENTS_FACTOR = 4.5
MIN_NPERSEG = 8
#: MATLAB ``spa`` defaults: lag ``min(N / 10, 30)`` and 128 frequencies.
SPA_MAX_LAG = 30
SPA_LAG_FRACTION = 0.1
SPA_N_FREQ = 128
#: Samples per block of Welch segments transformed at once (bounds the memory: 16 MB of
#: segments and 16 MB of their transforms).
BLOCK_ELEMENTS = 1 << 21
#: Fewest channel segments (segments times channels) for which the Welch kernels are compiled
#: by default: the plain kernels cost about 11 us of numpy calls per channel segment, so below
#: this many they finish before numba has been imported and its cached code loaded (~0.6 s).
JIT_MIN_SEGMENTS = 50_000
#: Longest segment for which the kernels are compiled by default: on longer ones the compiled
#: loops are slower than numpy's (2e6 samples in 8192-sample segments: 1.1 s against 0.15 s).
JIT_MAX_NPERSEG = 4096


@dataclass
class SpectralMatrices:
    """Averaged spectral matrices on a frequency grid (one-sided densities, 0 Hz excluded).

    Attributes
    ----------
    freq_hz : ndarray, shape (n,)
    suu : ndarray, shape (n, nu, nu)
        ``E[U_a conj(U_b)]``.
    syu : ndarray, shape (n, ny, nu)
        ``E[Y_i conj(U_j)]``.
    syy : ndarray, shape (n, ny, ny)
        ``E[Y_a conj(Y_b)]``.
    n_d : ndarray, shape (n,)
        Effective number of independent averages at each frequency.
    info : dict
        How the spectra were formed.
    """

    freq_hz: np.ndarray
    suu: np.ndarray
    syu: np.ndarray
    syy: np.ndarray
    n_d: np.ndarray
    info: dict


def as_record_list(data: IOData | Sequence[IOData]) -> list[IOData]:
    """One or several records as a list, checked for equal channels and sample time.

    Raises
    ------
    InputDataError
        No record, no input or output channel, different channel counts or sample times
        (:func:`sysdiag.data.check_records`, records numbered from 1), non-finite samples.
    """
    records = [data] if isinstance(data, IOData) else list(data)
    if not records:
        raise InputDataError("no data record given")
    if records[0].u.shape[1] == 0 or records[0].y.shape[1] == 0:
        raise InputDataError("a frequency response needs at least one input and one output")
    check_records(records)
    for k, r in enumerate(records, 1):
        if not (np.all(np.isfinite(r.u)) and np.all(np.isfinite(r.y))):
            raise InputDataError(f"record {k}: contains NaN or infinite samples")
    return records


def _detrend(x: np.ndarray, detrend, axis: int) -> np.ndarray:
    if detrend not in DETRENDS:
        raise ConfigError(f"unknown detrend {detrend!r}", hint="use 'constant', 'linear' or false")
    if not detrend:
        return x
    from scipy import signal

    return signal.detrend(x, axis=axis, type=detrend)


def _window(window, nperseg: int) -> np.ndarray:
    if isinstance(window, np.ndarray | list):
        w = np.asarray(window, dtype=float)
        if w.shape != (nperseg,):
            raise ConfigError(f"window array has {w.size} samples, the segment {nperseg}")
        return w
    if window == "hann" and nperseg > 1:
        return periodic_hann(nperseg)
    from scipy import signal

    try:
        return signal.get_window(window, nperseg)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"unknown window {window!r}: {exc}") from exc


def periodic_hann(n: int) -> np.ndarray:
    """``scipy.signal.get_window("hann", n)`` (the periodic Hann window), bit for bit, without
    importing ``scipy.signal`` (a second of a short command's start): the same cosine sum over
    the same ``linspace`` as ``scipy.signal.windows.general_cosine``."""
    fac = np.linspace(-np.pi, np.pi, n + 1)
    w = np.zeros(n + 1)
    w += 0.5 * np.cos(0 * fac)
    w += 0.5 * np.cos(fac)
    return w[:-1]


def _density_scale(freq_bins: int, nperseg: int, fs: float, w: np.ndarray) -> np.ndarray:
    """One-sided density scaling of ``X conj(X)`` per rfft bin (as ``scipy.signal.welch``)."""
    scale = np.full(freq_bins, 2.0 / (fs * np.sum(w**2)))
    scale[0] /= 2.0
    if nperseg % 2 == 0:
        scale[-1] /= 2.0
    return scale


def welch_spectra(
    data: IOData | Sequence[IOData],
    window="hann",
    nperseg: int | None = None,
    noverlap: int | None = None,
    detrend="constant",
) -> SpectralMatrices:
    """Welch-averaged spectral matrices over the segments of one or several records.

    Parameters
    ----------
    data : IOData or sequence of IOData
        Records with the same channels and sample time.
    window : str, tuple or ndarray, optional
        ``scipy.signal.get_window`` specification or an array of ``nperseg`` samples.
    nperseg : int, optional
        Segment length; default ``floor(N / 4.5)`` of the shortest record (8 segments at 50 %
        overlap).
    noverlap : int, optional
        Overlap in samples; default ``nperseg // 2``.
    detrend : {"constant", "linear", False}, optional
        Detrending of each segment.

    Returns
    -------
    SpectralMatrices
        Equal to ``scipy.signal.csd(..., scaling="density")`` for one record; ``info`` holds
        ``window, nperseg, noverlap, n_segments, n_records, detrend, resolution_hz``.

    Raises
    ------
    ConfigError
        Segment longer than a record or too short, overlap not below the segment, bad window.
    """
    records = as_record_list(data)
    n_min = min(r.n_samples for r in records)
    nperseg, noverlap = welch_settings(n_min, nperseg, noverlap)
    step = nperseg - noverlap
    w = _window(window, nperseg)
    sums, counts = 0.0, []
    for r in records:
        s, k = _segment_sums(np.concatenate([r.u.T, r.y.T]), w, step, detrend)
        sums = sums + s
        counts.append(k)
    settings = (window, nperseg, noverlap, detrend)
    return welch_matrices(sums, counts, records[0].u.shape[1], records[0].ts, w, settings)


def welch_settings(n_min: int, nperseg: int | None, noverlap: int | None) -> tuple[int, int]:
    """Checked ``(nperseg, noverlap)`` of :func:`welch_spectra` for a shortest record of
    ``n_min`` samples (defaults ``floor(n_min / 4.5)`` and ``nperseg // 2``).

    Raises
    ------
    ConfigError
        Segment longer than the record or shorter than :data:`MIN_NPERSEG`, overlap not below
        the segment.
    """
    nperseg = int(n_min // DEFAULT_SEGMENTS_FACTOR) if nperseg is None else int(nperseg)
    if not MIN_NPERSEG <= nperseg <= n_min:
        raise ConfigError(
            f"nperseg = {nperseg} must be between {MIN_NPERSEG} and the record length {n_min}"
        )
    noverlap = nperseg // 2 if noverlap is None else int(noverlap)
    if not 0 <= noverlap < nperseg:
        raise ConfigError(f"noverlap = {noverlap} must be in [0, nperseg = {nperseg})")
    return nperseg, noverlap


def welch_matrices(
    sums: np.ndarray, counts: list[int], nu: int, ts: float, w: np.ndarray, settings: tuple
) -> SpectralMatrices:
    """:class:`SpectralMatrices` from the segment sums of :func:`_segment_sums` added over
    records (``counts``: segments of each record; ``settings``: ``(window, nperseg, noverlap,
    detrend)``); the one finishing step of the in-memory and the streamed Welch estimates."""
    window, nperseg, noverlap, detrend = settings
    fs = 1.0 / ts
    step = nperseg - noverlap
    n_seg = int(sum(counts))
    n_eff = float(sum(_welch_dof(w, step, k) for k in counts))
    scale = _density_scale(nperseg // 2 + 1, nperseg, fs, w)[1:] / n_seg
    s = sums * scale[:, None, None]
    freq = np.fft.rfftfreq(nperseg, 1.0 / fs)[1:]
    info = {
        "window": window if isinstance(window, str | tuple) else "array",
        "nperseg": nperseg,
        "noverlap": noverlap,
        "n_segments": n_seg,
        "n_records": len(counts),
        "detrend": detrend or False,
        "resolution_hz": fs / nperseg,
    }
    return SpectralMatrices(
        freq, s[:, :nu, :nu], s[:, nu:, :nu], s[:, nu:, nu:], np.full(freq.shape, n_eff), info
    )


def _segment_sums(
    x: np.ndarray,
    w: np.ndarray,
    step: int,
    detrend,
    jit: bool | None = None,
    acc: np.ndarray | None = None,
) -> tuple[np.ndarray, int]:
    """``sum_k X_k conj(X_k)^T`` over the windowed segments of one record (0 Hz dropped),
    in blocks of about ``BLOCK_ELEMENTS`` samples, and the number of segments.

    ``x`` holds the channels first, shape (channels, N). ``jit``: compiled or plain kernels
    (default :func:`_spectra_kernels`'s choice for the segments). Given ``acc`` (shape
    (channels, channels, nperseg // 2 + 1), complex), the upper triangle is accumulated into it
    and returned as it is (a stream adds block after block; :func:`spectral_sums_matrices`
    finishes it).

    One pass: per block, the segments are detrended and windowed into one buffer
    (:func:`windowed_segments_kernel`), transformed (one real FFT per channel and segment) and
    every cross-product of the spectral matrix accumulated (:func:`spectral_sums_kernel`);
    both kernels are compiled when numba is importable. A linear detrend goes through
    ``scipy.signal.detrend`` instead of the first kernel.
    """
    nperseg = w.size
    n_ch, n = x.shape
    k_total = (n - nperseg) // step + 1
    per_block = max(1, BLOCK_ELEMENTS // (nperseg * n_ch))
    xt = np.ascontiguousarray(x, dtype=float)  # every segment contiguous
    windowed, sums_kernel = _spectra_kernels(jit, k_total * n_ch, xt.size, nperseg)
    given = acc is not None
    if not given:
        acc = np.zeros((n_ch, n_ch, nperseg // 2 + 1), dtype=complex)
    buf = np.empty((n_ch, min(per_block, k_total), nperseg))
    spec = np.empty((n_ch, buf.shape[1], nperseg // 2 + 1), dtype=complex)
    w = np.ascontiguousarray(w, dtype=float)
    for k0 in range(0, k_total, per_block):
        kb = min(per_block, k_total - k0)
        seg = buf[:, :kb]
        if detrend == "linear":
            view = np.lib.stride_tricks.sliding_window_view(xt, nperseg, axis=1)[:, ::step]
            seg[...] = _detrend(view[:, k0 : k0 + kb], detrend, axis=-1) * w
        else:
            windowed(xt, k0 * step, step, w, bool(detrend), seg)
        sums_kernel(np.fft.rfft(seg, axis=-1, out=spec[:, :kb]), acc)
    if given:
        return acc, k_total
    return spectral_sums_matrices(acc), k_total


def spectral_sums_matrices(acc: np.ndarray) -> np.ndarray:
    """The upper triangle ``acc[a, b, f]`` (``a <= b``) of :func:`_segment_sums` as the full
    matrices, shape (bins - 1, channels, channels), 0 Hz dropped (``acc`` is completed in
    place)."""
    n_ch = acc.shape[0]
    for a in range(n_ch):
        for b in range(a + 1, n_ch):
            acc[b, a] = np.conj(acc[a, b])
    return np.moveaxis(acc[:, :, 1:], -1, 0)


def windowed_segments_kernel(x, start, step, w, detrend, out):
    """``out[c, k] = (x[c, i : i + nperseg] - mean) w`` with ``i = start + k step`` (the mean
    subtracted when ``detrend``; ``scipy.signal.detrend(type="constant")`` then the window)."""
    n_ch, kb, nperseg = out.shape
    for c in range(n_ch):
        xc = x[c]
        for k in range(kb):
            i0 = start + k * step
            mean = segment_sum(xc, i0, nperseg) / nperseg if detrend else 0.0
            window_range(xc, i0, mean, w, out[c, k])


def spectral_sums_kernel(spec, acc):
    """``acc[a, b] += sum_k spec[a, k] conj(spec[b, k])`` for ``a <= b`` (the upper triangle
    of the spectral matrix, per frequency bin)."""
    n_ch, kb, _ = spec.shape
    for a in range(n_ch):
        for b in range(a, n_ch):
            for k in range(kb):
                cross_range(spec[a, k], spec[b, k], acc[a, b])


def segment_sum(x, i0, n):
    """``sum x[i0 : i0 + n]``."""
    return float(np.sum(x[i0 : i0 + n]))


def window_range(x, i0, mean, w, out):
    """``out = (x[i0 : i0 + len(w)] - mean) w``."""
    np.subtract(x[i0 : i0 + w.shape[0]], mean, out=out)
    out *= w


def cross_range(xa, xb, acc):
    """``acc += xa conj(xb)``."""
    acc += xa * np.conj(xb)


def segment_sum_loop(x, i0, n):
    """Loop form of :func:`segment_sum`."""
    xx = x[i0 : i0 + n]
    s = 0.0
    for k in range(n):
        s += xx[k]
    return s


def window_range_loop(x, i0, mean, w, out):
    """Loop form of :func:`window_range`."""
    xx = x[i0 : i0 + w.shape[0]]
    for k in range(w.shape[0]):
        out[k] = (xx[k] - mean) * w[k]


def cross_range_loop(xa, xb, acc):
    """Loop form of :func:`cross_range`."""
    for f in range(acc.shape[0]):
        p = xa[f]
        q = xb[f]
        acc[f] += complex(p.real * q.real + p.imag * q.imag, p.imag * q.real - p.real * q.imag)


_SPECTRA_LOOPS = {
    "segment_sum": segment_sum_loop,
    "window_range": window_range_loop,
    "cross_range": cross_range_loop,
}


def _spectra_kernels(
    jit: bool | None = None,
    n_segments: int | None = None,
    n_samples: int | None = None,
    nperseg: int | None = None,
):
    """The two Welch kernels: compiled or plain Python.

    By default compiled (:func:`sysdiag.identify.kernels.use_jit`) only for at least
    :data:`JIT_MIN_SEGMENTS` channel segments of at most :data:`JIT_MAX_NPERSEG` samples and
    ``n_samples`` samples (``use_jit``'s threshold; None: many): the plain kernels cost a few
    numpy calls per segment, so with fewer or longer segments they are as fast or faster and
    spare numba's import and the load of the compiled code.
    """
    few = n_segments is not None and n_segments < JIT_MIN_SEGMENTS
    if jit is None and (few or (nperseg is not None and nperseg > JIT_MAX_NPERSEG)):
        return windowed_segments_kernel, spectral_sums_kernel
    from sysdiag.identify.kernels import compile_kernel, use_jit

    if not use_jit(jit, n_samples):
        return windowed_segments_kernel, spectral_sums_kernel
    return (
        compile_kernel(windowed_segments_kernel, _SPECTRA_LOOPS),
        compile_kernel(spectral_sums_kernel, _SPECTRA_LOOPS),
    )


def _welch_dof(w: np.ndarray, step: int, k: int) -> float:
    """Effective number of independent averages of ``k`` overlapping windowed segments."""
    energy = np.sum(w**2)
    total = 0.0
    for lag in range(1, k):
        shift = lag * step
        if shift >= w.size:
            break
        rho = np.sum(w[shift:] * w[: w.size - shift]) / energy
        total += (1.0 - lag / k) * rho**2
    return k / (1.0 + 2.0 * total)


def etfe_spectra(
    data: IOData | Sequence[IOData], smoothing: int | None = None, detrend="constant"
) -> SpectralMatrices:
    """Periodogram spectral matrices of whole records, optionally Hann-smoothed in frequency.

    Parameters
    ----------
    data : IOData or sequence of IOData
        Records of equal length (averaged).
    smoothing : int, optional
        Width in frequency bins of the Hann smoothing window (``hann(width + 2)`` without its
        zero end points, normalised); None or 1: no smoothing.
    detrend : {"constant", "linear", False}, optional
        Detrending of each record.

    Returns
    -------
    SpectralMatrices
        ``n_d`` per bin: records times ``1 / sum w_k^2`` of the (edge-renormalised) weights.
    """
    records = as_record_list(data)
    n = records[0].n_samples
    if any(r.n_samples != n for r in records):
        raise InputDataError("ETFE averaging needs records of equal length")
    if smoothing is not None and (int(smoothing) != smoothing or smoothing < 1):
        raise ConfigError(f"smoothing must be a positive number of bins, got {smoothing}")
    width = 1 if smoothing is None else int(smoothing)
    nu = records[0].u.shape[1]
    fs = 1.0 / records[0].ts
    sums = None
    for r in records:
        x = _detrend(np.hstack([r.u, r.y]), detrend, axis=0)
        spec = np.fft.rfft(x, axis=0)[1:]  # (bins, channels)
        s = spec[:, :, None] * np.conj(spec[:, None, :])
        sums = s if sums is None else sums + s
    s = sums * (_density_scale(n // 2 + 1, n, fs, np.ones(n))[1:] / len(records))[:, None, None]
    n_d = np.full(s.shape[0], float(len(records)))
    if width > 1:
        from scipy import signal

        wts = signal.windows.hann(width + 2)[1:-1]
        ones = np.ones(s.shape[0])
        den = np.convolve(ones, wts, mode="same")
        smooth = np.apply_along_axis(lambda v: np.convolve(v, wts, mode="same"), 0, s)
        s = smooth / den[:, None, None]
        n_d = n_d * den**2 / np.convolve(ones, wts**2, mode="same")
    freq = np.fft.rfftfreq(n, 1.0 / fs)[1:]
    info = {
        "smoothing_bins": width,
        "n_records": len(records),
        "n_samples": n,
        "detrend": detrend or False,
        "resolution_hz": fs / n,
    }
    return SpectralMatrices(freq, s[:, :nu, :nu], s[:, nu:, :nu], s[:, nu:, nu:], n_d, info)


def spa_spectra(
    data: IOData | Sequence[IOData], lag: int | None = None, freq_hz=None, detrend="constant"
) -> SpectralMatrices:
    """Blackman-Tukey spectral matrices with a Hann lag window (MATLAB ``spa``).

    Parameters
    ----------
    data : IOData or sequence of IOData
        Records (their spectra are averaged weighted by length).
    lag : int, optional
        Lag window size ``M``; default ``min(N / 10, 30)`` of the shortest record.
    freq_hz : array_like, optional
        Frequencies; default 128 points ``f_nyq (1..128) / 128``.
    detrend : {"constant", "linear", False}, optional
        Detrending of each record.

    Returns
    -------
    SpectralMatrices
        ``n_d = N / sum_tau W(tau)^2`` (Ljung's variance of the smoothed estimate).
    """
    records = as_record_list(data)
    ts = records[0].ts
    n_min = min(r.n_samples for r in records)
    m = min(int(n_min * SPA_LAG_FRACTION), SPA_MAX_LAG) if lag is None else int(lag)
    if not 1 <= m < n_min:
        raise ConfigError(f"spa lag M = {m} must be in [1, {n_min}) (the record length)")
    if freq_hz is None:
        freq = 0.5 / ts * np.arange(1, SPA_N_FREQ + 1) / SPA_N_FREQ
    else:
        freq = check_frequencies(freq_hz, ts)
    taus = np.arange(-m, m + 1)
    lag_window = 0.5 * (1.0 + np.cos(np.pi * taus / m))
    kernel = np.exp(-2j * np.pi * freq[:, None] * ts * taus[None, :]) * lag_window
    nu = records[0].u.shape[1]
    total, n_total = None, 0
    for r in records:
        x = _detrend(np.hstack([r.u, r.y]), detrend, axis=0)
        n = x.shape[0]
        nfft = 1 << int(math.ceil(math.log2(n + m + 1)))
        xf = np.fft.rfft(x, nfft, axis=0)
        corr = np.fft.irfft(xf[:, :, None] * np.conj(xf[:, None, :]), nfft, axis=0) / n
        cov = corr[taus % nfft]  # R_ab(tau) = 1/N sum_t a(t + tau) b(t)
        phi = np.einsum("ft,tab->fab", kernel, cov) * (2.0 * ts)
        total = phi * n if total is None else total + phi * n
        n_total += n
    s = total / n_total
    n_d = np.full(freq.shape, n_total / np.sum(lag_window**2))
    info = {
        "lag": m,
        "n_records": len(records),
        "n_samples": n_min,
        "detrend": detrend or False,
        "resolution_hz": 1.0 / (m * ts),  # about 2 pi / M rad/sample (Ljung)
    }
    return SpectralMatrices(freq, s[:, :nu, :nu], s[:, nu:, :nu], s[:, nu:, nu:], n_d, info)
