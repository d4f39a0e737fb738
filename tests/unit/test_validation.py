"""Model validation against known truths: residual statistics under their null hypotheses,
the sampling-rate diagnosis of plants sampled at known multiples of their bandwidth, a closed
loop with a 5 % feedback path, model checks, and the real dryer data of DaISy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter
from threadpoolctl import threadpool_limits

from sysdiag.artifacts.jsonio import dumps
from sysdiag.data import Channel, IOData
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.registry import fit
from sysdiag.model.types import Model, PolyBlock
from sysdiag.plants.simulate import simulate as plant_simulate
from sysdiag.signals.generate import generate
from sysdiag.stats.whiteness import autocorrelation
from sysdiag.validation.config import ValidateConfig
from sysdiag.validation.residuals import Segment, allowed_outside, independence, whiteness
from sysdiag.validation.signals import psd_comparison, ranges
from sysdiag.validation.validate import validate

DATA_DIR = Path(__file__).resolve().parents[2].parent / "shared" / "data"
DRYER = DATA_DIR / "daisy_dryer" / "dryer.dat"

CFG = ValidateConfig()
#: Monte Carlo false-alarm rates under the null must stay below this. Measured over 1000 runs:
#: whiteness 2.9 % (Ljung-Box at 1 % or more than 3 of 25 lags outside the 95 % band),
#: independence 0.5 % and feedback 0.3 % (chi-square at 1 %) against a smooth input.
FALSE_ALARM_MAX = 0.09
MC_RUNS = 300
#: The recommended rate must be within this factor of ten times the true bandwidth.
RATE_FACTOR = 2.0


def _white(n, seed):
    return np.random.default_rng(seed).standard_normal(n)


# -- residual statistics ---------------------------------------------------------------------------


def test_binomial_allowance_is_what_chance_allows_at_the_confidence_level():
    assert allowed_outside(25, 0.95) == 3  # P(X <= 2) = 0.87 < 0.95 <= P(X <= 3) = 0.97
    assert allowed_outside(20, 0.95) == 3
    assert allowed_outside(25, 0.95, override=0) == 0


def test_whiteness_false_alarm_rate_on_white_noise_is_near_nominal():
    fails = sum(
        not whiteness([Segment(_white(300, s), _white(300, 10_000 + s)[:, None])], 25, CFG, 0)[
            "passed"
        ]
        for s in range(MC_RUNS)
    )
    assert fails / MC_RUNS < FALSE_ALARM_MAX


def test_independence_is_calibrated_for_a_smooth_input():
    # white residuals against a slowly varying input (a low-passed binary signal): neighbouring
    # cross-correlations move together, and Ljung's r' R_u^-1 r keeps the chi-square level
    rejections = 0
    with threadpool_limits(limits=1, user_api="blas"):  # tiny eigh: threads only cost time
        for s in range(MC_RUNS):
            u = lfilter([0.1], [1.0, -0.9], np.sign(_white(300, 20_000 + s)))
            d = independence([Segment(_white(300, s), u[:, None])], 0, 25, CFG)
            rejections += not d["passed"]
    assert rejections / MC_RUNS < FALSE_ALARM_MAX


def test_ar1_residuals_fail_whiteness_with_lag_one_outside_the_band():
    e = lfilter([1.0], [1.0, -0.5], _white(1000, 1))
    w = whiteness([Segment(e, _white(1000, 2)[:, None])], 25, CFG, 0)
    assert not w["passed"] and 1 in w["lags_outside"]
    assert w["lag1"] == pytest.approx(0.5, abs=0.1)
    assert set(w["failed_by"]) == {"ljung_box", "lags_outside"}


def test_pooled_autocorrelation_weights_records_by_length():
    e1, e2 = _white(100, 3), _white(300, 4)
    w = whiteness([Segment(e1, e1[:, None]), Segment(e2, e2[:, None])], 5, CFG, 0)
    expected = (100 * autocorrelation(e1, 5) + 300 * autocorrelation(e2, 5)) / 400
    np.testing.assert_allclose(w["acf"], expected)
    assert w["band"] == pytest.approx(1.959964 / np.sqrt(400), rel=1e-6)


# -- sampling-rate diagnosis -----------------------------------------------------------------------

TAU = 1.0  # s: first-order plant 1 / (tau s + 1), bandwidth 1 / (2 pi tau) Hz
FIRST_ORDER = {"type": "tf", "num": [1.0], "den": [TAU, 1.0]}
SECOND_ORDER = {"type": "tf", "num": [1.0], "den": [1.0, 2 * 0.7 * 1.0, 1.0]}  # wn 1 rad/s


def _sampled(plant, bandwidth_hz, multiple, n, seed):
    ts = 1.0 / (multiple * bandwidth_hz)
    clock = min(4.0 * bandwidth_hz, 1.0 / ts)  # excite the band, not far above it
    u = generate({"type": "random_binary", "bandwidth": clock}, ts, n * ts, seed=seed)
    y = plant_simulate(plant, u, ts, noise={"snr_db": 30}, seed=seed + 1).y
    return IOData(u, y, ts)


@pytest.mark.parametrize(
    ("plant", "cfg"),
    [
        (FIRST_ORDER, {"structure": "arx", "na": 1, "nb": 1, "nk": 1}),
        (SECOND_ORDER, {"structure": "oe", "nb": 2, "nf": 2, "nk": 1}),
    ],
    ids=["first-order-arx", "second-order-oe"],
)
def test_sampling_diagnosis_at_100_and_2_times_the_bandwidth(plant, cfg):
    # -3 dB bandwidth of the continuous plants: 1/(2 pi tau) and, at zeta = 0.7, about wn
    bw = 1.0 / (2 * np.pi * TAU) if plant is FIRST_ORDER else 1.0 / (2 * np.pi)
    fast = _sampled(plant, bw, 100, 3000, seed=1)
    m_fast = fit(fast, IdentifyConfig(**cfg)).model
    s_fast = validate(m_fast, [fast]).sampling
    assert s_fast["diagnosis"] == "too_fast"
    assert 1 / RATE_FACTOR < s_fast["recommended_fs_hz"] / (10 * bw) < RATE_FACTOR
    assert s_fast["max_pole_distance_from_one"] < 0.15  # crowded at z = 1
    slow = _sampled(plant, bw, 2, 600, seed=3)
    m_slow = fit(slow, IdentifyConfig(**cfg)).model
    s_slow = validate(m_slow, [slow]).sampling
    assert s_slow["diagnosis"] == "too_slow"
    assert s_slow["ratio"] < 4
    assert 1 / RATE_FACTOR < s_slow["recommended_fs_hz"] / (10 * bw) < RATE_FACTOR
    good = _sampled(plant, bw, 10, 1000, seed=5)
    m_good = fit(good, IdentifyConfig(**cfg)).model
    assert validate(m_good, [good]).sampling["diagnosis"] == "adequate"


# -- feedback --------------------------------------------------------------------------------------

FEEDBACK_GAIN = 0.05


def _closed_loop(n, gain, seed):
    """ARX plant y = 0.9 y(t-1) + 0.5 u(t-1) + e under u = r - gain * y_f(t-1), y_f a low-passed
    output: the input depends on past outputs, hence on past innovations."""
    rng = np.random.default_rng(seed)
    r = rng.choice([-1.0, 1.0], n)
    e = rng.standard_normal(n)
    y, u, yf = np.zeros(n), np.zeros(n), 0.0
    for t in range(n):
        u[t] = r[t] - gain * yf
        y[t] = (0.9 * y[t - 1] + 0.5 * u[t - 1] if t else 0.0) + e[t]
        yf = 0.5 * yf + 0.5 * y[t]
    return IOData(u, y, 0.1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_5_percent_feedback_path_shows_at_negative_lags(seed):
    data = _closed_loop(10_000, FEEDBACK_GAIN, seed)
    model = fit(data, IdentifyConfig(structure="arx", na=1, nb=1, nk=1)).model
    rep = validate(model, [data])
    ind = rep.tests["independence"]
    assert rep.tests["whiteness"].passed and ind.passed  # the model itself is right
    assert ind.details["feedback_suspected"]
    fb = rep.tests["feedback"].details
    assert fb["lags_outside"] and max(fb["lags_outside"]) < 0
    assert any("feedback" in n for n in rep.notes)
    assert rep.verdict == "pass"


def test_open_loop_data_raise_no_feedback_suspicion():
    data = _closed_loop(10_000, 0.0, 0)
    model = fit(data, IdentifyConfig(structure="arx", na=1, nb=1, nk=1)).model
    rep = validate(model, [data])
    assert not rep.tests["independence"].details["feedback_suspected"]


# -- model checks, verdict, report -----------------------------------------------------------------


def _model(A, B, C=(1.0,), nk=1, ts=0.2):
    block = PolyBlock(A, [B], C, [1.0], [[1.0]], [nk])
    # the channels of IOData's default names, so that the records below match the model
    return Model("armax", ts, [Channel("u1", role="input")], [Channel("y1")], poly=[block])


TRMS_A = [1.0, -3.0077, 3.5001, -1.8096, 0.3407]
TRMS_B = [0.0097, -0.0086, 0.006, 0.0284]


def _trms_data(seed, n=300):
    rng = np.random.default_rng(seed)
    u = 0.2 * rng.choice([-1.0, 1.0], n)
    y = lfilter(np.concatenate([[0], TRMS_B]), TRMS_A, u)
    y += lfilter([1.0, 0.5], TRMS_A, 1e-3 * rng.standard_normal(n))
    return IOData(u, y, 0.2)


def test_true_trms_model_passes_and_is_noted_non_minimum_phase():
    model = _model(TRMS_A, TRMS_B, C=[1.0, 0.5])
    rep = validate(model, [_trms_data(1), _trms_data(2)])
    assert rep.verdict == "pass" and not rep.failed
    assert rep.tests["stability"].passed
    assert not rep.tests["minimum_phase"].passed and not rep.tests["minimum_phase"].required
    assert any("non-minimum phase" in n for n in rep.notes)
    assert rep.tests["sampling"].details["diagnosis"] == "adequate"  # the paper's 5 Hz
    text = dumps(rep.to_dict())  # JSON-ready, deterministic
    assert text == dumps(validate(model, [_trms_data(1), _trms_data(2)]).to_dict())
    d = rep.to_dict()
    assert d["verdict"] == "pass"
    for t in d["tests"].values():
        assert {"statistic", "threshold", "passed", "required"} <= set(t)


def test_min_fit_adds_a_fit_requirement_and_require_is_respected():
    model = _model(TRMS_A, TRMS_B, C=[1.0, 0.5])
    data = [_trms_data(3)]
    rep = validate(model, data, ValidateConfig(min_fit_percent=99.999))
    assert rep.verdict == "fail" and rep.failed == ["fit"]
    rep = validate(model, data, ValidateConfig(require=["minimum_phase"]))
    assert rep.failed == ["minimum_phase"]


def test_unstable_model_and_insignificant_parameters_are_reported():
    model = _model([1.0, -1.1], [1.0])
    rep = validate(model, [_trms_data(4)])
    assert not rep.tests["stability"].passed
    data = IOData(*_arx1(5), 1.0)
    m = fit(data, IdentifyConfig(structure="arx", na=3, nb=1, nk=1)).model
    sig = validate(m, [data]).tests["parameter_significance"]
    assert {p["name"] for p in sig.details["insignificant"]} & {"a2", "a3"}


def _arx1(seed, n=2000):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n)
    y = lfilter([0.0, 1.0], [1.0, -0.8], u) + lfilter([1.0], [1.0, -0.8], rng.standard_normal(n))
    return u, y


def test_psd_peaks_of_a_resonance_are_matched_and_ranges_are_contiguous():
    rng = np.random.default_rng(6)
    y_sim = lfilter([1.0], [1.0, -1.6, 0.95], rng.standard_normal(2048))  # peak near 0.09 fs
    y = y_sim + 0.05 * rng.standard_normal(2048)
    p = psd_comparison(y, y_sim, 1.0, CFG)
    assert p["match_fraction"] == 1.0 and p["data_peaks_hz"]
    assert abs(p["data_peaks_hz"][0] - np.arccos(1.6 / (2 * np.sqrt(0.95))) / (2 * np.pi)) < 0.01
    f = np.arange(6.0)
    assert ranges(f, np.array([1, 1, 0, 0, 1, 0], bool)) == [[0.0, 1.0], [4.0, 4.0]]


# -- real data: the DaISy dryer --------------------------------------------------------------------


@pytest.fixture(scope="module")
def dryer():
    if not DRYER.is_file():
        pytest.skip(f"{DRYER} is not available")
    raw = np.loadtxt(DRYER)
    u, y = raw[:, 0] - raw[:, 0].mean(), raw[:, 1] - raw[:, 1].mean()
    data = IOData(u, y, 0.08, [Channel("power", role="input")], [Channel("temperature")])
    return data.select(0, 500), data.select(500, 1000)


def _dryer_report(dryer, **cfg):
    est, val = dryer
    model = fit(est, IdentifyConfig(**cfg)).model
    return validate(model, [val], estimation_data=est, names=["samples 501-1000"])


def test_dryer_too_low_an_order_fails_whiteness_and_adequate_orders_do_much_better(dryer):
    low = _dryer_report(dryer, structure="arx", na=1, nb=1, nk=1)
    arx3 = _dryer_report(dryer, structure="arx", na=3, nb=3, nk=3)
    armax = _dryer_report(dryer, structure="armax", na=3, nb=3, nc=3, nk=3)
    w_low, w_arx3 = low.tests["whiteness"], arx3.tests["whiteness"]
    assert not w_low.passed and abs(w_low.details["lag1"]) > w_low.details["band"]
    assert low.verdict == "fail"
    # ARX(3,3,3) leaves little colour (Q 48 against 408) though Ljung-Box still rejects at 1 %
    assert w_arx3.statistic < 0.2 * w_low.statistic
    assert abs(w_arx3.details["lag1"]) < w_arx3.details["band"]
    assert armax.verdict == "pass"  # ARMAX(3,3,3,3) models the noise colour too
    fit_low = low.tests["fit"].statistic
    fit_arx3, fit_armax = arx3.tests["fit"].statistic, armax.tests["fit"].statistic
    assert fit_low < 40 < 85 < min(fit_arx3, fit_armax)  # 31.9 %, 89.4 %, 89.3 % measured
    assert armax.tests["sampling"].details["diagnosis"] == "adequate"


def test_mimo_model_leaves_out_a_pair_that_hardly_moves_its_output(tmp_path):
    from sysdiag.plotting.validation import write_validation_plots

    rng = np.random.default_rng(7)
    u = rng.standard_normal((2000, 2))
    y1 = lfilter([0, 1.0], [1, -0.8], u[:, 0]) + lfilter([0, 0, 0.5], [1, -0.5], u[:, 1])
    y2 = lfilter([0, 0.3], [1, -0.9], u[:, 1])  # u1 does not reach y2
    y = np.column_stack([y1, y2]) + 0.1 * rng.standard_normal((2000, 2))
    data = IOData(u, y, 0.01)
    cfg = IdentifyConfig(structure="oe", nb=[1, 2], nf=[1, 1], nk=[1, 1])
    model = fit(data.select(0, 1000), cfg).model
    rep = validate(model, [data.select(1000, 2000)], estimation_data=data.select(0, 1000))
    assert rep.verdict == "pass"
    pairs = rep.sampling["pairs"]
    assert not pairs["y2/u1"]["used"] and pairs["y1/u1"]["used"] and pairs["y2/u2"]["used"]
    assert rep.sampling["diagnosis"] == "adequate"
    all_pairs = {"y1/u1", "y1/u2", "y2/u1", "y2/u2"}
    assert set(rep.tests["independence"].details["per_pair"]) == all_pairs
    assert rep.tests["fit"].statistic > 80
    names = {p.name for p in write_validation_plots(rep, tmp_path)}
    assert {"residual_acf.png", "residual_ccf.png", "pole_zero.png"} <= names
