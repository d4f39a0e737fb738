"""Non-parametric frequency-response estimates from data, each against a known truth.

Truths: the exact ZOH-discretised plant (``sysdiag.plants.simulate.discretize``) evaluated by
python-control, scipy's own Welch estimates, and for the impact-hammer recording the internal
consistency of H1 and H2.

Segment length of the SDOF test (fn = 8.72 Hz, zeta = 0.023, half-power bandwidth
``Br = 2 zeta fn = 0.40 Hz`` at 500 Hz): the Hann-window leakage bias of H1 at the resonance peak
is about ``-(4/3) (df / Br)^2`` in relative magnitude. Measured over 20 seeds (noise-free
output, N = 1e5, 75 % overlap) the peak bias is -2.10 dB at nperseg = 2048, -0.79 dB at 4096,
-0.27 dB at 8192 (theory -0.28) and -0.06 dB at 16384; longer segments leave fewer averages
(n_d = 23.6 at 8192 / 75 %, 11.2 at 16384), whose random error at coherence 0.9 exceeds 0.5 dB.
nperseg = 8192 with 75 % overlap balances the two.
"""

from __future__ import annotations

from pathlib import Path
from statistics import NormalDist

import control
import numpy as np
import pytest
from scipy import signal

from sysdiag.data import Channel, IOData
from sysdiag.errors import ConfigError, EstimationError, InputDataError
from sysdiag.frequency import (
    coherent_band,
    frf_columns,
    periodic_estimate,
    spectral_estimate,
    welch_spectra,
)
from sysdiag.plants.simulate import discretize, simulate

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
IMPACT = DATA / "pyfrf_impact"

SDOF = {"type": "sdof", "m": 2, "k": 6000, "c": 5, "output": "acceleration"}
SDOF_TS = 0.002
SDOF_FN = 8.717  # Hz, sqrt(k/m) / 2 pi
SDOF_N = 100_000
SDOF_NPERSEG = 8192
SDOF_NOVERLAP = 6144
SMOOTH = {"type": "polynomial", "ts": 1.0, "A": [1, -1.2, 0.5], "B": [0.5, 0.3], "nk": 1}

COHERENT = 0.9
H1_TOL_DB = 0.5
H1_TOL_FRACTION = 0.995  # share of coherent frequencies within H1_TOL_DB (random error remains)
STRICT_COHERENCE = 0.99  # above it the random error alone is far below H1_TOL_DB
RESONANCE_HALF_WIDTH = 1.0  # Hz around fn where the leakage bias is checked
MIN_COVERAGE = 0.90
SCIPY_EXACT = 1e-10
NOISE_FREE_COHERENCE = 1e-6
SMOOTH_TOL_DB = 1.0
SMOOTH_TOL_DEG = 6.0
PERIODIC_TOL_DB = 1.0
BIN_TOL = 1  # frequency bins


def _sdof_truth(freq_hz: np.ndarray) -> np.ndarray:
    sys = discretize(SDOF, SDOF_TS).to_control()
    return control.frequency_response(sys, 2 * np.pi * freq_hz, squeeze=False).complex[0, 0]


def _smooth_truth(freq_hz: np.ndarray) -> np.ndarray:
    sys = discretize(SMOOTH, 1.0).to_control()
    return control.frequency_response(sys, 2 * np.pi * freq_hz, squeeze=False).complex[0, 0]


def _io(u, y, ts) -> IOData:
    return IOData(
        u,
        y,
        ts,
        [Channel("force", "N", "force", "input")],
        [Channel("accel", "m/s^2", "acceleration", "output")],
    )


@pytest.fixture(scope="module")
def sdof_record() -> IOData:
    rng = np.random.default_rng(2024)
    u = rng.standard_normal(SDOF_N)
    sim = simulate(SDOF, u, SDOF_TS, noise={"snr_db": 30.0}, seed=7)
    return _io(u, sim.y, SDOF_TS)


def _inside(fr, truth_db: np.ndarray) -> np.ndarray:
    return (fr.mag_db_low[:, 0, 0] <= truth_db) & (truth_db <= fr.mag_db_high[:, 0, 0])


def test_h1_sdof_within_half_db_where_coherent(sdof_record):
    """Measured (this seed): 4042 of 4096 bins coherent (3.2 - 250 Hz), all within 0.5 dB (max
    0.45 dB at 3.72 Hz, coherence 0.94, on the low-frequency edge where the random error
    dominates), max 0.27 dB within 1 Hz of the resonance (peak-bin leakage bias -0.27 dB),
    95 % band coverage 0.936 (magnitude) and 0.941 (phase). Over 20 other seeds: at least
    99.8 % of the coherent bins within 0.5 dB (the rest at the low-coherence edge, inside
    their band), at most 0.38 dB near the resonance, coverage 0.934 - 0.95."""
    fr = spectral_estimate(sdof_record, "h1", nperseg=SDOF_NPERSEG, noverlap=SDOF_NOVERLAP)
    truth_db = 20 * np.log10(np.abs(_sdof_truth(fr.freq_hz)))
    err = fr.magnitude_db()[:, 0, 0] - truth_db
    coh = fr.coherence[:, 0, 0]
    coherent = coh > COHERENT
    assert coherent.mean() > 0.95  # 2.7 .. 250 Hz
    within = np.abs(err[coherent]) <= H1_TOL_DB
    assert within.mean() >= H1_TOL_FRACTION
    assert np.all(np.abs(err[coh > STRICT_COHERENCE]) <= H1_TOL_DB)
    near = coherent & (np.abs(fr.freq_hz - SDOF_FN) < RESONANCE_HALF_WIDTH)
    assert near.sum() > 20 and np.all(np.abs(err[near]) <= H1_TOL_DB)
    assert _inside(fr, truth_db)[coherent].mean() >= MIN_COVERAGE
    assert fr.n_averages == pytest.approx(23.6, abs=0.1)
    phase_err = np.degrees(np.angle(fr.response[:, 0, 0] / _sdof_truth(fr.freq_hz)))
    in_phase = np.abs(phase_err) <= (fr.phase_deg_high - fr.phase_deg_low)[:, 0, 0] / 2
    assert in_phase[coherent].mean() >= MIN_COVERAGE
    band = coherent_band(fr, COHERENT, min_points=50)
    assert band[0][0] < 3.5 and band[-1][1] == pytest.approx(250.0)


def test_h1_equals_scipy_welch_and_coherence(monkeypatch):
    rng = np.random.default_rng(0)
    u = rng.standard_normal(5000)
    y = signal.lfilter([0.5, 0.3], [1, -1.2, 0.5], u) + 0.3 * rng.standard_normal(5000)
    data = _io(u, y, 0.01)
    fr = spectral_estimate(data, "h1", window="hamming", nperseg=500, noverlap=250)
    f, pxy = signal.csd(u, y, fs=100.0, window="hamming", nperseg=500, noverlap=250)
    _, pxx = signal.welch(u, fs=100.0, window="hamming", nperseg=500, noverlap=250)
    _, cxy = signal.coherence(u, y, fs=100.0, window="hamming", nperseg=500, noverlap=250)
    np.testing.assert_allclose(fr.freq_hz, f[1:])
    np.testing.assert_allclose(fr.response[:, 0, 0], (pxy / pxx)[1:], rtol=SCIPY_EXACT)
    np.testing.assert_allclose(fr.coherence[:, 0, 0], cxy[1:], rtol=SCIPY_EXACT)
    sp = welch_spectra(data, "hamming", 500, 250)
    np.testing.assert_allclose(sp.suu[:, 0, 0].real, pxx[1:], rtol=SCIPY_EXACT)
    h2 = spectral_estimate(data, "h2", window="hamming", nperseg=500, noverlap=250)
    _, pyy = signal.welch(y, fs=100.0, window="hamming", nperseg=500, noverlap=250)
    np.testing.assert_allclose(h2.response[:, 0, 0], (pyy / np.conj(pxy))[1:], rtol=SCIPY_EXACT)
    hv = spectral_estimate(data, "hv", window="hamming", nperseg=500, noverlap=250)
    np.testing.assert_allclose(
        np.abs(hv.response), np.sqrt(np.abs(fr.response) * np.abs(h2.response)), rtol=1e-12
    )
    np.testing.assert_allclose(np.angle(hv.response), np.angle(fr.response), atol=1e-12)
    monkeypatch.setattr("sysdiag.frequency.spectra.BLOCK_ELEMENTS", 1000)  # 1 segment a block
    blocked = spectral_estimate(data, "h1", window="hamming", nperseg=500, noverlap=250)
    np.testing.assert_allclose(blocked.response, fr.response, rtol=SCIPY_EXACT)
    # H1 <= Hv <= H2 in magnitude (coherence <= 1)
    assert np.all(np.abs(fr.response) <= np.abs(hv.response) * (1 + 1e-12))
    assert np.all(np.abs(hv.response) <= np.abs(h2.response) * (1 + 1e-12))


def test_random_error_band_is_bendat_piersol():
    rng = np.random.default_rng(1)
    u = rng.standard_normal(4096)
    y = signal.lfilter([1.0, 0.5], [1.0], u) + rng.standard_normal(4096)
    fr = spectral_estimate(_io(u, y, 1.0), "h1", window="boxcar", nperseg=256, noverlap=0)
    assert fr.n_averages == 16  # no overlap: independent segments
    g2 = fr.coherence[:, 0, 0]
    eps = np.sqrt(1 - g2) / (np.sqrt(g2) * np.sqrt(2 * 16))
    mag = np.abs(fr.response[:, 0, 0])
    np.testing.assert_allclose(fr.std_mag[:, 0, 0], eps * mag, rtol=1e-9)
    np.testing.assert_allclose(fr.std_phase[:, 0, 0], np.degrees(eps), rtol=1e-9)
    z = NormalDist().inv_cdf(0.975)
    np.testing.assert_allclose(fr.mag_db_high[:, 0, 0], 20 * np.log10(mag * (1 + z * eps)))
    np.testing.assert_array_equal(fr.band_valid[:, 0, 0], eps <= 0.2)


def _periodic_noise(length: int, periods: int, seed: int) -> np.ndarray:
    return np.tile(np.random.default_rng(seed).standard_normal(length), periods)


def test_coherence_noise_free_is_one_and_low_at_0_db():
    length, periods = 512, 9
    u = _periodic_noise(length, periods, seed=4)
    clean = simulate(SMOOTH, u, 1.0).y_clean
    steady = _io(u, clean, 1.0).select(length)  # first period is the transient
    fr = spectral_estimate(steady, "h1", window="boxcar", nperseg=length, noverlap=0)
    assert np.max(1 - fr.coherence) < NOISE_FREE_COHERENCE
    # with a Hann window on the same steady response the leakage costs at most 1e-3
    rng = np.random.default_rng(5)
    w = rng.standard_normal(20_000)
    hann = spectral_estimate(_io(w, simulate(SMOOTH, w, 1.0).y_clean, 1.0), "h1", nperseg=1024)
    assert 1 - hann.coherence.min() < 2e-3
    noisy = simulate(SMOOTH, w, 1.0, noise={"snr_db": 0.0}, seed=6).y
    low = spectral_estimate(_io(w, noisy, 1.0), "h1", nperseg=1024)
    assert np.median(low.coherence) < 0.6 and np.mean(low.coherence) < 0.6


@pytest.fixture(scope="module")
def smooth_record() -> IOData:
    rng = np.random.default_rng(11)
    u = rng.standard_normal(8192)
    return _io(u, simulate(SMOOTH, u, 1.0, noise={"snr_db": 40.0}, seed=12).y, 1.0)


@pytest.mark.parametrize(
    ("method", "kwargs"),
    [("etfe", {"smoothing": 65}), ("spa", {}), ("spa", {"lag": 60})],
    ids=["etfe-smoothed", "spa-default", "spa-lag60"],
)
def test_etfe_and_spa_on_smooth_plant(smooth_record, method, kwargs):
    """Measured maximal errors: ETFE (65-bin Hann smoothing, n_d = 44) 0.34 dB / 3.0 deg; spa
    with MATLAB's default M = 30 0.44 dB / 2.6 deg, dominated by the lag-window bias (its
    random-error band covers the truth at only 77 % of the frequencies); spa M = 60 0.13 dB /
    1.3 deg (coverage 96 %)."""
    fr = spectral_estimate(smooth_record, method, **kwargs)
    g = _smooth_truth(fr.freq_hz)
    err_db = fr.magnitude_db()[:, 0, 0] - 20 * np.log10(np.abs(g))
    err_deg = np.degrees(np.angle(fr.response[:, 0, 0] / g))
    assert np.max(np.abs(err_db)) < SMOOTH_TOL_DB
    assert np.max(np.abs(err_deg)) < SMOOTH_TOL_DEG
    assert fr.method == method and np.min(fr.coherence) > COHERENT
    if method == "spa":
        assert fr.freq_hz.size == 128 and fr.freq_hz[-1] == pytest.approx(0.5)
        assert fr.info["lag"] == kwargs.get("lag", 30)


def test_raw_etfe_of_periodic_steady_state_is_exact():
    length = 1024
    u = _periodic_noise(length, 4, seed=8)
    y = simulate(SMOOTH, u, 1.0).y_clean
    fr = spectral_estimate(_io(u, y, 1.0).select(length, 2 * length), "etfe", detrend=False)
    assert fr.coherence is None and not fr.has_band
    np.testing.assert_allclose(fr.response[:, 0, 0], _smooth_truth(fr.freq_hz), rtol=1e-9)


def _multisine(length: int, bins: np.ndarray, seed: int) -> np.ndarray:
    spec = np.zeros(length // 2 + 1, complex)
    spec[bins] = np.exp(2j * np.pi * np.random.default_rng(seed).random(bins.size))
    x = np.fft.irfft(spec, length)
    return x / x.std()


def test_periodic_estimate_of_multisine():
    """8 periods of 1024 samples (200 odd bins excited), the first dropped, 30 dB output SNR:
    max error 0.79 dB, band coverage 95.5 %; without noise exact to 3e-15."""
    length, bins = 1024, np.arange(1, 400, 2)
    u = np.tile(_multisine(length, bins, seed=9), 8)
    sim = simulate(SMOOTH, u, 1.0, noise={"snr_db": 30.0}, seed=10)
    fr = periodic_estimate(_io(u, sim.y, 1.0), length, drop_first=1)
    np.testing.assert_array_equal(fr.info["bins"], bins)
    assert fr.n_averages == 7 and fr.freq_hz == pytest.approx(bins / length)
    g = _smooth_truth(fr.freq_hz)
    truth_db = 20 * np.log10(np.abs(g))
    coherent = fr.coherence[:, 0, 0] > COHERENT
    assert coherent.mean() > 0.5
    assert np.max(np.abs(fr.magnitude_db()[coherent, 0, 0] - truth_db[coherent])) < PERIODIC_TOL_DB
    assert _inside(fr, truth_db).mean() >= MIN_COVERAGE
    exact = periodic_estimate(_io(u, sim.y_clean, 1.0), length)
    np.testing.assert_allclose(exact.response[:, 0, 0], g, rtol=1e-10)


def test_multi_input_h1_recovers_both_paths():
    rng = np.random.default_rng(13)
    u = rng.standard_normal((40_000, 2))
    plant = {
        "type": "polynomial",
        "ts": 1.0,
        "A": [1, -0.5],
        "B": [[1.0], [0.2, 0.6]],
        "nk": [1, 0],
    }
    sim = simulate(plant, u, 1.0, noise={"snr_db": 30.0}, seed=14)
    fr = spectral_estimate(IOData(u, sim.y, 1.0), "h1", nperseg=256)
    sys = discretize(plant, 1.0).to_control()
    g = control.frequency_response(sys, 2 * np.pi * fr.freq_hz, squeeze=False).complex
    err = np.abs(fr.response - g.transpose(2, 0, 1)) / np.abs(g.transpose(2, 0, 1))
    assert np.max(err) < 0.1
    assert fr.multiple_coherence.shape == (fr.freq_hz.size, 1)
    assert np.min(fr.multiple_coherence) > 0.95
    assert np.max(fr.coherence) < 0.99  # each input alone explains only part of the output
    assert np.all(fr.std_mag > 0)


def test_spectral_errors():
    rng = np.random.default_rng(0)
    data = _io(rng.standard_normal(1000), rng.standard_normal(1000), 1.0)
    with pytest.raises(ConfigError, match="unknown method"):
        spectral_estimate(data, "h3")
    with pytest.raises(ConfigError, match="nperseg"):
        spectral_estimate(data, nperseg=2000)
    with pytest.raises(ConfigError, match="noverlap"):
        spectral_estimate(data, nperseg=100, noverlap=100)
    with pytest.raises(ConfigError, match="window"):
        spectral_estimate(data, window="nope")
    two = IOData(rng.standard_normal((1000, 2)), rng.standard_normal(1000), 1.0)
    with pytest.raises(ConfigError, match="hv"):
        spectral_estimate(two, "hv")
    with pytest.raises(ConfigError, match="h2"):
        spectral_estimate(two, "h2")
    with pytest.raises(ConfigError, match="unsmoothed ETFE"):
        spectral_estimate(two, "etfe")
    with pytest.raises(InputDataError, match="record 2: sample time 2 s differs from record 1's"):
        spectral_estimate([data, _io(data.u, data.y, 2.0)])
    with pytest.raises(ConfigError, match="one input"):
        periodic_estimate(two, 100)
    with pytest.raises(InputDataError, match="periods"):
        periodic_estimate(data, 500, drop_first=1)
    with pytest.raises(EstimationError, match="no excited"):
        periodic_estimate(_io(np.ones(1000), data.y, 1.0), 100)


# -- impact hammer (real data) -------------------------------------------------------------------


def _impact_hits() -> list[IOData]:
    if not IMPACT.is_dir():
        pytest.skip(f"impact data {IMPACT} not present")
    hits = []
    for k in range(1, 6):
        path = IMPACT / f"measurements_{k}.npy"
        if not path.is_file():
            pytest.skip(f"{path.name} not in the shared data")
        arr = np.load(path)
        ts = (arr[0, -1] - arr[0, 0]) / (arr.shape[1] - 1)
        hits.append(
            IOData(
                arr[1],
                arr[2],
                ts,
                [Channel("force", "N", "force", "input")],
                [Channel("response", "", "other", "output")],
            )
        )
    return hits


IMPACT_BAND = (10.0, 5000.0)  # Hz, where the hammer puts energy (force spectrum -17 dB at 5 kHz)
IMPACT_PEAK_PROMINENCE = 6.0  # dB
#: Strong peaks (>= 24 dB, prominence >= 20 dB) found with both windows by H1 and H2, Hz.
IMPACT_MAIN_PEAKS = [810, 851, 900, 2640, 3035, 3669, 4128, 4164, 4392]
#: Every H1 peak in 10 Hz - 5 kHz with the exponential window, Hz.
IMPACT_EXP_PEAKS = [810, 851, 900, 1518, 2640, 3008, 3035, 3062, 3669, 4128, 4164, 4392, 4469]
MAIN_PEAK_COHERENCE = 0.99


def _peaks(fr, band) -> np.ndarray:
    sel = (fr.freq_hz >= band[0]) & (fr.freq_hz <= band[1])
    idx, _ = signal.find_peaks(fr.magnitude_db()[sel, 0, 0], prominence=IMPACT_PEAK_PROMINENCE)
    return fr.freq_hz[sel][idx]


def _nearest(values: np.ndarray, f: float) -> float:
    return float(values[np.argmin(np.abs(values - f))])


@pytest.mark.parametrize("window", ["exponential", "boxcar"])
def test_impact_h1_h2_over_five_hits(window):
    """One 1 s segment per hit (25.6 kHz, 1 Hz bins), spectra averaged over the 5 hits, no
    detrending. Exponential window (decay to e^-5 at the record end, on force and response):
    coherence > 0.9 at 99.6 % of 10 Hz - 5 kHz and the 13 H1 and H2 peaks coincide. Boxcar:
    98.4 % coherent; H1 and H2 differ only around the 3.17 kHz antiresonance (coherence down
    to 0.08), every H1 peak where the coherence exceeds 0.9 has an H2 peak within one bin."""
    hits = _impact_hits()
    n = hits[0].n_samples
    win = ("exponential", 0, n / 5.0) if window == "exponential" else "boxcar"
    kw = {"window": win, "nperseg": n, "detrend": False}
    h1 = spectral_estimate(hits, "h1", **kw)
    h2 = spectral_estimate(hits, "h2", **kw)
    df = h1.info["resolution_hz"]
    assert h1.n_averages == 5 and df == pytest.approx(1.0, rel=1e-6)
    sel = (h1.freq_hz >= IMPACT_BAND[0]) & (h1.freq_hz <= IMPACT_BAND[1])
    coherent = h1.coherence[sel, 0, 0] > COHERENT
    assert coherent.mean() > (0.99 if window == "exponential" else 0.98)
    p1, p2 = _peaks(h1, IMPACT_BAND), _peaks(h2, IMPACT_BAND)
    coh_at = np.interp(p1, h1.freq_hz, h1.coherence[:, 0, 0])
    for f in p1[coh_at > COHERENT]:
        assert abs(_nearest(p2, f) - f) <= BIN_TOL * df
    bands = coherent_band(h1, COHERENT, min_points=10)
    for f in IMPACT_MAIN_PEAKS:
        f1 = _nearest(p1, f)
        assert abs(f1 - f) <= BIN_TOL * df and abs(_nearest(p2, f1) - f1) <= BIN_TOL * df
        assert np.interp(f1, h1.freq_hz, h1.coherence[:, 0, 0]) > MAIN_PEAK_COHERENCE
        assert any(a <= f1 <= b for a, b in bands)
    if window == "exponential":
        np.testing.assert_allclose(p1, IMPACT_EXP_PEAKS, atol=BIN_TOL * df)
        np.testing.assert_allclose(p2, p1, atol=BIN_TOL * df)
    cols = frf_columns(h1)
    assert "coherence_response/force_N" in cols and "mag_db_low_response/force_N" in cols
