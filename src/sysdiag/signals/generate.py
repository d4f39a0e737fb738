"""Excitation signals for ``sysdiag acquire``: one config model per signal type and a generator.

Every signal is ``offset`` before ``start`` and ``offset + d(t - start)`` after it, where the
deviation ``d`` depends on the type. All times (start, clock periods, widths, periods) are
rounded to a whole number of samples ``round(time / ts)``. Limits are applied last: clipping
to ``[min_value, max_value]``, then an exact sample-by-sample slew-rate limiter.

Fields common to every type
---------------------------
amplitude : float, default 1.0
    Binary signals, step, doublet, 3211, chirp: levels are offset +/- amplitude (chirp:
    offset + amplitude * sine); trapezoid: the pulse height; multisine: the peak deviation
    (> 0); gaussian: the standard deviation (> 0).
offset : float, default 0.0
    The level before ``start`` and the centre of the signal.
duration : float, optional
    Length (s, > 0); None: the caller's duration. Some configs derive it (PRBS ``periods``,
    multisine ``period``).
seed : int, optional
    Seed of ``numpy.random.default_rng``; None: the caller's seed.
start : float, default 0.0
    Time (s, >= 0) at which the signal leaves ``offset``.
min_value, max_value : float, optional
    Clipping limits.
rate_limit : float, optional
    Largest slew rate (units per second, > 0), applied after clipping.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from scipy import signal as sps

from sysdiag.errors import ConfigError
from sysdiag.signals.config import (
    PRBS_AUTO_MAX_ORDER,
    SIGNAL_TYPES,
    ChirpSignal,
    DoubletSignal,
    GaussianNoiseSignal,
    MultisineSignal,
    Multistep3211Signal,
    PrbsSignal,
    RandomBinarySignal,
    SignalConfig,
    StepSignal,
    TrapezoidSignal,
    parse_signal,
)
from sysdiag.signals.summary import SignalSummary, summarize

__all__ = [
    "SIGNAL_TYPES",
    "ChirpSignal",
    "DoubletSignal",
    "GaussianNoiseSignal",
    "Multistep3211Signal",
    "MultisineSignal",
    "PrbsSignal",
    "RandomBinarySignal",
    "SignalConfig",
    "SignalSummary",
    "StepSignal",
    "TrapezoidSignal",
    "apply_limits",
    "generate",
    "parse_signal",
    "signal_duration",
    "summarize",
]


def _samples(seconds: float, ts: float) -> int:
    return int(round(seconds / ts))


def _where(cfg, field: str) -> str:
    return f"signal.{field} ({cfg.type})"


def _start(cfg) -> float:
    if isinstance(cfg, StepSignal) and cfg.step_time is not None:
        return cfg.step_time
    return cfg.start


def _clock_samples(cfg, ts: float) -> int:
    if cfg.clock_period is not None:
        k, field = _samples(cfg.clock_period, ts), "clock_period"
    elif getattr(cfg, "bandwidth", None) is not None:
        k, field = _samples(1.0 / cfg.bandwidth, ts), "bandwidth"
    else:
        return 1
    if k < 1:
        raise ConfigError(
            f"{_where(cfg, field)}: clock period is under half a sample (ts = {ts} s)",
            hint="the clock period must be at least one sample, bandwidth at most 1/ts",
        )
    return k


def _n_samples(cfg, ts: float, duration: float | None) -> int:
    n0 = _samples(_start(cfg), ts)
    if isinstance(cfg, PrbsSignal) and cfg.periods is not None:
        n = n0 + cfg.periods * (2**cfg.order - 1) * _clock_samples(cfg, ts)
    elif isinstance(cfg, MultisineSignal) and cfg.period is not None:
        n = n0 + cfg.periods * _samples(cfg.period, ts)
    else:
        d = cfg.duration if cfg.duration is not None else duration
        if d is None:
            raise ConfigError(
                f"{_where(cfg, 'duration')}: no duration given",
                hint="set signal.duration or the acquisition duration",
            )
        if not (math.isfinite(d) and d > 0):
            raise ConfigError(f"{_where(cfg, 'duration')}: must be > 0, got {d}")
        n = _samples(d, ts)
    if n < 1 or n0 >= n:
        field = (
            "step_time" if isinstance(cfg, StepSignal) and cfg.step_time is not None else "start"
        )
        raise ConfigError(
            f"{_where(cfg, field)}: the signal starts at sample {n0} but has {n} samples",
            hint="start the signal before the end of the duration",
        )
    return n


def _check_ts(ts: float) -> float:
    if not (math.isfinite(ts) and ts > 0):
        raise ConfigError(f"sample time ts must be > 0, got {ts}")
    return float(ts)


def signal_duration(cfg: SignalConfig, ts: float, duration: float | None = None) -> float:
    """Length in seconds (``n_samples * ts``) of what :func:`generate` returns.

    Parameters
    ----------
    cfg : SignalConfig
        The signal config.
    ts : float
        Sample time (s).
    duration : float, optional
        The caller's duration, used unless the config sets or derives its own.

    Returns
    -------
    float
        The duration in seconds.
    """
    ts = _check_ts(ts)
    return _n_samples(cfg, ts, duration) * ts


def generate(
    cfg: SignalConfig, ts: float, duration: float | None = None, seed: int | None = None
) -> np.ndarray:
    """Sample an excitation signal.

    Parameters
    ----------
    cfg : SignalConfig or Mapping
        One of the signal config models (a mapping is validated with :func:`parse_signal`).
    ts : float
        Sample time (s), > 0.
    duration : float, optional
        Used when the config gives none. Precedence: a derived duration (``PrbsSignal``
        with ``periods``, ``MultisineSignal`` with ``period``), then ``cfg.duration``, then
        this argument.
    seed : int, optional
        Used when ``cfg.seed`` is None; with neither, random signals are not reproducible.

    Returns
    -------
    ndarray
        1-D float array of ``round(duration / ts)`` samples, sample k at time ``k * ts``.

    Raises
    ------
    ConfigError
        If no duration is known, a time rounds to zero samples, a frequency exceeds Nyquist,
        or the signal does not fit in the duration; the message names the field.
    """
    if isinstance(cfg, Mapping):
        cfg = parse_signal(cfg)
    ts = _check_ts(ts)
    n = _n_samples(cfg, ts, duration)
    n0 = _samples(_start(cfg), ts)
    eff_seed = cfg.seed if cfg.seed is not None else seed
    u = np.full(n, float(cfg.offset))
    u[n0:] += _GENERATORS[cfg.type](cfg, ts, n - n0, eff_seed)
    return apply_limits(u, ts, cfg.min_value, cfg.max_value, cfg.rate_limit)


def apply_limits(
    u: np.ndarray,
    ts: float,
    min_value: float | None = None,
    max_value: float | None = None,
    rate_limit: float | None = None,
) -> np.ndarray:
    """Clip to ``[min_value, max_value]``, then limit the slew rate sample by sample.

    Parameters
    ----------
    u : ndarray
        1-D signal.
    ts : float
        Sample time (s).
    min_value, max_value : float, optional
        Amplitude limits.
    rate_limit : float, optional
        Largest ``|u[k] - u[k-1]| / ts`` (units per second); the first sample is kept and each
        next one moves toward its target by at most ``rate_limit * ts``.

    Returns
    -------
    ndarray
        A new array.
    """
    y = np.asarray(u, dtype=float).copy()
    if min_value is not None or max_value is not None:
        y = np.clip(y, min_value, max_value)
    if rate_limit is not None and y.size > 1:
        step = float(rate_limit) * float(ts)
        out = y.tolist()
        prev = out[0]
        for i in range(1, len(out)):
            d = out[i] - prev
            if d > step:
                prev += step
            elif d < -step:
                prev -= step
            else:
                prev = out[i]
            out[i] = prev
        y = np.asarray(out)
    return y


def _binary(levels_pm1: np.ndarray, k: int, m: int, amplitude: float) -> np.ndarray:
    return np.repeat(np.where(levels_pm1 > 0, amplitude, -amplitude), k)[:m]


def _prbs(cfg: PrbsSignal, ts, m, seed):
    k = _clock_samples(cfg, ts)
    n_clk = -(-m // k)
    order = cfg.order
    if order is None:
        order = next(
            (b for b in range(2, PRBS_AUTO_MAX_ORDER + 1) if (2**b - 1) * k >= m),
            PRBS_AUTO_MAX_ORDER,
        )
    state = None
    if seed is not None:
        state = np.random.default_rng(seed).integers(0, 2, order)
        if not state.any():
            state[0] = 1
    seq = sps.max_len_seq(order, state=state, length=min(2**order - 1, n_clk))[0]
    return _binary(np.resize(seq.astype(np.int8) * 2 - 1, n_clk), k, m, cfg.amplitude)


def _random_binary(cfg: RandomBinarySignal, ts, m, seed):
    k = _clock_samples(cfg, ts)
    bits = np.random.default_rng(seed).integers(0, 2, -(-m // k))
    return _binary(bits * 2 - 1, k, m, cfg.amplitude)


def _nyquist_check(cfg, field: str, f: float, ts: float) -> None:
    if f > 0.5 / ts * (1 + 1e-12):
        raise ConfigError(
            f"{_where(cfg, field)}: {f} Hz is above the Nyquist frequency {0.5 / ts} Hz",
            hint="lower the frequency or the sample time",
        )


def _gaussian(cfg: GaussianNoiseSignal, ts, m, seed):
    x = np.random.default_rng(seed).standard_normal(m)
    if cfg.band is not None:
        lo, hi = cfg.band
        _nyquist_check(cfg, "band", hi, ts)
        f = np.fft.rfftfreq(m, ts)
        tol = 1e-9 / (m * ts)
        keep = (f >= lo - tol) & (f <= hi + tol)
        spec = np.fft.rfft(x)
        spec[~keep] = 0.0
        x = np.fft.irfft(spec, m)
    std = float(np.std(x))
    if m < 2 or std == 0.0:
        raise ConfigError(
            f"{_where(cfg, 'band')}: no nonzero DFT bin in the band "
            f"(resolution {1 / (m * ts):.6g} Hz)",
            hint="widen the band or lengthen the duration",
        )
    return x * (cfg.amplitude / std)


def _synth(bins: np.ndarray, phases: np.ndarray, n: int) -> np.ndarray:
    spec = np.zeros(n // 2 + 1, dtype=complex)
    spec[bins] = np.exp(1j * phases)
    return np.fft.irfft(spec, n)


def _crest(x: np.ndarray) -> float:
    return float(np.max(np.abs(x)) / np.sqrt(np.mean(x * x)))


def _clip_iteration(bins, phases, n, iterations):
    """Van der Ouderaa et al. (1977): clip the peaks, keep the phases of the excited bins.

    The clipping level goes from 0.70 to 0.99 of the current peak over the iterations; the
    phases with the lowest crest factor seen (the start included) are returned.
    """
    best, best_cf = phases, _crest(_synth(bins, phases, n))
    for it in range(iterations):
        x = _synth(bins, phases, n)
        cf = _crest(x)
        if cf < best_cf:
            best, best_cf = phases, cf
        lim = (0.70 + 0.29 * it / iterations) * float(np.max(np.abs(x)))
        phases = np.angle(np.fft.rfft(np.clip(x, -lim, lim))[bins])
    return best


def _multisine(cfg: MultisineSignal, ts, m, seed):
    n_per = _samples(cfg.period, ts) if cfg.period is not None else m // cfg.periods
    field = "period" if cfg.period is not None else "duration"
    if n_per < 3:
        raise ConfigError(f"{_where(cfg, field)}: one period is only {n_per} samples")
    _nyquist_check(cfg, "f_max", cfg.f_max, ts)
    res = 1.0 / (n_per * ts)
    k_lo = max(1, math.ceil(cfg.f_min / res - 1e-9))
    k_hi = min((n_per - 1) // 2, math.floor(cfg.f_max / res + 1e-9))
    bins = np.arange(k_lo, k_hi + 1)
    if cfg.n_tones is not None and bins.size >= cfg.n_tones:
        spacing = (bins.size - 1) // max(cfg.n_tones - 1, 1)
        bins = k_lo + spacing * np.arange(cfg.n_tones)
    elif cfg.n_tones is not None or bins.size == 0:
        raise ConfigError(
            f"{_where(cfg, 'n_tones')}: only {bins.size} DFT bins of {res:.6g} Hz lie in "
            f"[{cfg.f_min}, {cfg.f_max}] Hz",
            hint="lengthen the period (or duration), widen the band or ask for fewer tones",
        )
    n_tones = bins.size
    idx = np.arange(1, n_tones + 1)
    if cfg.phases == "random":
        phases = np.random.default_rng(seed).uniform(0.0, 2 * np.pi, n_tones)
    else:
        phases = -np.pi * idx * (idx - 1) / n_tones
        if cfg.phases == "optimized":
            phases = _clip_iteration(bins, phases, n_per, cfg.iterations)
    x = _synth(bins, phases, n_per)
    x *= cfg.amplitude / np.max(np.abs(x))
    return np.resize(x, m)


def _chirp(cfg: ChirpSignal, ts, m, seed):
    _nyquist_check(cfg, "f0", cfg.f0, ts)
    _nyquist_check(cfg, "f1", cfg.f1, ts)
    if m < 2:
        raise ConfigError(f"{_where(cfg, 'duration')}: a chirp needs at least 2 samples")
    t = np.arange(m) * ts
    x = sps.chirp(t, f0=cfg.f0, t1=t[-1], f1=cfg.f1, method=cfg.method, phi=-90.0)
    return cfg.amplitude * x


def _step(cfg: StepSignal, ts, m, seed):
    return np.full(m, float(cfg.amplitude))


def _pattern(cfg, field: str, lengths, signs, m: int) -> np.ndarray:
    if sum(lengths) > m:
        raise ConfigError(
            f"{_where(cfg, field)}: the pattern needs {sum(lengths)} samples after start, "
            f"only {m} are left",
            hint="lengthen the duration or start earlier",
        )
    core = np.zeros(m)
    core[: sum(lengths)] = np.repeat(np.asarray(signs, float) * cfg.amplitude, lengths)
    return core


def _doublet(cfg: DoubletSignal, ts, m, seed):
    w = _samples(cfg.width, ts)
    if w < 1:
        raise ConfigError(f"{_where(cfg, 'width')}: under half a sample (ts = {ts} s)")
    return _pattern(cfg, "width", [w, w], [1, -1], m)


def _multistep(cfg: Multistep3211Signal, ts, m, seed):
    c = _samples(cfg.clock_period, ts)
    if c < 1:
        raise ConfigError(f"{_where(cfg, 'clock_period')}: under half a sample (ts = {ts} s)")
    return _pattern(cfg, "clock_period", [3 * c, 2 * c, c, c], [1, -1, 1, -1], m)


def _trapezoid(cfg: TrapezoidSignal, ts, m, seed):
    nr, nh, nf = (_samples(v, ts) for v in (cfg.rise, cfg.hold, cfg.fall))
    total = nr + nh + nf
    if total < 1:
        raise ConfigError(f"{_where(cfg, 'rise')}: rise + hold + fall is under half a sample")
    j = np.arange(m)
    if cfg.period is not None:
        p = _samples(cfg.period, ts)
        if p < total:
            raise ConfigError(f"{_where(cfg, 'period')}: shorter than rise + hold + fall")
        j = j % p
    elif total > m:
        raise ConfigError(
            f"{_where(cfg, 'rise')}: the pulse needs {total} samples after start, only {m} left",
            hint="lengthen the duration or start earlier",
        )
    a = float(cfg.amplitude)
    core = np.zeros(m)
    if nr:
        up = j < nr
        core[up] = a * j[up] / nr
    core[(j >= nr) & (j <= nr + nh)] = a
    down = (j > nr + nh) & (j < total)
    core[down] = a * (total - j[down]) / nf
    return core


_GENERATORS = {
    "prbs": _prbs,
    "random_binary": _random_binary,
    "gaussian": _gaussian,
    "multisine": _multisine,
    "chirp": _chirp,
    "step": _step,
    "doublet": _doublet,
    "3211": _multistep,
    "trapezoid": _trapezoid,
}
