"""The online detector in blocks: the results of the one-pass version, memory flat in N.

The reference numbers were computed with the one-pass version (``(N, d, d)`` trajectory and
``(runs, N, d)`` null arrays) before it was rewritten to walk the record in blocks, on the
nozzle baseline of seed 11 and 14 s records (7000 samples, one block).
"""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

import sysdiag.diagnosis.online as online
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.diagnose import diagnose
from sysdiag.diagnosis.param_change import physical, refit_config, sdof_applicable
from sysdiag.identify.preprocess import deviations, prepare_record
from sysdiag.testing.diagnosis_scenarios import baseline, nozzle_record

#: Same arithmetic in the same order as the one-pass version: equal to rounding.
SAME_RTOL = 1e-12
#: Another Monte Carlo draw of the null (blocks shorter than the record): the tail threshold
#: from 200 runs moves by a few percent.
MC_RTOL = 0.1
#: Trajectory samples at which the reference values were taken.
IDX = [0, 1, 914, 2133, 3200, 4266, 6398, 6399]
STIFFNESS_STEP = [{"kind": "stiffness", "change": -0.02, "at": 10.0}]
#: Reference outputs of the one-pass version: (seed, faults, track) -> values.
REFERENCE = {
    "fault_tracked": {
        "case": (17, STIFFNESS_STEP, True),
        "statistic": 3600.842931965766, "threshold": 33.53427292292307,
        "alarm_time": 10.238, "change_time": 10.134,
        "chi2": [3.653215520044867, 3.550410601258153, 3.009155546353755, 5.936331681100647,
                 5.270465580301405, 8.73064274169002, 662.9457158353202, 663.1645298220221],
        "fn_hz": [8.717360194647974, 8.717399463074985, 8.713485069233162, 8.716031915667829,
                  8.716237994113742, 8.71716703426316, 8.630900783165023, 8.631492286590353],
        "before_after": {"k": (6003.95605589667, 5874.577445864355),
                         "fn_hz": (8.716507220313082, 8.629121256496228)},
    },
    "fault_linearised": {
        "case": (17, STIFFNESS_STEP, False),
        "statistic": 3600.842931965766, "threshold": 33.53427292292307,
        "alarm_time": 10.238, "change_time": 10.134,
        "chi2": [3.653215520044867, 3.550410601258153, 3.009155546353755, 5.936331681100647,
                 5.270465580301405, 8.73064274169002, 662.9457158353202, 663.1645298220221],
        "fn_hz": [8.716665704293389, 8.71671585774217, 8.71598150832915, 8.71673336838236,
                  8.715615872773103, 8.71735806482517, 8.637640923445705, 8.637899588721051],
        "before_after": {"k": (6004.873374912125, 5873.402137000731),
                         "fn_hz": (8.716561750932504, 8.637439695989107)},
    },
    "healthy_linearised": {
        "case": (12, None, False),
        "statistic": 17.12701266012232, "threshold": 32.960546712143326,
        "alarm_time": None, "change_time": None,
        "chi2": [4.998423589253951, 4.11195971875073, 3.2898527958829007, 1.9370273203098876,
                 4.709246833121938, 3.2101490034468156, 3.42934801639214, 3.592159679451669],
        "fn_hz": [8.715133187932109, 8.715458309070014, 8.714639028184475, 8.716771607924459,
                  8.718389162335246, 8.717693088298967, 8.716707201925283, 8.71673755178507],
        "before_after": None,
    },
}  # fmt: skip


@pytest.fixture(scope="module")
def base():
    return baseline("nozzle", 11)


def _online(base, name):
    seed, faults, track = REFERENCE[name]["case"]
    cfg = DiagnoseConfig(online={"enabled": True, "track": track})
    dd = diagnose(base, [("x", nozzle_record(seed, faults, 14.0))], cfg).datasets[0]
    return dd.detectors["online"], dd.series["online"]


@pytest.mark.parametrize("name", list(REFERENCE))
def test_the_blocked_detector_gives_the_one_pass_results(base, name):
    ref = REFERENCE[name]
    r, s = _online(base, name)
    assert r.statistic == pytest.approx(ref["statistic"], rel=SAME_RTOL)
    assert r.threshold == pytest.approx(ref["threshold"], rel=SAME_RTOL)
    assert r.alarm == (ref["alarm_time"] is not None)
    for got, want in ((r.alarm_time, ref["alarm_time"]), (r.change_time, ref["change_time"])):
        assert got is None if want is None else got == pytest.approx(want, rel=SAME_RTOL)
    assert s["chi2"].size == s["time"].size == 6400 and s["step"] == 1
    np.testing.assert_allclose(s["chi2"][IDX], ref["chi2"], rtol=SAME_RTOL)
    np.testing.assert_allclose(s["features"]["fn_hz"][IDX], ref["fn_hz"], rtol=SAME_RTOL)
    if ref["before_after"]:
        for feat, (before, after) in ref["before_after"].items():
            got = r.details["before_after"][feat]
            assert got["before"] == pytest.approx(before, rel=SAME_RTOL)
            assert got["after"] == pytest.approx(after, rel=SAME_RTOL)


def test_short_blocks_keep_the_trajectory_and_draw_another_null(base, monkeypatch):
    monkeypatch.setattr(online, "ONLINE_BLOCK_SAMPLES", 1000)
    ref = REFERENCE["fault_linearised"]
    r, s = _online(base, "fault_linearised")
    assert r.statistic == pytest.approx(ref["statistic"], rel=SAME_RTOL)
    np.testing.assert_allclose(s["chi2"][IDX], ref["chi2"], rtol=SAME_RTOL)
    assert r.threshold == pytest.approx(ref["threshold"], rel=MC_RTOL)
    assert r.change_time == pytest.approx(ref["change_time"], rel=SAME_RTOL)
    for feat, (before, _after) in ref["before_after"].items():  # after: from the alarm's time
        assert r.details["before_after"][feat]["before"] == pytest.approx(before, rel=SAME_RTOL)


def _traced_peak(base, seconds: float) -> int:
    data = nozzle_record(5, None, seconds)
    cfg = DiagnoseConfig(online={"enabled": True, "track": False})
    icfg = refit_config(base, None)
    view, prepared, _ = prepare_record(base, data, icfg.preprocess, "model")
    model, prepared, _ = deviations(view, prepared)
    quantity = sdof_applicable(model, "auto")
    phys0 = physical(model, quantity)
    tracemalloc.start()
    try:
        online.online_test(model, prepared, cfg, 0.002, quantity, phys0)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_memory_grows_by_less_than_a_null_row_per_sample(base, monkeypatch):
    """Doubling the record adds the O(N d) residuals and Jacobians only: less than half of one
    ``(runs chunk, N, d)`` null array per sample (that array alone was 25 d 8 bytes a sample;
    the (N, d, d) trajectory arrays d^2 8 bytes each)."""
    monkeypatch.setattr(online, "ONLINE_BLOCK_SAMPLES", 500)
    d = base.parameter_vector().size
    short, long = _traced_peak(base, 20.0), _traced_peak(base, 40.0)
    per_sample = (long - short) / 10_000
    assert per_sample < 0.5 * online.ONLINE_CHUNK * d * 8
    assert long < 0.5 * online.ONLINE_CHUNK * d * 8 * 20_000
