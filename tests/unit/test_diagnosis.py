"""The diagnosis core: thresholds, detectors, isolation, sizing, segment refit, calibration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from scipy.signal import lfilter

from sysdiag.data import IOData
from sysdiag.diagnosis.calibration import calibrate, calibrated_model
from sysdiag.diagnosis.change import _cusum_null, cusum_paths, cusum_test, glr_test
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.diagnose import check_baseline, check_compatible, diagnose
from sysdiag.diagnosis.isolation import SDOF_SIGNATURES, isolate_sdof
from sysdiag.diagnosis.param_change import physical, refit_config, sdof_arrays
from sysdiag.diagnosis.residuals import (
    Residuals,
    mean_test,
    prediction_errors,
    residual_whiteness,
    tail_threshold,
)
from sysdiag.diagnosis.segment import segment_refit
from sysdiag.diagnosis.types import DetectorResult, Fault
from sysdiag.errors import InputDataError
from sysdiag.params.sdof import sdof_from_model
from sysdiag.stats.multiple import alpha_split
from sysdiag.testing.diagnosis_scenarios import NOZZLE_CHANNELS, baseline, nozzle_record

ALPHA = 0.01
#: Relative agreement of the vectorised SDOF map with sysdiag.params.sdof (same formulas).
SDOF_RTOL = 1e-9
#: Delta-method standard deviations computed two ways (different steps): within 2 %.
STD_RTOL = 0.02
#: The tail extrapolation of a threshold may miss an exact quantile by this much.
TAIL_ATOL = 0.35
#: Change-time estimates of a step in the residual variance: within this many seconds.
CHANGE_TOL = 0.5
#: The segment refit recovers the post-change stiffness within this many percent points.
SEGMENT_TOL = 0.15


@pytest.fixture(scope="module")
def base():
    return baseline("nozzle", 11)


@pytest.fixture(scope="module")
def healthy():
    return nozzle_record(12)


def _res(e: np.ndarray, ts: float = 0.002) -> Residuals:
    e = np.atleast_2d(e.T).T
    t = ts * np.arange(e.shape[0])
    return Residuals(e, t, np.ones_like(e), 0)


def test_tail_threshold_recovers_known_quantiles():
    rng = np.random.default_rng(0)
    sample = np.sort(rng.exponential(size=2000))
    assert tail_threshold(sample, 1e-3, "exp") == pytest.approx(-math.log(1e-3), abs=TAIL_ATOL)
    chi = np.sort(rng.chisquare(5, size=2000))
    exact = stats.chi2.isf(1e-3, 5)
    assert tail_threshold(chi, 1e-3, ("chi2", 5)) == pytest.approx(exact, rel=0.03)


def test_cusum_threshold_matches_a_larger_simulation():
    n, warm, rho, nu, runs = 1000, 20, 1.5, 0.5, 3000
    null = _cusum_null(n, warm, rho, nu, 600, 1)
    alpha = 0.01
    h = tail_threshold(null, alpha, "exp")
    check = cusum_paths(np.random.default_rng(99).standard_normal((runs, n)), warm, rho, nu)
    rate = float(np.mean(check.max(axis=(0, 2)) > h))
    # binomial tolerance: 3 standard deviations of the rate of `runs` runs, plus the
    # extrapolation error of the fitted tail (TAIL_ATOL in the threshold, e^0.35 in the rate)
    assert rate < math.exp(TAIL_ATOL) * alpha + 3 * math.sqrt(alpha * (1 - alpha) / runs)
    assert rate > math.exp(-TAIL_ATOL) * alpha - 3 * math.sqrt(alpha * (1 - alpha) / runs)


def test_sdof_map_agrees_with_extract_params(base):
    num, den = base.poly[0].transfer(0)
    ours = sdof_arrays(np.pad(num, (0, 0)), den, base.ts, "acceleration")
    ref = sdof_from_model(base, "acceleration")
    for name in ("m", "k", "c", "fn_hz", "zeta"):
        assert float(ours[name]) == pytest.approx(ref.value(name), rel=SDOF_RTOL)
    phys = physical(base, "acceleration")
    for i, name in enumerate(("m", "k", "c")):
        std = phys.values[name] * math.sqrt(phys.log_cov[i, i])
        assert std == pytest.approx(ref.parameters[name]["std"], rel=STD_RTOL)


def test_residual_tests_on_the_baseline_own_kind_of_data(base, healthy):
    res = prediction_errors(base, healthy)
    assert res.e.shape == (healthy.n_samples, 1)
    assert not mean_test(res, ALPHA).alarm
    white = residual_whiteness(res.e, 20, ALPHA)
    assert white.dof == 20 and white.threshold == pytest.approx(stats.chi2.isf(ALPHA, 20))
    assert white.statistic[0] < white.threshold
    biased = IOData(healthy.u, healthy.y + 0.05 * healthy.y.std(), healthy.ts, *NOZZLE_CHANNELS)
    assert mean_test(prediction_errors(base, biased), ALPHA).alarm


def test_cusum_and_glr_find_a_variance_step_and_its_time():
    rng = np.random.default_rng(3)
    e = rng.standard_normal(5000)
    e[3000:] *= 1.6
    cfg = DiagnoseConfig()
    for test in (cusum_test, glr_test):
        r, series = test(_res(e), ALPHA, cfg)
        assert r.alarm and r.alarm_time >= 6.0 - CHANGE_TOL
        assert abs(r.change_time - 6.0) < CHANGE_TOL
        assert series["statistic"].max() == pytest.approx(r.statistic)
    quiet, _ = glr_test(_res(rng.standard_normal(5000)), ALPHA, cfg)
    assert not quiet.alarm and quiet.p_value > ALPHA


def _detector(stat=100.0):
    return DetectorResult("physical", stat, 10.0, True, ALPHA)


@pytest.mark.parametrize(
    ("kind", "delta", "expect"),
    [
        ("stiffness", [0.0, math.log(0.99), 0.0], -1.0),
        ("mass", [math.log(1.01), 0.0, 0.0], 1.0),
        ("damping", [0.0, 0.0, math.log(1.2)], 20.0),
        ("sensor_or_actuator_gain", [-math.log(0.98)] * 3, -2.0),
    ],
)
def test_isolation_names_and_sizes_each_signature(kind, delta, expect):
    cov = np.diag([1e-8, 1e-8, 4e-8]) + 5e-9
    faults, info = isolate_sdof(np.array(delta), cov, _detector(), 1e-3, None)
    assert [f.kind for f in faults] == [kind]
    assert faults[0].change_percent == pytest.approx(expect, rel=1e-9)
    assert faults[0].ci95[0] < expect < faults[0].ci95[1]
    assert info["chosen"] == kind
    assert set(info["candidates"]) == set(SDOF_SIGNATURES)


def test_isolation_of_two_faults_and_of_no_signature():
    cov = np.eye(3) * 1e-8
    two, info = isolate_sdof(np.array([0.0, -0.01, 0.1]), cov, _detector(), 1e-3, 2.0)
    assert sorted(f.kind for f in two) == ["damping", "stiffness"]
    assert all(f.since == 2.0 for f in two)
    odd, _ = isolate_sdof(np.array([0.01, -0.02, 0.03]), cov, _detector(), 1e-3, None)
    assert [f.kind for f in odd] == ["unexplained"]


def test_fault_label_reads_like_the_report():
    f = Fault("stiffness", -1.0, [-1.1, -0.9], "physical", 50.0, 10.0)
    assert f.label() == "stiffness -1.0 % (95 %: -1.1 to -0.9 %)"
    narrow = Fault("mass", 1.0, [0.995, 1.005], "physical", 50.0, 10.0, since=10.0)
    assert narrow.label() == "mass +1.000 % (95 %: +0.995 to +1.005 %) from t = 10.00 s"
    assert f.to_dict()["label"] == f.label()


def test_segment_refit_sizes_a_change_inside_the_record(base):
    data = nozzle_record(13, [{"kind": "stiffness", "change": -0.02, "at": 8.0}])
    k0 = int(8.0 / data.ts) + 50
    m = segment_refit(base, data, k0, refit_config(base))
    change = 100 * math.expm1(physical(m, "acceleration").log_values[1]
                              - physical(base, "acceleration").log_values[1])  # fmt: skip
    assert change == pytest.approx(-2.0, abs=SEGMENT_TOL)
    assert m.covariance.shape == base.covariance.shape


def test_diagnosis_artifact_core(base, healthy):
    faulty = nozzle_record(14, [{"kind": "mass", "change": 0.01}])
    diag = diagnose(base, [("ok", healthy), ("bad", faulty)], DiagnoseConfig())
    d = diag.to_dict()
    assert d["verdict"] == "fault"
    assert [x["verdict"] for x in d["datasets"]] == ["healthy", "fault"]
    (fault,) = d["faults"]
    assert fault["dataset"] == "bad" and fault["kind"] == "mass"
    assert {"kind", "change_percent", "ci95", "detector", "statistic", "threshold"} <= set(fault)
    for det in d["datasets"][0]["detectors"].values():
        assert {"statistic", "threshold", "alarm", "p_value", "alpha"} <= set(det)
    assert d["datasets"][0]["alpha_per_detector"] == pytest.approx(alpha_split(ALPHA, 6))


def test_bad_inputs_are_refused(base, healthy):
    icfg = refit_config(base)
    short = healthy.select(0, 40)
    with pytest.raises(InputDataError, match="too few"):
        check_compatible(base, short, icfg, "short")
    other = IOData(healthy.u, healthy.y, 0.001, *NOZZLE_CHANNELS)
    with pytest.raises(InputDataError, match="sample time"):
        check_compatible(base, other, icfg, "fast")
    nocov = calibrated_model(base, {})
    nocov.covariance = None
    with pytest.raises(InputDataError, match="covariance"):
        check_baseline(nocov)


def test_calibration_block_and_its_use(base):
    records = [(f"h{i}", nozzle_record(30 + i)) for i in range(3)]
    block = calibrate(base, records, DiagnoseConfig())
    assert block["n_records"] == 3
    assert all(v["inflation"] >= 1.0 for v in block["detectors"].values())
    assert len(block["variance"]["log_ratio_std"]) == 1
    cal = calibrated_model(base, block)
    dd = diagnose(cal, [("x", nozzle_record(40))], DiagnoseConfig()).datasets[0]
    assert dd.detectors["variance"].votes
    assert dd.alpha_per_detector == pytest.approx(alpha_split(ALPHA, 7))
    with pytest.raises(InputDataError, match="at least 3"):
        calibrate(base, records[:2])


def test_new_mode_probe_finds_an_added_resonance():
    """A second, lightly damped mode at 40 Hz appears in the faulty record."""
    base = baseline("nozzle", 15)
    data = nozzle_record(16)
    z = 0.995 * np.exp(1j * 2 * np.pi * 40.0 * data.ts)
    den = np.real(np.poly([z, np.conj(z)]))
    extra = lfilter([0.02, -0.02], den, data.u[:, 0])
    faulty = IOData(data.u, data.y + extra[:, None], data.ts, *NOZZLE_CHANNELS)
    dd = diagnose(base, [("x", faulty)], DiagnoseConfig()).datasets[0]
    kinds = [f.kind for f in dd.faults]
    assert "new_mode" in kinds, [f.label() for f in dd.faults]
    fn = next(f.value for f in dd.faults if f.kind == "new_mode")
    assert fn == pytest.approx(40.0, rel=0.02)


def test_plots_are_written(base, tmp_path):
    from sysdiag.plotting.diagnosis import save_diagnosis_plots

    data = nozzle_record(17, [{"kind": "stiffness", "change": -0.02, "at": 10.0}], 14.0)
    cfg = DiagnoseConfig(online={"enabled": True, "track": True})
    dd = diagnose(base, [("x", data)], cfg).datasets[0]
    assert dd.detectors["online"].alarm
    paths = save_diagnosis_plots(dd, tmp_path, "x", "m/s^2")
    assert [p.name for p in paths] == ["x_residuals.png", "x_change.png", "x_online.png"]
    assert all(p.stat().st_size > 1000 for p in paths)
    before_after = dd.detectors["online"].details["before_after"]
    assert before_after["k"]["change_percent"] == pytest.approx(-2.0, abs=0.5)
