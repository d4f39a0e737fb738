"""Scenario suite of the issue's "done when": false-alarm, detection, isolation, coverage, delay.

Every run draws a new input and noise realisation and identifies its own baseline on a healthy
record (:mod:`sysdiag.testing.diagnosis_scenarios`), so the rates are the method's. The nozzle
and twin
rotor suites run at full size (200 healthy, 100 per fault; each test well under 20 s). The
online suite (100 runs of 30 s records with the recursive detector, about two minutes) is
marked ``slow``; its fast version runs 6 records and allows the number of bad runs that a
method exactly at the target would stay within with probability 95 % (binomial quantile).
The seeds are fixed, so the runs are the same every time. ``benchmarks/diagnose_scenarios.py``
prints the full table with the delays.
"""

from __future__ import annotations

import pytest
from scipy import stats

from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.testing.diagnosis_scenarios import NOZZLE_SCENARIOS, run_online, run_scenario

FAULTS = [name for name in NOZZLE_SCENARIOS if name != "healthy"]
#: Targets: overall false-alarm rate at the configured 1 %; detection, isolation, coverage.
FA_TARGET, DETECT_TARGET, ISOLATE_TARGET, COVER_TARGET = 0.02, 0.99, 0.95, 0.90
ONLINE_TARGET, ONLINE_EARLY_TARGET = 0.95, 0.02
TRMS_DETECT_TARGET = 0.95
#: Size of the fast online version.
FAST_ONLINE = 6


def allowed(n: int, p_bad: float, confidence: float = 0.95) -> int:
    """Largest number of bad runs among ``n`` a method with bad-run rate ``p_bad`` stays
    within with probability ``confidence`` (binomial quantile)."""
    return int(stats.binom.ppf(confidence, n, p_bad))


@pytest.fixture(scope="module")
def cfg():
    return DiagnoseConfig()


def test_online_alarm_within_the_window_fast():
    o = run_online(FAST_ONLINE, seed=700)
    assert o.early <= allowed(FAST_ONLINE, ONLINE_EARLY_TARGET), o
    assert o.runs - o.in_window <= allowed(FAST_ONLINE, 1 - ONLINE_TARGET), o


def test_false_alarm_rate_200_runs(cfg):
    r = run_scenario("nozzle", "healthy", 200, cfg)
    assert r.rate("detected") <= FA_TARGET, r


@pytest.mark.parametrize("name", FAULTS)
def test_fault_100_runs(cfg, name):
    r = run_scenario("nozzle", name, 100, cfg)
    assert r.rate("detected") >= DETECT_TARGET, r
    assert r.rate("isolated") >= ISOLATE_TARGET, r
    assert r.rate("covered") >= COVER_TARGET, r


@pytest.mark.slow
def test_online_100_runs():
    o = run_online(100)
    assert o.in_window / o.runs >= ONLINE_TARGET, o
    assert o.early / o.runs <= ONLINE_EARLY_TARGET, o


def test_twin_rotor_200_healthy_100_faulty(cfg):
    healthy = run_scenario("trms", "healthy", 200, cfg)
    assert healthy.rate("detected") <= FA_TARGET, healthy
    faulty = run_scenario("trms", "actuator gain -5 %", 100, cfg)
    assert faulty.rate("detected") >= TRMS_DETECT_TARGET, faulty
    assert faulty.rate("isolated") >= TRMS_DETECT_TARGET, faulty  # sensor or actuator gain
