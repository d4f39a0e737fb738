"""Excitation signals: each test checks a number against a known truth with a named tolerance."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError
from scipy.signal import max_len_seq

from sysdiag.errors import ConfigError
from sysdiag.signals.generate import (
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
    apply_limits,
    generate,
    parse_signal,
    signal_duration,
    summarize,
)
from sysdiag.signals.summary import pe_order

# --- tolerances -------------------------------------------------------------------------------
EXACT = 0.0  # integer-valued or copied samples: bit-exact
ROUNDOFF = 1e-12  # a few floating-point operations
DFT_FLAT_RTOL = 1e-9  # max/min - 1 of MLS / multisine DFT magnitudes
LEAK_RTOL = 1e-20  # power outside the requested DFT bins, relative to the total
CREST_MAX_SCHROEDER = 1.8  # Schroeder multisine, >= 20 harmonics from the first bin
SINE_CREST_TOL = 1e-3  # crest factor of a sampled sine vs sqrt(2)
CHIRP_LINEAR_RTOL = 1e-5  # zero-crossing frequency estimate, linear sweep
CHIRP_LOG_RTOL = 1e-3  # same, log sweep (half-period averaging bias of an exponential law)
RATE_RTOL = 1e-12  # slew-rate limiter vs its limit

TS = 0.01
SEED = 1234


def runs(u: np.ndarray) -> list[tuple[float, int]]:
    """Run-length encoding: (value, count) of consecutive equal samples."""
    edges = np.flatnonzero(np.diff(u) != 0) + 1
    bounds = np.concatenate(([0], edges, [u.size]))
    return [(float(u[a]), int(b - a)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]


# --- PRBS / maximum-length sequence -----------------------------------------------------------


@pytest.mark.parametrize("order", [5, 7, 10])
def test_mls_period_is_exactly_2n_minus_1(order):
    period = 2**order - 1
    u = generate(PrbsSignal(order=order, periods=3), TS)
    assert u.size == 3 * period
    assert np.max(np.abs(u[period:] - u[:-period])) == EXACT
    shorter = [p for p in range(1, period) if np.array_equal(u[p:], u[:-p])]
    assert shorter == []


def test_mls_periodic_autocorrelation_is_two_valued():
    order = 7
    n = 2**order - 1
    x = generate(PrbsSignal(order=order, periods=1), TS)
    r = np.array([np.dot(x, np.roll(x, lag)) for lag in range(n)])
    assert r[0] == n
    assert np.max(np.abs(r[1:] + 1.0)) == EXACT


def test_mls_dft_flat_at_nonzero_bins():
    order = 9
    n = 2**order - 1
    x = generate(PrbsSignal(order=order, periods=1), TS)
    mag = np.abs(np.fft.fft(x))[1:]
    assert mag.max() / mag.min() - 1.0 <= DFT_FLAT_RTOL
    # and the level is the known one: |X_k|^2 = N + 1 for +/-1 levels
    assert abs(mag[0] ** 2 / (n + 1) - 1.0) <= DFT_FLAT_RTOL


def test_prbs_matches_scipy_mls_and_auto_order():
    # 1000 samples, one-sample clock: smallest period covering it is 2**10 - 1 = 1023
    u = generate(PrbsSignal(amplitude=2.0, offset=1.0), TS, duration=1000 * TS)
    ref = max_len_seq(10, length=1000)[0]
    assert np.array_equal(u, np.where(ref == 1, 3.0, -1.0))


@pytest.mark.parametrize("clock", [{"clock_period": 4 * TS}, {"bandwidth": 1 / (4 * TS)}])
def test_prbs_clock_holds_each_value_k_samples(clock):
    k = 4
    u = generate(PrbsSignal(order=6, periods=2, **clock), TS)
    assert u.size == 2 * 63 * k
    blocks = u.reshape(-1, k)
    assert np.max(np.ptp(blocks, axis=1)) == EXACT
    # the clocked values are the MLS itself
    assert np.array_equal(blocks[:63, 0], generate(PrbsSignal(order=6, periods=1), TS))


def test_prbs_seed_gives_a_circular_shift():
    base = generate(PrbsSignal(order=8, periods=1), TS)
    seeded = generate(PrbsSignal(order=8, periods=1), TS, seed=SEED)
    shifts = [s for s in range(base.size) if np.array_equal(np.roll(base, s), seeded)]
    assert len(shifts) == 1


def test_prbs_start_and_duration_derived():
    cfg = PrbsSignal(order=5, periods=2, start=0.25, offset=0.5)
    u = generate(cfg, TS, duration=99.0)  # the caller's duration is overridden
    assert u.size == 25 + 2 * 31
    assert signal_duration(cfg, TS) == pytest.approx(u.size * TS, rel=ROUNDOFF)
    assert np.max(np.abs(u[:25] - 0.5)) == EXACT


# --- deterministic test inputs ----------------------------------------------------------------


def test_3211_step_lengths_and_signs():
    c, n0, a, off = 5, 10, 2.0, 0.5
    cfg = Multistep3211Signal(clock_period=c * TS, start=n0 * TS, amplitude=a, offset=off)
    u = generate(cfg, TS, duration=100 * TS)
    expected = [
        (off, n0),
        (off + a, 3 * c),
        (off - a, 2 * c),
        (off + a, c),
        (off - a, c),
        (off, 100 - n0 - 7 * c),
    ]
    assert runs(u) == expected


def test_doublet_levels_widths_and_zero_mean():
    w, n0, a = 7, 3, 1.5
    u = generate(DoubletSignal(width=w * TS, start=n0 * TS, amplitude=a), TS, duration=30 * TS)
    assert runs(u) == [(0.0, n0), (a, w), (-a, w), (0.0, 30 - n0 - 2 * w)]
    assert abs(np.mean(u[n0 : n0 + 2 * w])) == EXACT


def test_step_time_and_level():
    u = generate(StepSignal(step_time=0.3, amplitude=-2.0, offset=1.0), TS, duration=1.0)
    assert runs(u) == [(1.0, 30), (-1.0, 70)]


def test_trapezoid_segments_exact():
    nr, nh, nf, n0, a, off = 20, 30, 10, 5, 3.0, -1.0
    cfg = TrapezoidSignal(
        rise=nr * TS, hold=nh * TS, fall=nf * TS, start=n0 * TS, amplitude=a, offset=off
    )
    u = generate(cfg, TS, duration=100 * TS)
    top = np.flatnonzero(u == off + a)
    assert top[0] - n0 == nr  # reaches the top after exactly `rise`
    assert top[-1] - top[0] == nh  # stays there for exactly `hold`
    assert np.array_equal(top, np.arange(top[0], top[-1] + 1))
    back = np.flatnonzero(u[n0 + 1 :] == off)[0] + n0 + 1
    assert back - top[-1] == nf  # back at offset after exactly `fall`
    assert np.max(np.abs(np.diff(u[n0 : n0 + nr + 1]) - a / nr)) <= ROUNDOFF
    assert np.max(np.abs(np.diff(u[top[-1] : back + 1]) + a / nf)) <= ROUNDOFF
    assert np.max(np.abs(u[back:] - off)) == EXACT


def test_trapezoid_period_repeats():
    p = 80
    cfg = TrapezoidSignal(rise=0.1, hold=0.2, fall=0.1, period=p * TS)
    u = generate(cfg, TS, duration=4 * p * TS)
    assert np.max(np.abs(u[p:] - u[:-p])) == EXACT


# --- multisine --------------------------------------------------------------------------------


@pytest.mark.parametrize("n_tones", [20, 50, 100])
def test_multisine_schroeder_crest_below_limit(n_tones):
    # harmonics 1..n_tones of 0.1 Hz (the band starts at the first DFT bin)
    cfg = MultisineSignal(f_min=0.1, f_max=0.1 * n_tones, period=10.0, phases="schroeder")
    s = summarize(generate(cfg, TS), TS)
    assert s.crest_factor < CREST_MAX_SCHROEDER
    assert s.peak == pytest.approx(cfg.amplitude, rel=ROUNDOFF)


@pytest.mark.parametrize(("f_min", "f_max"), [(0.1, 5.0), (2.0, 6.9)])
def test_multisine_optimized_no_worse_than_schroeder(f_min, f_max):
    common = {"f_min": f_min, "f_max": f_max, "period": 10.0, "iterations": 100}
    cf_s = summarize(generate(MultisineSignal(**common), TS), TS).crest_factor
    cf_o = summarize(generate(MultisineSignal(phases="optimized", **common), TS), TS).crest_factor
    assert cf_o <= cf_s


@pytest.mark.parametrize("phases", ["schroeder", "random", "optimized"])
def test_multisine_power_only_at_requested_bins_and_periodic(phases):
    n_per, periods = 200, 3
    cfg = MultisineSignal(
        f_min=1.0, f_max=12.0, period=n_per * TS, periods=periods, phases=phases, iterations=50
    )
    u = generate(cfg, TS, seed=SEED)
    assert u.size == n_per * periods
    assert np.max(np.abs(u[n_per:] - u[:-n_per])) == EXACT
    power = np.abs(np.fft.rfft(u)) ** 2
    res = 1.0 / (n_per * TS)  # 0.5 Hz grid of one period
    wanted = periods * np.arange(round(1.0 / res), round(12.0 / res) + 1)
    outside = np.ones(power.size, bool)
    outside[wanted] = False
    assert power[outside].sum() <= LEAK_RTOL * power.sum()
    assert power[wanted].max() / power[wanted].min() - 1.0 <= DFT_FLAT_RTOL


def test_multisine_n_tones_on_common_spacing():
    cfg = MultisineSignal(f_min=0.5, f_max=10.0, n_tones=20, duration=10.0)
    power = np.abs(np.fft.rfft(generate(cfg, TS))) ** 2
    lines = np.flatnonzero(power > 1e-12 * power.max())
    assert np.array_equal(lines, 5 * np.arange(1, 21))  # 0.5, 1.0, ..., 10 Hz at 0.1 Hz bins


# --- chirp ------------------------------------------------------------------------------------


def _half_period_frequencies(u, ts):
    """Frequency 1 / (2 dt) between consecutive zero crossings, at the interval midpoints."""
    i = np.flatnonzero(np.signbit(u[1:-1]) != np.signbit(u[2:])) + 1
    tc = (i - u[i] / (u[i + 1] - u[i])) * ts
    return 0.5 * (tc[1:] + tc[:-1]), 0.5 / np.diff(tc)


@pytest.mark.parametrize(
    ("method", "rtol"), [("linear", CHIRP_LINEAR_RTOL), ("logarithmic", CHIRP_LOG_RTOL)]
)
def test_chirp_instantaneous_frequency_at_ends(method, rtol):
    ts, f0, f1, dur = 1e-3, 0.5, 20.0, 20.0
    u = generate(ChirpSignal(f0=f0, f1=f1, method=method), ts, duration=dur)
    t_end = (u.size - 1) * ts
    tm, f = _half_period_frequencies(u, ts)
    if method == "linear":
        fit = np.polyfit(tm, f, 1)
        start, end = np.polyval(fit, [0.0, t_end])
    else:
        fit = np.polyfit(tm, np.log(f), 1)
        start, end = np.exp(np.polyval(fit, [0.0, t_end]))
    assert start == pytest.approx(f0, rel=rtol)
    assert end == pytest.approx(f1, rel=rtol)
    assert abs(u[0]) <= ROUNDOFF  # sine phase: starts at the offset


# --- random signals ---------------------------------------------------------------------------


def test_gaussian_std_and_band():
    lo, hi, amp = 2.0, 10.0, 0.7
    cfg = GaussianNoiseSignal(band=(lo, hi), amplitude=amp, duration=40.0)
    u = generate(cfg, TS, seed=SEED)
    # the std is set exactly by construction (a statistical tolerance is not needed)
    assert np.std(u) == pytest.approx(amp, rel=ROUNDOFF)
    power = np.abs(np.fft.rfft(u)) ** 2
    f = np.fft.rfftfreq(u.size, TS)
    assert power[(f < lo) | (f > hi)].sum() <= LEAK_RTOL * power.sum()
    assert np.array_equal(u, generate(cfg, TS, seed=SEED))


def test_gaussian_white_is_gaussian_shaped():
    n = 40000
    u = generate(GaussianNoiseSignal(duration=n * TS), TS, seed=SEED)
    inside_1std = np.mean(np.abs(u) <= 1.0)
    sigma = np.sqrt(0.6827 * 0.3173 / n)  # binomial std of the fraction for white samples
    assert inside_1std == pytest.approx(0.6827, abs=5 * sigma)


def test_random_binary_levels_reproducible_and_seeded():
    cfg = RandomBinarySignal(amplitude=2.0, offset=1.0, clock_period=3 * TS, duration=3.0)
    a = generate(cfg, TS, seed=1)
    assert set(np.unique(a).tolist()) == {-1.0, 3.0}
    assert np.array_equal(a, generate(cfg, TS, seed=1))
    assert not np.array_equal(a, generate(cfg, TS, seed=2))
    assert np.max(np.ptp(a.reshape(-1, 3), axis=1)) == EXACT
    # cfg.seed wins over the caller's
    fixed = cfg.model_copy(update={"seed": 7})
    assert np.array_equal(generate(fixed, TS, seed=1), generate(fixed, TS, seed=2))


# --- limits -----------------------------------------------------------------------------------


def test_clip_bounds_respected():
    cfg = GaussianNoiseSignal(duration=10.0, min_value=-0.5, max_value=0.8)
    u = generate(cfg, TS, seed=SEED)
    assert u.min() == -0.5
    assert u.max() == 0.8


def test_rate_limit_exact():
    rate = 3.0
    cfg = PrbsSignal(order=8, periods=1, clock_period=5 * TS, rate_limit=rate, max_value=0.6)
    u = generate(cfg, TS)
    assert np.max(np.abs(np.diff(u))) / TS <= rate * (1 + RATE_RTOL)
    assert u.max() <= 0.6


def test_rate_limited_step_is_a_ramp_of_that_slope():
    # a unit step at 2 units/s with ts = 0.01 s takes exactly 50 samples
    u = generate(StepSignal(step_time=0.1, rate_limit=2.0), TS, duration=1.0)
    # the step is due at sample 10; samples 10..59 climb by 0.02 each, 59.. sit at 1
    assert np.max(np.abs(u[:10])) == EXACT
    assert np.max(np.abs(np.diff(u[9:60]) - 0.02)) <= ROUNDOFF
    assert np.max(np.abs(u[59:] - 1.0)) <= ROUNDOFF
    assert u[58] < 1.0 - 0.01


def test_apply_limits_order_clip_then_rate():
    u = np.array([0.0, 10.0, 10.0, 10.0])
    y = apply_limits(u, 1.0, max_value=1.5, rate_limit=1.0)
    assert np.array_equal(y, [0.0, 1.0, 1.5, 1.5])


# --- summarize --------------------------------------------------------------------------------


def test_summarize_sine():
    t = np.arange(2000) * TS
    s = summarize(np.sin(2 * np.pi * 1.3 * t), TS)
    assert s.crest_factor == pytest.approx(np.sqrt(2), abs=SINE_CREST_TOL)
    assert s.pe_order == 2
    assert s.rms == pytest.approx(1 / np.sqrt(2), abs=SINE_CREST_TOL)
    assert s.band_hz == (1.3, 1.3)  # 1.3 Hz is bin 26 of the 0.05 Hz grid
    assert isinstance(s.to_dict()["pe_order"], int)
    assert s.to_dict()["band_hz"] == [1.3, 1.3]


def test_pe_order_known_truths():
    t = np.arange(1000) * TS
    assert summarize(np.full(500, 2.0), TS).pe_order == 1
    assert summarize(0.5 + np.sin(2 * np.pi * 1.7 * t), TS).pe_order == 3
    two_sines = np.sin(2 * np.pi * 1.7 * t) + np.cos(2 * np.pi * 4.1 * t)
    assert summarize(two_sines, TS).pe_order == 4
    # an MLS of period P over >= P + m - 1 samples is persistently exciting of order exactly P
    mls = generate(PrbsSignal(order=6, periods=10), TS)
    assert summarize(mls, TS, max_pe_order=100).pe_order == 63
    assert summarize(mls, TS, max_pe_order=40).pe_order == 40
    noise = generate(GaussianNoiseSignal(duration=10.0), TS, seed=SEED)
    assert summarize(noise, TS, max_pe_order=100).pe_order == 100


def test_pe_order_matches_brute_force_rank():
    # the rank of the explicit lagged data matrix with the same relative tolerance
    # (eigenvalues of phi^T phi are squared singular values of phi: 1e-8 -> 1e-4)
    rng = np.random.default_rng(SEED)
    t = np.arange(300) * TS
    low_rank = 1.0 + np.sin(2 * np.pi * 2.2 * t) + np.sin(2 * np.pi * 7.7 * t + 1.0)
    m = 25
    for u, truth in [(low_rank, 5), (rng.standard_normal(300), m)]:
        phi = np.lib.stride_tricks.sliding_window_view(u, m)[:, ::-1]
        sv = np.linalg.svd(phi, compute_uv=False)
        assert np.count_nonzero(sv > 1e-4 * sv[0]) == truth
        assert pe_order(u, m) == truth


def test_summarize_constant_has_no_crest_or_band():
    d = summarize(np.ones(10), TS).to_dict()
    assert d["crest_factor"] is None
    assert d["band_hz"] is None
    assert d["rms_ac"] == 0.0


# --- config models ----------------------------------------------------------------------------


def test_signal_types_match_union():
    adapter = TypeAdapter(SignalConfig)
    classes = [
        PrbsSignal,
        RandomBinarySignal,
        GaussianNoiseSignal,
        MultisineSignal,
        ChirpSignal,
        StepSignal,
        DoubletSignal,
        Multistep3211Signal,
        TrapezoidSignal,
    ]
    assert tuple(c.model_fields["type"].default for c in classes) == SIGNAL_TYPES
    assert isinstance(
        adapter.validate_python({"type": "3211", "clock_period": 0.1}), Multistep3211Signal
    )


def test_unknown_key_and_negative_duration_rejected():
    adapter = TypeAdapter(SignalConfig)
    with pytest.raises(ValidationError):
        adapter.validate_python({"type": "prbs", "ordr": 7})
    with pytest.raises(ValidationError):
        PrbsSignal(duration=-1.0)
    with pytest.raises(ValidationError):
        MultisineSignal(f_min=5.0, f_max=1.0)
    with pytest.raises(ValidationError):
        PrbsSignal(clock_period=0.1, bandwidth=10.0)
    with pytest.raises(ConfigError, match="duration"):
        parse_signal({"type": "step", "duration": -2})


def test_generate_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="duration"):
        generate(StepSignal(), TS)
    with pytest.raises(ConfigError, match="f1"):
        generate(ChirpSignal(f0=1.0, f1=60.0), TS, duration=1.0)
    with pytest.raises(ConfigError, match="bandwidth"):
        generate(PrbsSignal(bandwidth=1000.0), TS, duration=1.0)
    with pytest.raises(ConfigError, match="n_tones"):
        generate(MultisineSignal(f_min=1.0, f_max=2.0, n_tones=50), TS, duration=1.0)


def test_cfg_duration_overrides_argument():
    assert generate(StepSignal(duration=0.5), TS, duration=2.0).size == 50
    assert generate(StepSignal(), TS, duration=2.0).size == 200
