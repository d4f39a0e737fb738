"""The tests of a validation report built from the per-dataset results, and its notes.

See :mod:`sysdiag.validation.validate` for which data each test uses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from sysdiag.validation.model_checks import (
    FAST_RATIO,
    SLOW_RATIO,
    UNIT_RADIUS,
    minimum_phase,
    parameter_significance,
    stability,
)


@dataclass
class TestResult:
    """One test: its statistic, threshold, outcome, whether the verdict depends on it."""

    statistic: Any
    threshold: Any
    passed: bool
    required: bool = False
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """``statistic``, ``threshold``, ``passed``, ``required`` and the details."""
        return {
            **self.details,
            "statistic": self.statistic,
            "threshold": self.threshold,
            "passed": bool(self.passed),
            "required": bool(self.required),
        }


def _worst(items: dict, key: str) -> tuple[str, dict]:
    return min(items.items(), key=lambda kv: kv[1][key])


def _residual_test(per_channel: dict, statistic: str, threshold: str, **details) -> TestResult:
    """A residual test over every channel: the statistic and threshold of the channel with the
    smallest p-value, passed when every channel passes."""
    name, worst = _worst(per_channel, "p_value")
    return TestResult(
        worst[statistic],
        worst[threshold],
        all(v["passed"] for v in per_channel.values()),
        details={"channel": name, **details, **_scalar_items(worst)},
    )


def build_tests(model, cfg, results, pooled, sampling) -> dict[str, TestResult]:
    """Every test of the report from the per-dataset results and the pooled residual tests.

    Parameters
    ----------
    model : Model
        The validated model (stability, minimum phase, parameter significance).
    cfg : ValidateConfig
        Thresholds.
    results : list of DatasetResult
        Per-record results (fit, PSD, coherence).
    pooled : dict
        ``whiteness`` per output and ``independence`` per output/input pair.
    sampling : dict
        :func:`~sysdiag.validation.model_checks.sampling_diagnosis`.

    Returns
    -------
    dict of str to TestResult
        Keyed by test name (``required`` not yet set).
    """
    tests: dict[str, TestResult] = {}
    white = pooled["whiteness"]
    tests["whiteness"] = _residual_test(white, "ljung_box", "ljung_box_threshold", per_output=white)
    indep = pooled["independence"]
    suspected = any(v["feedback"]["suspected"] for v in indep.values())
    tests["independence"] = _residual_test(
        indep, "statistic", "threshold", feedback_suspected=suspected, per_pair=indep
    )
    fb_name, fb = min(indep.items(), key=lambda kv: kv[1]["feedback"]["p_value"])
    tests["feedback"] = TestResult(
        fb["feedback"]["statistic"],
        fb["feedback"]["threshold"],
        not tests["independence"].details["feedback_suspected"],
        details={"channel": fb_name, **fb["feedback"]},
    )
    tests["fit"] = _fit_test(cfg, results)
    tests["psd"] = _psd_test(results)
    tests["coherence"] = _coherence_test(cfg, results)
    tests["sampling"] = TestResult(
        sampling.get("ratio"),
        [SLOW_RATIO, FAST_RATIO],
        sampling["diagnosis"] == "adequate",
        details={"diagnosis": sampling["diagnosis"], "reasons": sampling["reasons"]},
    )
    stab = stability(model)
    stable = stab["stable"] and stab["predictor_stable"]
    tests["stability"] = TestResult(stab["max_pole_radius"], UNIT_RADIUS, stable, details=stab)
    mp = minimum_phase(model)
    tests["minimum_phase"] = TestResult(
        mp["max_zero_radius"], UNIT_RADIUS, mp["minimum_phase"], details=mp
    )
    sig = parameter_significance(model, cfg.significance_ratio)
    n_bad = len(sig["insignificant"]) if sig["available"] else None
    tests["parameter_significance"] = TestResult(n_bad, 0, not n_bad, details=sig)
    return tests


def _scalar_items(d: dict) -> dict:
    skip = {"passed", "statistic", "threshold", "feedback"}
    return {k: v for k, v in d.items() if k not in skip}


def _validation(results):
    return [r for r in results if r.role == "validation"]


def _fit_test(cfg, results) -> TestResult:
    per = {r.name: r.fit["simulation_percent"] for r in _validation(results)}
    values = [v for vs in per.values() for v in vs]
    worst = None if any(v is None for v in values) else min(values)
    thr = cfg.min_fit_percent
    passed = True if thr is None else (worst is not None and worst >= thr)
    pred = {r.name: r.fit["prediction_percent"] for r in _validation(results)}
    return TestResult(
        worst,
        thr,
        passed,
        details={
            "simulation_percent": per,
            "prediction_percent": pred,
            "horizon": cfg.horizon,
            "rms_simulation": {r.name: r.fit["rms_simulation"] for r in _validation(results)},
        },
    )


def _psd_test(results) -> TestResult:
    fractions, unmatched = [], {}
    for r in _validation(results):
        for out, p in r.psd.items():
            if "skipped" in p:
                continue
            fractions.append(p["match_fraction"])
            if p["unmatched_hz"]:
                unmatched[f"{r.name}:{out}"] = p["unmatched_hz"]
    stat = min(fractions) if fractions else None
    return TestResult(
        stat, 1.0, stat is None or stat >= 1.0, details={"unmatched_peaks_hz": unmatched}
    )


def _coherence_test(cfg, results) -> TestResult:
    mins, below = [], {}
    for r in [r for r in results if r.in_residual_tests]:
        for pair, c in r.coherence.get("pairs", {}).items():
            if c["min_in_band"] is not None:
                mins.append(c["min_in_band"])
            if c["below_in_band_hz"]:
                below[f"{r.name}:{pair}"] = c["below_in_band_hz"]
    stat = min(mins) if mins else None
    thr = cfg.coherence_threshold
    return TestResult(stat, thr, stat is None or stat >= thr, details={"below_threshold_hz": below})


def build_notes(tests: dict[str, TestResult], sampling: dict) -> list[str]:
    """The report's notes: suspected feedback, non-minimum phase, instability, a poor sampling
    rate, insignificant parameters, unmatched PSD peaks (one sentence each)."""
    notes = []
    if tests["independence"].details.get("feedback_suspected"):
        fb = tests["feedback"].details
        notes.append(
            "feedback suspected: the residuals correlate with later inputs (negative lags "
            f"{fb['lags_outside']} outside the band, p = {fb['p_value']:.3g}); the input "
            "depends on past outputs, as in closed-loop data"
        )
    if not tests["minimum_phase"].passed:
        notes.append("non-minimum phase: zeros outside the unit circle (a note, not a failure)")
    if not tests["stability"].passed:
        notes.append("the model (or its predictor) is unstable: poles on or outside |z| = 1")
    if sampling.get("diagnosis") in ("too_fast", "too_slow"):
        notes.append(
            f"sampled {sampling['diagnosis'].replace('_', ' ')}: fs / bandwidth = "
            f"{sampling['ratio']:.3g}; recommended about {sampling['recommended_fs_hz']:.3g} Hz "
            f"(10 x the {sampling['bandwidth_hz']:.3g} Hz bandwidth)"
        )
    sig = tests["parameter_significance"].details
    if sig.get("insignificant"):
        names = ", ".join(p["name"] for p in sig["insignificant"])
        notes.append(
            f"parameters not significant (|value|/std <= {sig['ratio_threshold']:g}): {names}"
        )
    if tests["psd"].details["unmatched_peaks_hz"]:
        notes.append("PSD peaks of the data without a model peak: see tests.psd")
    return notes
