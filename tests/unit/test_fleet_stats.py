"""Fleet statistics against known values: binomial chance bounds, Sidak and Benjamini-Hochberg
decisions, a record's p-value from its detectors, the ranking, and the simulated design."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import binom

from sysdiag.fleet.design import ACCEPTED_KINDS, FAULT_MENU, design_fleet, score_fleet
from sysdiag.fleet.stats import (
    benjamini_hochberg,
    chance_alarm_bound,
    expected_chance_alarms,
    fleet_alarms,
    fleet_statistics,
    rank_by_change,
    record_p_value,
)

P_TOL = 1e-12  # closed-form p-values
MC_TOL = 0.01  # Monte Carlo rate of 20000 fleets: std ~0.0015


def test_chance_alarm_bound_is_the_binomial_quantile():
    # 200 records at 1 %: 2 expected; P(X > 6) = 0.0045 <= 1 % < P(X > 5) = 0.016
    assert expected_chance_alarms(200, 0.01) == pytest.approx(2.0)
    assert chance_alarm_bound(200, 0.01) == 6
    assert binom.sf(6, 200, 0.01) <= 0.01 < binom.sf(5, 200, 0.01)
    assert chance_alarm_bound(0, 0.01) == 0


def test_benjamini_hochberg_matches_the_textbook_example():
    # Benjamini & Hochberg (1995), the 15 p-values of their example: 4 rejected at q = 0.05
    p = [0.0001, 0.0004, 0.0019, 0.0095, 0.0201, 0.0278, 0.0298, 0.0344, 0.0459, 0.3240,
         0.4262, 0.5719, 0.6528, 0.7590, 1.0000]  # fmt: skip
    rejected = benjamini_hochberg(p[::-1], 0.05)[::-1]
    assert rejected == [True] * 4 + [False] * 11


def test_sidak_holds_the_fleet_wide_rate():
    rng = np.random.default_rng(3)
    n, alpha = 50, 0.05
    fleets = rng.uniform(size=(20000, n))  # healthy fleets: uniform p-values
    any_alarm = [any(fleet_alarms(list(f), alpha, "sidak")) for f in fleets[:4000]]
    assert np.mean(any_alarm) == pytest.approx(alpha, abs=2 * MC_TOL)
    per_record = np.mean(fleets < alpha)
    assert per_record == pytest.approx(alpha, abs=MC_TOL)


def test_record_p_value_is_sidak_over_the_voting_detectors():
    detectors = {
        "mean": {"p_value": 0.2, "alarm": False, "votes": True},
        "glr": {"p_value": 0.001, "alarm": True, "votes": True},
        "variance": {"p_value": 1e-9, "alarm": True, "votes": False},  # advisory: ignored
        "physical": {"p_value": None, "alarm": False, "votes": True},
    }
    expected = 1 - (1 - 0.001) ** 3
    assert record_p_value(detectors, 0.0034) == pytest.approx(expected, abs=P_TOL)
    # an alarm without a p-value counts at the detector's rate
    detectors["physical"] = {"p_value": None, "alarm": True, "votes": True}
    assert record_p_value(detectors, 0.0001) == pytest.approx(1 - (1 - 0.0001) ** 3, abs=P_TOL)
    assert record_p_value({}, 0.01) == 1.0


def _row(unit, verdict, p, change=None, record="day1.h5"):
    return {"unit": unit, "record": record, "verdict": verdict, "p_value": p,
            "false_alarm_rate": 0.01, "change_percent": change, "statistic_ratio": 2.0}  # fmt: skip


def test_fleet_statistics_and_ranking():
    rows = [
        _row("a", "fault", 1e-8, -3.0),
        _row("b", "fault", 0.004, 40.0),
        _row("c", "healthy", 0.5),
        _row("d", "error", None),
        _row("e", "fault", 1e-5, None),
    ]
    stats = fleet_statistics(rows, "sidak")
    assert stats["records"] == 5 and stats["errors"] == 1 and stats["faults"] == 3
    assert stats["expected_chance_alarms"] == pytest.approx(0.04)
    # Sidak over 4 tested records at 1 %: per-record 0.00251; b (0.004) is not a fleet alarm
    assert stats["fleet_alarms"] == [True, False, False, None, True]
    assert fleet_statistics(rows)["fleet_alarms"] == [True, True, False, None, True]
    assert [r["unit"] for r in rank_by_change(rows)] == ["b", "a", "e"]


def test_design_draws_the_spread_and_the_menu():
    units = design_fleet(400, 25, 2.0, 6000.0, 5.0, days=3, spread=0.05, seed=7)
    k = np.array([u.k for u in units]) / 6000.0 - 1
    assert np.std(k) == pytest.approx(0.05, rel=0.15)  # 400 draws: std of the std ~3.5 %
    assert np.max(np.abs(k)) <= 3 * 0.05 + 1e-9
    faulty = [u for u in units if u.fault]
    assert len(faulty) == 25
    assert [u.fault_kind for u in faulty[:5]] == [kind for kind, _, _ in FAULT_MENU]
    for u in faulty:
        kind, key, (low, high) = next(m for m in FAULT_MENU if m[0] == u.fault_kind)
        assert low <= u.fault[key] <= high
        assert math.isclose(u.truth_percent, 100 * u.fault[key])
        assert u.faults_on(u.fault_day) == [u.fault] and u.faults_on(u.fault_day - 1) == []
    seeds = [s for u in units for s in (u.baseline_seed, *u.record_seeds)]
    assert len(set(seeds)) == len(seeds)
    assert design_fleet(400, 25, 2.0, 6000.0, 5.0, days=3, seed=7) == units


def test_score_fleet_counts_found_kind_and_coverage():
    truth = {
        "a": {"fault_kind": "sensor_gain", "accepted_kinds": ACCEPTED_KINDS["sensor_gain"],
              "truth_percent": -5.0, "fault_records": ["day1.h5"]},
        "b": {"fault_kind": "", "accepted_kinds": [], "truth_percent": None, "fault_records": []},
    }  # fmt: skip
    rows = [
        {**_row("a", "fault", 1e-9), "fault_kind": "sensor_or_actuator_gain", "ci_low": -5.2,
         "ci_high": -4.9},
        {**_row("b", "healthy", 0.3), "fault_kind": ""},
    ]  # fmt: skip
    score = score_fleet(rows, truth)
    assert (score["found"], score["right_kind"], score["covered"]) == (1, 1, 1)
    assert score["false_alarms"] == 0 and score["ok"]
    rows[0]["ci_high"] = -5.1  # the interval misses the truth: one miss in one is chance
    missed = score_fleet(rows, truth)
    assert missed["coverage"] == 0.0 and missed["interval_misses"] == 1
    assert missed["interval_miss_bound"] == 1 and missed["ok"]


def test_score_fleet_bounds_interval_misses_binomially():
    """20 faults with 95 % intervals: Binomial(20, 0.05) exceeds 4 misses with probability
    0.0026 and 3 with 0.016, so 4 misses pass and 5 fail at the 1 % level."""
    truth, rows = {}, []
    for i in range(20):
        truth[f"u{i}"] = {"fault_kind": "stiffness", "accepted_kinds": ("stiffness",),
                          "truth_percent": -4.0, "fault_records": ["day1.h5"]}  # fmt: skip
        rows.append({**_row(f"u{i}", "fault", 1e-9), "fault_kind": "stiffness",
                     "ci_low": -4.2 if i >= 4 else -3.9, "ci_high": -3.8})  # fmt: skip
    score = score_fleet(rows, truth)
    assert (score["interval_misses"], score["interval_miss_bound"]) == (4, 4) and score["ok"]
    rows[4]["ci_low"] = -3.9
    assert not score_fleet(rows, truth)["ok"]
