"""Long records diagnosed in windows: the plan, the rate split, the combination, the times.

Nozzle records (sysdiag.testing.diagnosis_scenarios) cut into windows of a few thousand
samples through the ``window`` parameter, so that five windows take seconds.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize, stats

from sysdiag.artifacts.dataset import write_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.stream import RecordStream
from sysdiag.data import IOData
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.param_change import refit_config
from sysdiag.diagnosis.residuals import prediction_errors
from sysdiag.diagnosis.windowed import (
    MERGE_BELOW,
    Window,
    diagnose_records,
    diagnose_windowed,
    is_windowed,
    window_alpha,
    window_plan,
    window_record,
)
from sysdiag.identify.preprocess import deviations, prepare_record
from sysdiag.testing.diagnosis_scenarios import baseline, nozzle_record

#: Window of the tests: 10 000 samples (20 s of the nozzle at 500 Hz); records of five.
WINDOW = 10_000
RECORD_S = 100.0
#: A stiffness step at 50 s: the middle of the third window (40 to 60 s).
CHANGE_AT = 50.0
STEP = [{"kind": "stiffness", "change": -0.02, "at": CHANGE_AT}]
#: The change detectors alarm within this many seconds after the change (measured: 0.2 s).
ALARM_TOL = 1.0
#: The sizing after the change: -2 % within this many percent points.
SIZE_TOL = 0.3
#: Rate split: the closed form against a root found numerically.
SPLIT_RTOL = 1e-10
#: The corrected window's prediction errors against the whole record's, relative to their
#: largest: the lead-in's own start from rest decays by LEAD_DECAY (1e-9) of a free response
#: some 30 times the errors.
ERRORS_RTOL = 1e-7
#: Upper binomial quantile of the false-alarm counts.
CONFIDENCE = 0.999
#: Traced peak allowed for one default window (2^18 samples, up to 1.25 of them, at about
#: 300 bytes a sample) with the nulls of the change detectors.
WINDOW_BUDGET_BYTES = 250e6


@pytest.fixture(scope="module")
def base():
    return baseline("nozzle", 11)


@pytest.fixture(scope="module")
def icfg(base):
    return refit_config(base, None)


def test_the_plan_covers_the_record_and_merges_a_short_rest():
    for n in (1, 999, 1000, 1249, 1250, 1499, 4200, 4700, 10_000):
        plan = window_plan(n, 1000)
        assert plan[0].start == 0 and plan[-1].stop == n
        assert all(a.stop == b.start for a, b in zip(plan, plan[1:], strict=False))
        sizes = [w.stop - w.start for w in plan]
        assert all(s == 1000 for s in sizes[:-1])
        assert n < 1000 or MERGE_BELOW * 1000 <= sizes[-1] < (1 + MERGE_BELOW) * 1000
    assert [(w.start, w.stop) for w in window_plan(4200, 1000)] == [
        (0, 1000), (1000, 2000), (2000, 3000), (3000, 4200)]  # fmt: skip
    assert len(window_plan(4700, 1000)) == 5
    edge = int(1000 * (1 + MERGE_BELOW))
    assert not is_windowed(edge - 1, 1000) and is_windowed(edge, 1000)


@pytest.mark.parametrize("k", [1, 2, 5, 38, 381])
@pytest.mark.parametrize("alpha", [0.001, 0.01, 0.05])
def test_the_window_rate_keeps_the_record_rate(alpha, k):
    a = window_alpha(alpha, k)
    brute = optimize.brentq(lambda x: 1.0 - (1.0 - x) ** k - alpha, 0.0, alpha, xtol=1e-16)
    assert a == pytest.approx(brute, rel=SPLIT_RTOL)
    assert 1.0 - (1.0 - a) ** k == pytest.approx(alpha, rel=SPLIT_RTOL)
    assert window_alpha(alpha, k, "bonferroni") == pytest.approx(alpha / k, rel=SPLIT_RTOL)


def test_independent_windows_at_the_split_rate_false_alarm_at_alpha():
    """Brute force: records of k independent uniform p-values, one alarm when any is below
    the window rate; the count over 100 000 records within the binomial interval."""
    alpha, k, runs = 0.01, 5, 100_000
    p = np.random.default_rng(3).uniform(size=(runs, k))
    count = int(np.any(p < window_alpha(alpha, k), axis=1).sum())
    lo, hi = stats.binom.interval(CONFIDENCE, runs, alpha)
    assert lo <= count <= hi


def test_a_window_starts_from_the_state_the_data_leave(base, icfg):
    """The third window, corrected, has the whole record's prediction errors (a window read
    as it is starts the baseline at rest: its first seconds differ by the free response)."""
    data = nozzle_record(21, None, RECORD_S)
    cfg = DiagnoseConfig()
    w = Window(2, 2 * WINDOW, 3 * WINDOW)

    def errors(rec):
        view, prepared, _ = prepare_record(base, rec, icfg.preprocess, cfg.offsets)
        plain, dev, _ = deviations(view, prepared)
        return prediction_errors(plain, dev).e

    whole = errors(data)
    corrected = errors(window_record(base, data.select, w, cfg, icfg))
    raw = errors(data.select(w.start, w.stop))
    # the whole record's levels use its own mean input: compare the errors about their means
    whole_w = whole[w.start : w.stop] - whole[w.start : w.stop].mean(axis=0)
    np.testing.assert_allclose(corrected - corrected.mean(axis=0), whole_w, rtol=0,
                               atol=ERRORS_RTOL * np.abs(whole_w).max())  # fmt: skip
    assert np.abs(raw[:100] - corrected[:100]).max() > 10 * np.std(whole_w)


def test_a_healthy_record_in_five_windows_has_no_alarm(base, icfg, tmp_path):
    data = nozzle_record(21, None, RECORD_S)
    dd = diagnose_windowed(base, data, DiagnoseConfig(), icfg, "healthy", window=WINDOW)
    info = dd.info["windowed"]
    assert dd.verdict == "healthy" and not dd.faults and dd.alarm_time is None
    assert info["windows"] == 5 and info["first_alarm_window"] is None
    assert info["alpha_window"] == pytest.approx(window_alpha(0.01, 5), rel=SPLIT_RTOL)
    assert [(w["start"], w["stop"]) for w in info["list"]] == [
        (i * WINDOW, (i + 1) * WINDOW) for i in range(5)]  # fmt: skip
    assert all(w["verdict"] == "healthy" and w["smallest_p"] is not None for w in info["list"])
    assert dd.n_samples == data.n_samples
    # the same record from a file, read a window at a time: the same numbers
    path = tmp_path / "healthy.h5"
    write_dataset(path, data, make_envelope("dataset"))
    diag = diagnose_records(base, [("file", RecordStream(path))], DiagnoseConfig(), None, WINDOW)
    from_file = diag.datasets[0]
    assert from_file.info["windowed"]["list"] == info["list"]
    for name, r in dd.detectors.items():
        assert from_file.detectors[name].statistic == pytest.approx(r.statistic, rel=1e-12)


def test_a_change_in_the_third_window_alarms_there_in_record_time(base, icfg):
    data = nozzle_record(21, STEP, RECORD_S)
    dd = diagnose_windowed(base, data, DiagnoseConfig(), icfg, "step", window=WINDOW)
    info = dd.info["windowed"]
    assert dd.verdict == "fault"
    assert info["first_alarm_window"] == 2 and info["reported_window"] == 2
    assert [w["verdict"] for w in info["list"][:2]] == ["healthy", "healthy"]
    assert CHANGE_AT <= dd.alarm_time <= CHANGE_AT + ALARM_TOL
    fault = dd.faults[0]
    assert fault.kind == "stiffness"
    assert fault.change_percent == pytest.approx(-2.0, abs=SIZE_TOL)
    assert fault.since == pytest.approx(CHANGE_AT, abs=ALARM_TOL)
    # the reported window's series run in record time too
    t = dd.series["residuals"]["time"]
    assert t[0] >= 2 * WINDOW * data.ts and t[-1] < 3 * WINDOW * data.ts


def test_short_records_are_diagnosed_in_memory_as_before(base):
    """A record of one window: the datasets of diagnose itself (same thresholds), in order."""
    from sysdiag.diagnosis.diagnose import diagnose

    short = nozzle_record(22, None, 20.0)
    longer = nozzle_record(23, None, 30.0)
    records = [("a", short), ("b", longer)]
    mixed = diagnose_records(base, records, DiagnoseConfig(), None, window=10_000)
    plain = diagnose(base, [("a", short)], DiagnoseConfig())
    assert [d.source for d in mixed.datasets] == ["a", "b"]
    assert "windowed" not in mixed.datasets[0].info
    assert mixed.datasets[1].info["windowed"]["windows"] == 1 + 1  # 15 000 samples
    for name, r in plain.datasets[0].detectors.items():
        assert mixed.datasets[0].detectors[name].threshold == r.threshold


@pytest.mark.slow
def test_false_alarm_rate_of_200_windowed_healthy_records():
    """200 healthy records of three windows of 10 s, each against its own baseline (one and a
    half to three minutes; 8 alarms measured, 10 expected). Windows of 5 s false-alarm above
    their rate already on their own: 9 of 200 first windows (read as they are, the in-memory
    path) at a window rate of 1.7 %, 21 of 200 records at 5 %; the windowing adds none (7 and
    5 in the corrected second and third windows)."""
    alpha, runs = 0.05, 200
    cfg = DiagnoseConfig(false_alarm_rate=alpha)
    alarms = 0
    for s in range(runs):
        base = baseline("nozzle", 1000 + s)
        dd = diagnose_windowed(base, nozzle_record(5000 + s, None, 30.0), cfg,
                               refit_config(base, None), f"r{s}", window=5000)  # fmt: skip
        assert dd.info["windowed"]["windows"] == 3
        alarms += dd.verdict == "fault"
    assert alarms <= stats.binom.ppf(CONFIDENCE, runs, alpha)


def test_record_offsets_remove_the_records_means_from_every_window(base, icfg):
    data = nozzle_record(24, None, 60.0)
    shifted = IOData(data.u + 0.5, data.y + 3.0, data.ts, data.inputs, data.outputs)
    cfg = DiagnoseConfig(offsets="record")
    dd = diagnose_windowed(base, shifted, cfg, icfg, "x", window=WINDOW)
    assert dd.verdict == "healthy"
    levels = dd.info["offsets"]
    assert levels["mode"] == "record"
    assert levels["y"][0] == pytest.approx(float(shifted.y.mean()), rel=1e-12)


def _traced_peak_from_file(base, path) -> int:
    import tracemalloc

    tracemalloc.start()
    try:
        diagnose_records(base, [("f", RecordStream(path))], DiagnoseConfig(), None)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.slow
def test_memory_is_flat_in_the_record_length(base, tmp_path):
    """1e6 and 2e6 samples from files, in windows of the default length: the traced peak of
    the second within 10 % of the first's and below the budget of one window."""
    peaks = []
    for n_s in (2000.0, 4000.0):  # 1e6 and 2e6 samples
        path = tmp_path / f"r{n_s:.0f}.h5"
        write_dataset(path, nozzle_record(25, None, n_s), make_envelope("dataset"))
        peaks.append(_traced_peak_from_file(base, path))
    assert peaks[1] < 1.1 * peaks[0]
    assert peaks[1] < WINDOW_BUDGET_BYTES


def test_a_bad_value_late_in_a_windowed_file_is_refused_before_any_work(
    base, tmp_path, monkeypatch
):
    """A NaN in the last window of a file diagnosed in windows: exit-2 error naming the row,
    raised by the checking pass before the first window is diagnosed; no artifact."""
    from sysdiag.artifacts.model_io import write_model
    from sysdiag.config.schema import SysdiagConfig
    from sysdiag.diagnosis import windowed
    from sysdiag.errors import InputDataError
    from sysdiag.pipeline.diagnose import run_diagnose

    n = int(1.3 * windowed.WINDOW_SAMPLES)
    rng = np.random.default_rng(4)
    u, y = rng.standard_normal((n, 1)), rng.standard_normal((n, 1))
    y[n - 10] = np.nan
    data = IOData(u, y, base.ts, *[list(c) for c in (base.inputs, base.outputs)])
    path, model_path, out = tmp_path / "bad.h5", tmp_path / "m.json", tmp_path / "d.json"
    write_dataset(path, data, make_envelope("dataset"))
    write_model(model_path, base, make_envelope("model"))
    calls = []
    monkeypatch.setattr(windowed, "diagnose_dataset", lambda *a, **k: calls.append(1))
    with pytest.raises(InputDataError, match=f"row {n - 10 + 1}"):
        run_diagnose(SysdiagConfig(), model_path, [path], out)
    assert not calls and not out.exists()
