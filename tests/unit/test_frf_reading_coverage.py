"""The nozzle paper's FRF reading against the simulated nozzle: values and 95 % intervals.

The nozzle is the SDOF of configs/nozzle.yaml (m = 2 kg, k = 6000 N/m, c = 5 N s/m: fn = 8.7173
Hz, zeta = 0.02282, half-power bandwidth 0.398 Hz) sampled at 2 ms with a zero-order-held
force, 30 dB output SNR, observed as displacement, velocity and acceleration. Three FRFs are
read: (a) an identified OE model's (``sdof_from_model(method="frf-reading")``), (b) H1 (Welch)
estimates of 20 s records of a white 10 N force, (c) periodic estimates of a random-phase
multisine. Over seeds the 95 % intervals of fn, zeta, m, k, c must cover the truth 88 to 99
times in 100 (slow tests); the default run checks 20 seeds against a binomial band and the
intervals' width against the scatter of the estimates.
"""

from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from sysdiag.data import Channel, IOData
from sysdiag.frequency import FrequencyResponse, periodic_estimate, spectral_estimate
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.pem.estimator import fit_pem
from sysdiag.model.delta import Z95
from sysdiag.params.config import ExtractParamsConfig
from sysdiag.params.frf_measured import frf_band, frf_sdof_parameters
from sysdiag.params.sdof import sdof_from_model
from sysdiag.plants.simulate import discretize, simulate
from sysdiag.signals.generate import generate

TS = 0.002
N_SAMPLES = 10_000  # 20 s
M, K, C = 2.0, 6000.0, 5.0
TRUTH = {
    "m": M,
    "k": K,
    "c": C,
    "fn_hz": np.sqrt(K / M) / (2 * np.pi),
    "zeta": C / (2 * np.sqrt(K * M)),
}
NAMES = ("fn_hz", "zeta", "m", "k", "c")
QUANTITIES = ("displacement", "velocity", "acceleration")
UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2"}
FORCE_STD = 10.0
SNR_DB = 30.0
OE = {
    "displacement": IdentifyConfig(structure="oe", nb=2, nf=2, nk=1),
    "velocity": IdentifyConfig(structure="oe", nb=2, nf=2, nk=1),
    "acceleration": IdentifyConfig(structure="oe", nb=3, nf=2, nk=0),
}
#: H1 settings: the segment ``bode`` chooses for the nozzle's half-power bandwidth (0.1 Hz
#: lines, 5 segments at 75 % overlap, 2.9 effective averages) and the record-only default
#: (N / 4.5: 0.225 Hz lines, coarser than the bandwidth, 8 segments at 50 %).
H1_RESOLVED = {"nperseg": 5000, "noverlap": 3750}
H1_COARSE = {"nperseg": None, "noverlap": None}
#: A random-phase multisine 0.2-100 Hz with 4 s periods (0.25 Hz lines, coarser than the
#: bandwidth), 7 periods of which the first 2 are dropped: the resonance decays with 1 / (zeta
#: wn) = 0.8 s, and one dropped period leaves 0.7 % of its response in the next (coverage of
#: fn then falls to 84 of 100).
MULTISINE = {
    "type": "multisine",
    "amplitude": FORCE_STD,
    "f_min": 0.2,
    "f_max": 100.0,
    "period": 4.0,
    "periods": 7,
    "phases": "random",
}
PERIOD_SAMPLES, DROP_PERIODS = 2000, 2
#: Exact models and noise-free periodic lines: the reading removes the hold and the grid.
EXACT_READING_TOL = 1e-6
#: Coverage over 100 seeds, as specified; Binomial(100, 0.95) gives P(<= 87) = 0.15 %,
#: P(100) = 0.59 %.
COVERAGE_BAND = (88, 99)
N_SLOW_SEEDS = 100
#: 20 seeds in the default run: Binomial(20, 0.95) gives P(<= 13) = 3.4e-5 per value, so the
#: 60 values checked fail together with probability 0.2 % when the intervals are right.
N_FAST_SEEDS = 20
FAST_MIN_COVERED = 14
#: The mean interval half-width over z95 against the root-mean-square error over 20 seeds:
#: 1 when the intervals fit the scatter; the 1e-4 points of the sampling distribution of the
#: RMS of 20 normal errors put the ratio within 0.63 to 1.9.
WIDTH_RATIO_BAND = (0.6, 1.9)
FAST_DRAWS = 100


@pytest.fixture(autouse=True)
def _one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _io(u, y, quantity: str) -> IOData:
    return IOData(
        np.asarray(u, dtype=float).reshape(-1, 1),
        y,
        TS,
        [Channel("force", "N", "force", "input")],
        [Channel("x", UNITS[quantity], quantity, "output")],
        0.0,
        {"simulation": {}},
    )


def _plant(quantity: str) -> dict:
    return {"type": "sdof", "m": M, "k": K, "c": C, "output": quantity}


def _random_record(seed: int, quantity: str) -> IOData:
    u = FORCE_STD * np.random.default_rng([seed, 1]).standard_normal(N_SAMPLES)
    res = simulate(_plant(quantity), u, TS, noise={"snr_db": SNR_DB}, seed=seed)
    return _io(res.u_applied, res.y, quantity)


def _multisine_record(seed: int, quantity: str, snr_db: float | None = SNR_DB) -> IOData:
    u = generate(MULTISINE, TS, seed=seed)
    noise = None if snr_db is None else {"snr_db": snr_db}
    res = simulate(_plant(quantity), u, TS, noise=noise, seed=[seed, 2])
    return _io(res.u_applied, res.y, quantity)


def _read_frf(fr: FrequencyResponse, quantity: str, n_boot: int):
    """What ``extract-params`` does with a frf written by ``bode`` from simulated data."""
    fr.info["zoh_inputs"] = True  # bode records that simulated datasets hold their input
    ep = ExtractParamsConfig(quantity=quantity, n_boot=n_boot)
    band, _ = frf_band(fr, ep, "frf.csv")
    sel = (fr.freq_hz >= band[0]) & (fr.freq_hz <= band[1])
    return frf_sdof_parameters(fr, ep, sel, quantity)


def _reading(kind: str, seed: int, quantity: str, n_boot: int = 200):
    if kind == "model":
        model = fit_pem(_random_record(seed, quantity), OE[quantity])
        return sdof_from_model(model, quantity, method="frf-reading")
    if kind == "periodic":
        data = _multisine_record(seed, quantity)
        return _read_frf(periodic_estimate(data, PERIOD_SAMPLES, DROP_PERIODS), quantity, n_boot)
    settings = H1_RESOLVED if kind == "h1_resolved" else H1_COARSE
    fr = spectral_estimate(_random_record(seed, quantity), "h1", **settings)
    return _read_frf(fr, quantity, n_boot)


def _coverage(kind: str, quantity: str, seeds, n_boot: int = 200):
    """Per value: truth inside the interval (count) and half-width / z95 over the RMS error."""
    covered = {n: 0 for n in NAMES}
    half, err = {n: [] for n in NAMES}, {n: [] for n in NAMES}
    for seed in seeds:
        p = _reading(kind, seed, quantity, n_boot)
        for n in NAMES:
            lo, hi = p.parameters[n]["ci95"]
            covered[n] += lo <= TRUTH[n] <= hi
            half[n].append((hi - lo) / 2 / Z95)
            err[n].append(p.value(n) - TRUTH[n])
    ratio = {n: np.mean(half[n]) / np.sqrt(np.mean(np.square(err[n]))) for n in NAMES}
    return covered, ratio


# --- exact responses: nothing left to cover ------------------------------------------------------


def _exact_model(quantity: str):
    from scipy import signal

    from sysdiag.model.types import Model, PolyBlock

    d = discretize(_plant(quantity), TS)
    num, den = signal.ss2tf(d.A, d.B, d.C, d.D)
    num = num[0]
    nk = int(np.argmax(np.abs(num) > 1e-12 * np.max(np.abs(num))))
    blk = PolyBlock([1.0], [num[nk:]], [1.0], [1.0], [den], [nk])
    return Model(
        "oe",
        TS,
        [Channel("force", "N", "force", "input")],
        [Channel("x", UNITS[quantity], quantity, "output")],
        poly=[blk],
        covariance=1e-14 * np.eye(blk.parameter_vector().size),
    )


@pytest.mark.parametrize("quantity", QUANTITIES)
def test_reading_of_an_exact_model_is_exact(quantity):
    """The ZOH model lags the plant by half a sample: read raw, its -90 degree crossing is
    8.7063 Hz (-0.125 %); read on its continuous equivalent, every value is exact."""
    p = sdof_from_model(_exact_model(quantity), method="frf-reading")
    for n in NAMES:
        assert p.value(n) == pytest.approx(TRUTH[n], rel=EXACT_READING_TOL), n
        lo, hi = p.parameters[n]["ci95"]
        assert lo <= TRUTH[n] <= hi, n


@pytest.mark.parametrize("quantity", QUANTITIES)
def test_reading_of_noise_free_periodic_lines_is_exact(quantity):
    """0.25 Hz lines of the held plant: the raw reading is off by the grid and the hold (fn
    -0.25 %, c +1.5 % on displacement); the fitted curve reads the plant itself."""
    fr = periodic_estimate(_multisine_record(0, quantity, snr_db=None), PERIOD_SAMPLES, 2)
    fr.info["zoh_inputs"] = True
    ep = ExtractParamsConfig(quantity=quantity, band_hz=(0.2, 100.0))
    p = frf_sdof_parameters(fr, ep, fr.freq_hz <= 100.0, quantity)
    for n in NAMES:
        assert p.value(n) == pytest.approx(TRUTH[n], rel=EXACT_READING_TOL), n


# --- coverage over seeds -------------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["model", "h1_resolved", "h1_coarse", "periodic"])
@pytest.mark.parametrize("quantity", QUANTITIES)
def test_interval_coverage_20_seeds(kind, quantity):
    covered, ratio = _coverage(kind, quantity, range(N_FAST_SEEDS), FAST_DRAWS)
    for n in NAMES:
        assert covered[n] >= FAST_MIN_COVERED, (n, covered[n], ratio[n])
        assert WIDTH_RATIO_BAND[0] <= ratio[n] <= WIDTH_RATIO_BAND[1], (n, covered[n], ratio[n])


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["model", "h1_resolved", "h1_coarse", "periodic"])
@pytest.mark.parametrize("quantity", QUANTITIES)
def test_interval_coverage_100_seeds(kind, quantity):
    covered, _ = _coverage(kind, quantity, range(N_SLOW_SEEDS))
    for n in NAMES:
        assert COVERAGE_BAND[0] <= covered[n] <= COVERAGE_BAND[1], (n, covered[n])
