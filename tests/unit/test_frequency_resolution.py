"""Resolution of the non-parametric estimates against a mode (issue 11, item 4), each against a
known truth: the simulated nozzle (m = 2 kg, k = 6000 N/m, c = 5 N s/m, accelerometer output;
fn = 8.717 Hz, zeta = 0.0228, half-power bandwidth 0.398 Hz, accelerance peak 20.79 dB at
8.722 Hz) and the exact ZOH discretisation of the plant.

Measured over 100 simulated 20 s nozzle records (30 dB SNR), data peak within 1 % and 1 dB of
the truth: h1 with the old default segment (N / 4.5 = 2222 samples, 0.225 Hz) 0 of 100 (1
resolved at all: the coherence dips below 0.9 at the poorly resolved resonance); with the
default from the mode (5000 samples at 75 % overlap) 58 (63 resolved); spa with MATLAB's lag
30 none resolved (coherent only above ~25 Hz), with the default from the mode (5325) 79 (89
resolved). Level error of the resolved h1 peaks -0.44 +/- 0.45 dB, frequency within 0.84 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from sysdiag.data import Channel, IOData
from sysdiag.frequency import FrequencyResponse, coherent_band, spectral_estimate
from sysdiag.frequency.peaks import data_peak
from sysdiag.frequency.resolution import (
    MIN_AVERAGES,
    PEAK_BIAS_TARGET_DB,
    PEAK_BIAS_WARN_DB,
    default_spa_lag,
    default_welch_segment,
    mode_resolution,
    peak_bias_db,
    welch_lag_kernel,
)
from sysdiag.plants.simulate import discretize, simulate

SDOF = {"type": "sdof", "m": 2.0, "k": 6000.0, "c": 5.0, "output": "acceleration"}
TS = 0.002
N_NOZZLE = 10_000  # the 20 s record of configs/nozzle.yaml
FN = np.sqrt(6000.0 / 2.0) / (2 * np.pi)
ZETA = 5.0 / (2 * np.sqrt(6000.0 * 2.0))
BR = 2 * ZETA * FN
#: The accelerance peak of the continuous plant: at fn / sqrt(1 - 2 zeta^2), 1 / (2 zeta
#: sqrt(1 - zeta^2) m).
PEAK_HZ = FN / np.sqrt(1 - 2 * ZETA**2)
PEAK_DB = 20 * np.log10(1.0 / (2 * ZETA * np.sqrt(1 - ZETA**2) * 2.0))
PEAK_FREQ_REL = 0.01
PEAK_LEVEL_DB = 1.0
COHERENT = 0.9
#: The lag-kernel model of the Welch estimate against a noise-free H1 (its remaining error is
#: the leakage noise of 400 000 samples: 0.07-0.14 dB measured).
KERNEL_MODEL_TOL_DB = 0.2
#: peak_bias_db (Lorentzian) against the exact smoothed accelerance at fn (measured 1e-3 dB).
BIAS_FORMULA_TOL_DB = 0.01
#: Simulated records of the seed sweeps and the share of peaks resolved within the tolerance
#: they must reach. Measured over 100 seeds: h1 0.58, spa 0.79 (the old defaults: 0 and 0);
#: the fast sweep (h1 12 seeds: 0.42 measured, spa 6: 1.0) only guards against a collapse.
SWEEP_SEEDS = {"fast": {"h1": 12, "spa": 6}, "slow": {"h1": 100, "spa": 100}}
MIN_WITHIN = {"fast": {"h1": 0.25, "spa": 0.5}, "slow": {"h1": 0.5, "spa": 0.7}}


def _io(u, y) -> IOData:
    return IOData(
        u.reshape(-1, 1),
        y,
        TS,
        [Channel("force", "N", "force", "input")],
        [Channel("accel", "m/s^2", "acceleration", "output")],
    )


def _nozzle(seed: int, n: int = N_NOZZLE, snr_db: float | None = 30.0) -> IOData:
    u = 10.0 * np.random.default_rng(seed).standard_normal(n)
    noise = None if snr_db is None else {"snr_db": snr_db}
    return _io(u, simulate(SDOF, u, TS, noise=noise, seed=seed + 1000).y)


def _impulse_response(n: int) -> np.ndarray:
    ss = discretize(SDOF, TS)
    h, x = np.zeros(n), ss.B[:, 0].copy()
    h[0] = ss.D[0, 0]
    for t in range(1, n):
        h[t] = (ss.C @ x)[0]
        x = ss.A @ x
    return h


def _resolved_peak(fr) -> tuple[float, float, str | None]:
    try:
        bands = coherent_band(fr, COHERENT, 0, 3)
    except Exception:  # noqa: BLE001 - no coherent band: no peak
        bands = []
    return data_peak(fr, 0, 0, bands)


def _within(f_hz: float, db: float) -> bool:
    return abs(f_hz / PEAK_HZ - 1) <= PEAK_FREQ_REL and abs(db - PEAK_DB) <= PEAK_LEVEL_DB


@pytest.fixture(scope="module")
def noise_free_long() -> IOData:
    u = np.random.default_rng(0).standard_normal(400_000)
    return _io(u, simulate(SDOF, u, TS).y)


@pytest.mark.parametrize("nperseg", [2048, 4096, 8192])
def test_welch_h1_is_the_impulse_response_times_the_lag_kernel(noise_free_long, nperseg):
    """E[H1] = sum rho(tau) h[tau] e^(-j w tau ts) for white input (the model of the bias and
    of LSCF's leakage correction), and peak_bias_db is that smoothing at fn."""
    fr = spectral_estimate(noise_free_long, "h1", nperseg=nperseg)
    rho, h = welch_lag_kernel("hann", nperseg), _impulse_response(nperseg)
    f = fr.freq_hz[(fr.freq_hz > 5) & (fr.freq_hz < 15)]
    tau = np.arange(nperseg)
    model = np.exp(-2j * np.pi * np.outer(f, tau) * TS) @ (rho * h)
    got = fr.response[(fr.freq_hz > 5) & (fr.freq_hz < 15), 0, 0]
    assert np.max(np.abs(20 * np.log10(np.abs(got) / np.abs(model)))) < KERNEL_MODEL_TOL_DB
    at_fn = np.exp(-2j * np.pi * FN * tau * TS) @ (rho * h)
    true_fn = np.exp(-2j * np.pi * FN * np.arange(200_000) * TS) @ _impulse_response(200_000)
    exact_bias = 20 * np.log10(abs(at_fn) / abs(true_fn))
    assert peak_bias_db(rho, TS, BR) == pytest.approx(exact_bias, abs=BIAS_FORMULA_TOL_DB)


def test_default_segment_from_the_record_and_the_mode():
    # Without a mode: MATLAB's 8 segments, N / 4.5 at 50 % overlap (as before).
    assert default_welch_segment([N_NOZZLE], TS) == (2222, 1111, "record")
    # The nozzle's 20 s: lengthened for the 0.40 Hz bandwidth, capped to keep the averages.
    nperseg, noverlap, basis = default_welch_segment([N_NOZZLE], TS, "hann", [BR])
    assert (nperseg, noverlap, basis) == (5000, 3750, "modes, capped")
    bias = peak_bias_db(welch_lag_kernel("hann", nperseg), TS, BR)
    assert -PEAK_BIAS_WARN_DB < bias < -PEAK_BIAS_TARGET_DB  # -0.62 dB
    assert peak_bias_db(welch_lag_kernel("hann", 2222), TS, BR) < -2.0  # the old default
    # A long record reaches the bias target; two inputs keep one more average.
    nperseg, _, basis = default_welch_segment([60_000], TS, "hann", [BR])
    assert basis == "record" and nperseg == int(60_000 // 4.5)  # N / 4.5 already resolves it
    nperseg, _, basis = default_welch_segment([20_000], TS, "hann", [BR])
    assert basis == "modes"
    assert abs(peak_bias_db(welch_lag_kernel("hann", nperseg), TS, BR)) <= PEAK_BIAS_TARGET_DB
    two, _, _ = default_welch_segment([N_NOZZLE], TS, "hann", [BR], n_inputs=2)
    assert two < 5000


def test_spa_default_lag_resolves_the_nozzle_resonance():
    """The issue's SPA case: MATLAB's lag min(N / 10, 30) leaves the nozzle coherent only far
    above its resonance; the default from the mode resolves the peak."""
    data = _nozzle(0)
    grid = np.geomspace(0.25, 250.0, 500)
    old = spectral_estimate(data, "spa", freq_hz=grid)
    assert old.info["lag"] == 30 and old.info["setting_from"] == "record"
    assert coherent_band(old, COHERENT, 0, 3)[0][0] > 20.0
    assert np.isnan(_resolved_peak(old)[0])
    lag, basis = default_spa_lag([N_NOZZLE], TS, [BR])
    fr = spectral_estimate(data, "spa", freq_hz=grid, bandwidths_hz=[BR])
    assert fr.info["lag"] == lag and fr.info["setting_from"] == basis == "modes, capped"
    assert fr.n_averages >= MIN_AVERAGES
    f_hz, db, note = _resolved_peak(fr)
    assert note is None and _within(f_hz, db), (f_hz, db)
    (res,) = mode_resolution("spa", fr.info, TS, fr.freq_hz, [(FN, ZETA)])
    assert abs(res["peak_bias_db"]) < PEAK_BIAS_WARN_DB


def test_a_peak_on_the_edge_of_a_coherent_band_is_not_resolved():
    f = np.linspace(8.0, 9.5, 16)
    mag = 1.0 / np.sqrt(1 + ((f - 8.7) / 0.2) ** 2)
    coh = np.full((f.size, 1, 1), 0.95)
    coh[(f > 8.45) & (f < 8.95)] = 0.5  # the coherence dip of a poorly resolved resonance
    fr = FrequencyResponse(f, mag.reshape(-1, 1, 1), "h1", ["u"], ["y"], coherence=coh)
    bands = coherent_band(fr, COHERENT, 0, 3)
    f_hz, db, note = data_peak(fr, 0, 0, bands)
    assert np.isnan(f_hz) and np.isnan(db)
    assert "edge of the coherent band" in note and "no resolved peak" in note
    assert data_peak(fr, 0, 0, [])[2] == "no coherent band"


def test_a_resolved_peak_is_interpolated_exactly_for_a_lorentzian():
    f0, a, level = 8.7173, 0.199, 10.95
    f = np.arange(7.0, 10.5, 0.1)  # two bins per half-power bandwidth, f0 between bins
    h = level / (1 + 1j * (f - f0) / a)
    fr = FrequencyResponse(f, h.reshape(-1, 1, 1), "etfe", ["u"], ["y"])
    f_hz, db, note = data_peak(fr, 0, 0, None)
    assert note is None
    assert f_hz == pytest.approx(f0, rel=1e-9)
    assert db == pytest.approx(20 * np.log10(level), abs=1e-9)


def _sweep(method: str, seeds: int) -> float:
    """Share of simulated nozzle records whose default estimate resolves the peak within the
    tolerance of the truth."""
    grid = np.geomspace(0.25, 250.0, 500)
    within = 0
    for seed in range(seeds):
        fr = spectral_estimate(
            _nozzle(seed), method, freq_hz=grid if method == "spa" else None, bandwidths_hz=[BR]
        )
        f_hz, db, note = _resolved_peak(fr)
        within += note is None and _within(f_hz, db)
    return within / seeds


@pytest.mark.parametrize("method", ["h1", "spa"])
def test_default_resolution_over_seeds_fast(method):
    assert _sweep(method, SWEEP_SEEDS["fast"][method]) >= MIN_WITHIN["fast"][method]


@pytest.mark.slow
@pytest.mark.parametrize("method", ["h1", "spa"])
def test_default_resolution_over_seeds(method):
    assert _sweep(method, SWEEP_SEEDS["slow"][method]) >= MIN_WITHIN["slow"][method]
