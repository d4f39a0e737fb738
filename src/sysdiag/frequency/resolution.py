"""Frequency resolution of the non-parametric estimates against the modes they should resolve.

Leakage bias of a resonance peak
--------------------------------
Near a lightly damped mode (natural frequency ``fn``, damping ratio ``zeta``, half-power
bandwidth ``Br = 2 zeta fn``) the response is the complex Lorentzian ``H(f) = H(fn) / (1 +
j (f - fn) / (zeta fn))``. Every estimate of :mod:`sysdiag.frequency.spectral` is, in
expectation, the true response smoothed by the estimator's spectral window ``K`` (Welch: the
window's power spectrum; spa: the transform of the lag window; ETFE: the Fejer kernel of the
record and the smoothing weights). In the lag domain this smoothing is a product with the
estimator's *lag kernel* ``rho(tau)`` (``rho(0) = 1``: the window's normalised autocorrelation
for Welch, ``W(tau) (1 - tau / N)`` for spa), so the expected estimate at the peak is

    E[H_hat(fn)] / H(fn) = sum_{tau >= 0} rho(tau) (1 - q) q^tau,   q = exp(-pi Br ts),

the lag kernel weighted by the mode's normalised impulse-response envelope. This is
:func:`peak_bias_db`; for a Hann-windowed Welch estimate it is about ``-(4/3) (df / Br)^2``
(``df = fs / nperseg``): -2.2 dB at 1.8 bins per half-power bandwidth, -0.6 dB at 4 bins,
-0.4 dB at 5 (measured over noise-free records it agrees within 0.1 dB).

Default segment length and lag
------------------------------
Without modes the defaults depend on the record only: ``nperseg = N / 4.5`` (8 Hann segments at
50 % overlap, MATLAB ``tfestimate``) and the spa lag ``M = min(N / 10, 30)`` (MATLAB ``spa``).
Given the half-power bandwidths of the modes to resolve (a model's modes), the segment (lag) is
lengthened to the shortest whose peak bias for the sharpest mode is within
:data:`PEAK_BIAS_TARGET_DB`, but no further than keeps :data:`MIN_AVERAGES` independent
averages over all records (the coherence needs them; one more per further input); a lengthened
Welch segment overlaps by
:data:`LONG_SEGMENT_OVERLAP`. :func:`mode_resolution` reports each mode's predicted bias for an
estimate, and a bias beyond :data:`PEAK_BIAS_WARN_DB` is a warning of ``bode``.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np

from sysdiag.frequency.spectra import (
    DEFAULT_SEGMENTS_FACTOR,
    MIN_NPERSEG,
    SPA_LAG_FRACTION,
    SPA_MAX_LAG,
    _welch_dof,
    _window,
)

#: The default segment (lag) is lengthened until a mode's peak is biased by at most this.
PEAK_BIAS_TARGET_DB = 0.5
#: ``bode`` warns when a mode's predicted peak bias exceeds this.
PEAK_BIAS_WARN_DB = 1.0
#: Fewest effective independent averages a lengthened default keeps (with 2.5 averages the
#: coherence of a bin without signal exceeds 0.9 with probability ``0.1^1.5 = 3 %``).
MIN_AVERAGES = 2.5
#: Overlap of a Welch segment lengthened for a mode. With the few segments a short record then
#: holds, 75 % overlap weighs the record more evenly than 50 %: over 100 simulated 20 s nozzle
#: records (nperseg 5000) the spread of the H1 peak level drops from 0.87 to 0.45 dB.
LONG_SEGMENT_OVERLAP = 0.75
#: The searches for a segment length or lag stop within ``1 / SEARCH_STEPS`` of it.
SEARCH_STEPS = 512


def welch_lag_kernel(window, nperseg: int) -> np.ndarray:
    """Normalised autocorrelation of a Welch window, lags ``0 .. nperseg - 1`` (a window given
    by name is computed once per process and length: ``bode`` asks for it several times)."""
    if isinstance(window, str | tuple):
        return _named_lag_kernel(window, int(nperseg))
    return _lag_kernel(window, int(nperseg))


@functools.lru_cache(maxsize=8)
def _named_lag_kernel(window, nperseg: int) -> np.ndarray:
    r = _lag_kernel(window, nperseg)
    r.flags.writeable = False
    return r


def _lag_kernel(window, nperseg: int) -> np.ndarray:
    if window == "hann" and nperseg > 2:
        return _hann_lag_kernel(nperseg)
    w = _window(window, int(nperseg))
    n_fft = 2 * w.size  # numpy's FFT: no scipy.fft import for a short command
    r = np.fft.irfft(np.abs(np.fft.rfft(w, n_fft)) ** 2, n_fft)[: w.size]
    return r / r[0]


def _hann_lag_kernel(n: int) -> np.ndarray:
    """:func:`welch_lag_kernel` of the periodic Hann window in closed form (the sums of
    cosines of ``sum_k w(k) w(k + tau)``, ``w(k) = (1 - cos(a k)) / 2``, ``a = 2 pi / n``):
    equal to the FFT form to 2e-15, without its ``2 n``-point transforms (on a streamed
    record's 4e6-sample candidate segments, 130 MB)."""
    a = 2.0 * np.pi / n
    tau = np.arange(n, dtype=float)
    m = n - tau

    def cos_sum(step: float, phase: np.ndarray | float) -> np.ndarray:
        # sum_{k < m} cos(step k + phase)
        return np.sin(m * step / 2) / np.sin(step / 2) * np.cos(phase + (m - 1) * step / 2)

    r = 0.25 * (m - cos_sum(a, 0.0) - cos_sum(a, a * tau))
    r += 0.125 * (m * np.cos(a * tau) + cos_sum(2 * a, a * tau))
    return r / r[0]


def spa_lag_kernel(lag: int, n_samples: int) -> np.ndarray:
    """Hann lag window times the ``1 - tau / N`` of the biased covariances, lags ``0 .. M``."""
    tau = np.arange(int(lag) + 1)
    return 0.5 * (1.0 + np.cos(np.pi * tau / lag)) * (1.0 - tau / n_samples)


def etfe_lag_kernel(n_samples: int, smoothing: int = 1) -> np.ndarray:
    """Fejer kernel ``1 - tau / N`` of a whole-record periodogram times the lag form of the
    Hann frequency smoothing over ``smoothing`` bins, lags ``0 .. N - 1``."""
    tau = np.arange(int(n_samples))
    kernel = 1.0 - tau / n_samples
    if smoothing > 1:
        from scipy import signal

        wts = signal.windows.hann(smoothing + 2)[1:-1]
        wts = wts / wts.sum()
        k = np.arange(wts.size) - (wts.size - 1) / 2.0
        kernel = kernel * (wts @ np.cos(2 * np.pi * np.outer(k, tau) / n_samples))
    return kernel


def peak_bias_db(kernel: np.ndarray, ts: float, bandwidth_hz: float) -> float:
    """Expected bias in dB of an estimate's peak at a mode of half-power bandwidth ``Br``.

    Parameters
    ----------
    kernel : ndarray
        The estimator's lag kernel ``rho(0), rho(1), ...`` (see the module docstring).
    ts : float
        Sample time in s.
    bandwidth_hz : float
        Half-power bandwidth ``2 zeta fn`` of the mode.

    Returns
    -------
    float
        ``20 log10 |sum rho(tau) (1 - q) q^tau|``, negative (the peak is smoothed down).
    """
    q = np.exp(-np.pi * bandwidth_hz * ts)
    weights = (1.0 - q) * q ** np.arange(kernel.size)
    return float(20.0 * np.log10(max(abs(float(kernel @ weights)), 1e-300)))


def estimate_lag_kernel(method: str, info: dict) -> np.ndarray | None:
    """The lag kernel of an estimate from its ``info`` (None when it has none: periodic, or a
    Welch window given as an array)."""
    if method in ("h1", "h2", "hv") and info.get("window") != "array" and "nperseg" in info:
        window = info["window"]
        return welch_lag_kernel(
            tuple(window) if isinstance(window, list) else window, info["nperseg"]
        )
    if method == "spa" and "lag" in info and "n_samples" in info:
        return spa_lag_kernel(info["lag"], info["n_samples"])
    if method == "etfe" and "n_samples" in info:
        return etfe_lag_kernel(info["n_samples"], int(info.get("smoothing_bins", 1)))
    return None


def _bias_met(kernel_of, lo: int, hi: int, ts: float, bandwidth_hz: float) -> int:
    """Smallest length in ``[lo, hi]`` whose peak bias is within the target (``hi`` if none)."""
    if abs(peak_bias_db(kernel_of(lo), ts, bandwidth_hz)) <= PEAK_BIAS_TARGET_DB:
        return lo
    if abs(peak_bias_db(kernel_of(hi), ts, bandwidth_hz)) > PEAK_BIAS_TARGET_DB:
        return hi
    while hi - lo > max(1, hi // SEARCH_STEPS):
        mid = (lo + hi) // 2
        if abs(peak_bias_db(kernel_of(mid), ts, bandwidth_hz)) <= PEAK_BIAS_TARGET_DB:
            hi = mid
        else:
            lo = mid
    return hi


def _largest_with_averages(n_d_of, lo: int, hi: int, n_inputs: int) -> int:
    """A length in ``[lo, hi]`` keeping ``MIN_AVERAGES`` degrees of freedom (``n_d - n_inputs
    + 1``, as the random error of a multi-input H1) whose next longer one does not (``lo``, the
    record-based default, always keeps them)."""
    need = MIN_AVERAGES + n_inputs - 1
    if n_d_of(hi) >= need:
        return hi
    while hi - lo > max(1, hi // SEARCH_STEPS):
        mid = (lo + hi) // 2
        if n_d_of(mid) >= need:
            lo = mid
        else:
            hi = mid
    return lo


def _welch_averages(lengths: Sequence[int], window, nperseg: int, overlap: float) -> float:
    w = _window(window, nperseg)
    step = max(1, nperseg - int(nperseg * overlap))
    return sum(_welch_dof(w, step, (n - nperseg) // step + 1) for n in lengths if n >= nperseg)


def default_welch_segment(
    lengths: Sequence[int],
    ts: float,
    window="hann",
    bandwidths_hz: Sequence[float] = (),
    n_inputs: int = 1,
) -> tuple[int, int, str]:
    """Default Welch ``(nperseg, noverlap, basis)`` for records of the given lengths.

    Parameters
    ----------
    lengths : sequence of int
        Samples of each record.
    ts : float
        Sample time in s.
    window : str or tuple, optional
        The Welch window.
    bandwidths_hz : sequence of float, optional
        Half-power bandwidths ``2 zeta fn`` of the modes to resolve.
    n_inputs : int, optional
        Inputs of the estimate (each costs one average of the coherence).

    Returns
    -------
    (int, int, str)
        Segment length and overlap in samples, and ``"record"`` (``N / 4.5`` at 50 %),
        ``"modes"`` (lengthened to the peak-bias target) or ``"modes, capped"`` (lengthened as
        far as :data:`MIN_AVERAGES` allows, short of the target).
    """
    n_min = int(min(lengths))
    base = int(n_min // DEFAULT_SEGMENTS_FACTOR)
    bw = [b for b in bandwidths_hz if np.isfinite(b) and b > 0]
    if not bw or not MIN_NPERSEG <= base < n_min:  # too short a record: welch_spectra says so
        return base, base // 2, "record"
    need = _bias_met(lambda n: welch_lag_kernel(window, n), base, n_min, ts, min(bw))
    if need <= base:
        return base, base // 2, "record"
    cap = _largest_with_averages(
        lambda n: _welch_averages(lengths, window, n, LONG_SEGMENT_OVERLAP), base, n_min, n_inputs
    )
    nperseg = max(base, min(need, cap))
    if nperseg == base:
        return base, base // 2, "record"
    return nperseg, int(nperseg * LONG_SEGMENT_OVERLAP), "modes" if need <= cap else "modes, capped"


def default_spa_lag(
    lengths: Sequence[int], ts: float, bandwidths_hz: Sequence[float] = (), n_inputs: int = 1
) -> tuple[int, str]:
    """Default spa lag ``(M, basis)``: MATLAB's ``min(N / 10, 30)``, lengthened for the modes.

    Parameters
    ----------
    lengths : sequence of int
        Samples of each record.
    ts : float
        Sample time in s.
    bandwidths_hz : sequence of float, optional
        Half-power bandwidths of the modes to resolve.
    n_inputs : int, optional
        Inputs of the estimate.

    Returns
    -------
    (int, str)
        The lag and its basis (as :func:`default_welch_segment`).
    """
    n_min, n_total = int(min(lengths)), int(sum(lengths))
    base = min(int(n_min * SPA_LAG_FRACTION), SPA_MAX_LAG)
    bw = [b for b in bandwidths_hz if np.isfinite(b) and b > 0]
    if not bw or not 1 <= base < n_min - 1:  # too short a record: spa_spectra says so
        return base, "record"
    need = _bias_met(lambda m: spa_lag_kernel(m, n_min), base, n_min - 1, ts, min(bw))
    if need <= base:
        return base, "record"

    def n_d(m: int) -> float:
        w = 0.5 * (1.0 + np.cos(np.pi * np.arange(-m, m + 1) / m))
        return n_total / float(np.sum(w**2))

    cap = _largest_with_averages(n_d, base, n_min - 1, n_inputs)
    lag = max(base, min(need, cap))
    if lag == base:
        return base, "record"
    return lag, "modes" if need <= cap else "modes, capped"


def mode_resolution(
    method: str, info: dict, ts: float, freq_hz: np.ndarray, modes: Sequence[tuple[float, float]]
) -> list[dict]:
    """How well an estimate resolves each mode inside its frequency span.

    Parameters
    ----------
    method : str
        The estimate's method.
    info : dict
        Its settings (``FrequencyResponse.info``).
    ts : float
        Sample time in s.
    freq_hz : ndarray
        Its frequencies.
    modes : sequence of (float, float)
        ``(fn_hz, zeta)`` of each mode.

    Returns
    -------
    list of dict
        Per mode with ``0 < zeta < 1`` and ``fn`` inside the span: ``fn_hz``, ``zeta``,
        ``half_power_bandwidth_hz`` and ``peak_bias_db`` (None without a lag kernel).
    """
    kernel = estimate_lag_kernel(method, info)
    out = []
    for fn, zeta in modes:
        if not (0 < zeta < 1 and freq_hz[0] <= fn <= freq_hz[-1]):
            continue
        br = 2.0 * zeta * fn
        bias = None if kernel is None else peak_bias_db(kernel, ts, br)
        out.append(
            {
                "fn_hz": float(fn),
                "zeta": float(zeta),
                "half_power_bandwidth_hz": float(br),
                "peak_bias_db": bias,
            }
        )
    return out
