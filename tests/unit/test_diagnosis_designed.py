"""False alarms of the diagnosis on healthy twin-rotor records with designed inputs.

Issue 11, item 8: the twin rotor's healthy 3211 validation record raised a GLR alarm. The GLR
threshold's tail law was too light (``h exp(-h)`` where the scan over two free times has
``h^2 exp(-h)``): on records of 146 and 296 samples it allowed 0.39 % false alarms at a
nominal 0.20 % (now 0.23-0.26 %). The sample run's record itself is a rare noise draw: the
plant's own innovations on it give GLR 15.0 (p = 1e-4 in 20 000 white records), so a correct
test flags it; the rate over records is what must hold.

The tests: the GLR threshold against simulated white records (the truth of its null), and the
false-alarm rate of whole diagnoses (a new 3211 / doublet timing and amplitude, new noise and a
baseline from its own PRBS record every run). The 100-run suites are slow; their fast version
allows the number of alarms a method exactly at the target stays within with probability 95 %.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from sysdiag.diagnosis.change import _grid, glr_surface, glr_test, min_segment
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.residuals import Residuals
from sysdiag.testing.diagnosis_scenarios import TRMS_DESIGNED, TRMS_TS, run_scenario

#: The issue's target: at most 2 % false alarms at the configured 1 %.
FA_TARGET = 0.02
FAST_RUNS, FULL_RUNS = 20, 100
#: A detector's rate on the twin rotor (Sidak share of 1 % over its five voting detectors).
DETECTOR_ALPHA = 1 - 0.99 ** (1 / 5)
#: White records that check the GLR threshold (slow and fast), in chunks; the binomial
#: confidence of every threshold check.
GLR_FULL_RUNS, GLR_FAST_RUNS, GLR_CHUNK = 20000, 1000, 25
NULL_CHECK_CONFIDENCE = 0.999
#: Length of a 30 s designed record after the ARMAX's first four samples.
DESIGNED_SAMPLES = 146


def upper(n: int, p: float, confidence: float) -> int:
    """Largest count among ``n`` runs that a rate ``p`` stays within at ``confidence``."""
    return int(stats.binom.ppf(confidence, n, p))


def _white(n: int, seed: int) -> Residuals:
    e = np.random.default_rng(seed).standard_normal((n, 1))
    return Residuals(e, TRMS_TS * np.arange(n), np.zeros((n, 1)), 0)


def _glr_alarms(n: int, runs: int) -> int:
    """White records of ``n`` samples whose GLR exceeds glr_test's threshold."""
    cfg = DiagnoseConfig()
    result, _ = glr_test(_white(n, 0), DETECTOR_ALPHA, cfg)
    seg, edges = min_segment(n, cfg.change_min_segment), _grid(n)
    rng = np.random.default_rng(n)
    maxima = np.concatenate([
        glr_surface(rng.standard_normal((GLR_CHUNK, n)), edges, seg).max(axis=(1, 2))
        for _ in range(runs // GLR_CHUNK)
    ])  # fmt: skip
    return int(np.count_nonzero(maxima > result.threshold))


def test_glr_threshold_holds_its_rate_fast():
    alarms = _glr_alarms(DESIGNED_SAMPLES, GLR_FAST_RUNS)
    assert alarms <= upper(GLR_FAST_RUNS, DETECTOR_ALPHA, NULL_CHECK_CONFIDENCE), alarms


@pytest.mark.slow
@pytest.mark.parametrize("n", [DESIGNED_SAMPLES, 2 * DESIGNED_SAMPLES + 4])
def test_glr_threshold_holds_its_rate_on_short_white_records(n):
    """At 0.20 %: x exp(-x) tail 78 of 20 000 records at both lengths; x^2 exp(-x) 45 and 51."""
    alarms = _glr_alarms(n, GLR_FULL_RUNS)
    assert alarms <= upper(GLR_FULL_RUNS, DETECTOR_ALPHA, NULL_CHECK_CONFIDENCE), (n, alarms)


@pytest.mark.parametrize("name", list(TRMS_DESIGNED))
def test_designed_input_false_alarms_fast(name):
    r = run_scenario("trms", name, FAST_RUNS, seed=300)
    assert r.detected <= upper(FAST_RUNS, FA_TARGET, 0.95), r


@pytest.mark.slow
@pytest.mark.parametrize("name", list(TRMS_DESIGNED))
def test_designed_input_false_alarms_100_runs(name):
    r = run_scenario("trms", name, FULL_RUNS)
    assert r.rate("detected") <= FA_TARGET, r
