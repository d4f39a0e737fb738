"""The tests of a validation report built from the per-dataset results, and its notes.

See :mod:`sysdiag.validation.validate` for which data each test uses.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sysdiag.validation.model_checks import (
    FAST_RATIO,
    SLOW_RATIO,
    UNIT_RADIUS,
    minimum_phase,
    parameter_significance,
    stability,
)

#: The fit rule as the artifact states it.
FIT_RULE = (
    "on every validation record and output: simulation fit >= max(min_fit_percent, "
    "estimation fit - fit_drop_max); a diverging simulation fails"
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
    if pooled.get("predictor_diverged"):
        tests.update(_diverged_residual_tests(pooled))
    else:
        tests.update(_residual_tests(pooled))
    tests["fit"] = _fit_test(cfg, results, model)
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
    worst = mp["worst"] or {"radius": 0.0, "limit": UNIT_RADIUS}
    tests["minimum_phase"] = TestResult(
        worst["radius"], worst["limit"], mp["minimum_phase"], details=mp
    )
    sig = parameter_significance(model, cfg.significance_ratio)
    n_bad = len(sig["insignificant"]) if sig["available"] else None
    tests["parameter_significance"] = TestResult(n_bad, 0, not n_bad, details=sig)
    return tests


def _residual_tests(pooled: dict) -> dict[str, TestResult]:
    tests = {}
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
        not suspected,
        details={"channel": fb_name, **fb["feedback"]},
    )
    return tests


def _diverged_residual_tests(pooled: dict) -> dict[str, TestResult]:
    """The predictor diverges on a record of the residual tests: its residuals cannot be
    judged white or independent, and feedback is not assessed."""
    names = pooled["predictor_diverged"]
    reason = {
        "predictor_diverged": names,
        "reason": "the predictor diverges on " + ", ".join(names),
    }
    return {
        "whiteness": TestResult(None, None, False, details=dict(reason)),
        "independence": TestResult(
            None, None, False, details={**reason, "feedback_suspected": False}
        ),
        "feedback": TestResult(None, None, True, details={**reason, "assessed": False}),
    }


def _scalar_items(d: dict) -> dict:
    skip = {"passed", "statistic", "threshold", "feedback"}
    return {k: v for k, v in d.items() if k not in skip}


def _validation(results):
    return [r for r in results if r.role == "validation"]


def _reference_fit(results, model) -> tuple[list | None, str | None]:
    """The simulation fit per output on the estimation data: that record's when given (scored
    as the validation records are), else the one the model recorded at estimation."""
    for r in results:
        if r.role == "estimation" and not any(r.fit["simulation_diverged"]):
            return list(r.fit["simulation_percent"]), "estimation record"
    recorded = (getattr(model, "fit", None) or {}).get("fit_percent_simulation")
    if isinstance(recorded, list | tuple) and len(recorded) == model.n_outputs:
        return [float(v) if v is not None else None for v in recorded], "model"
    return None, None


def _fit_limits(cfg, reference: list | None, n_outputs: int) -> list[float | None]:
    """Per output: ``max(min_fit_percent, reference - fit_drop_max)`` of the rules set."""
    limits = []
    for i in range(n_outputs):
        parts = [] if cfg.min_fit_percent is None else [float(cfg.min_fit_percent)]
        ref = reference[i] if reference is not None else None
        if cfg.fit_drop_max is not None and ref is not None:
            parts.append(ref - float(cfg.fit_drop_max))
        limits.append(max(parts) if parts else None)
    return limits


def _fit_test(cfg, results, model) -> TestResult:
    """The model simulates every validation record: each output's fit is at least its limit
    (:func:`_fit_limits`) and no simulation diverges. The statistic is the smallest fit (None
    when a simulation diverges), the threshold the limit of the output closest to failing."""
    vals = _validation(results)
    reference, source = _reference_fit(results, model)
    limits = _fit_limits(cfg, reference, model.n_outputs)
    per = {r.name: r.fit["simulation_percent"] for r in vals}
    diverged = [r.name for r in vals if any(r.fit["simulation_diverged"])]
    margins = [
        (v - lim if lim is not None else np.inf, v, lim)
        for r in vals
        for v, lim, div in zip(
            r.fit["simulation_percent"], limits, r.fit["simulation_diverged"], strict=True
        )
        if v is not None and not div
    ]
    rule_set = any(lim is not None for lim in limits)
    worst = min(margins, key=lambda m: m[0]) if margins else None
    passed = not diverged and (not rule_set or (worst is not None and worst[0] >= 0))
    statistic = None if diverged or worst is None else min(m[1] for m in margins)
    threshold = worst[2] if worst is not None else next((x for x in limits if x is not None), None)
    pred = {r.name: r.fit["prediction_percent"] for r in vals}
    return TestResult(
        statistic,
        threshold,
        passed,
        details={
            "rule": FIT_RULE,
            "min_fit_percent": cfg.min_fit_percent,
            "fit_drop_max": cfg.fit_drop_max,
            "reference_percent": reference,
            "reference_source": source,
            "limit_percent": limits,
            "diverged": diverged,
            "simulation_percent": per,
            "prediction_percent": pred,
            "horizon": cfg.horizon,
            "initial_state": cfg.initial_state,
            "rms_simulation": {r.name: r.fit["rms_simulation"] for r in vals},
            "benchmark": {
                "label": vals[0].fit["benchmark"]["label"] if vals else None,
                "rms_simulation": {r.name: r.fit["benchmark"]["rms_simulation"] for r in vals},
                "simulation_percent": {
                    r.name: r.fit["benchmark"]["simulation_percent"] for r in vals
                },
            },
        },
    )


def _psd_test(results) -> TestResult:
    fractions, unmatched = [], {}
    for r in _validation(results):
        for out, p in r.psd.items():
            if p.get("diverged"):
                fractions.append(0.0)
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
    """The smallest in-band coherence over every record, validation records included."""
    mins, below, per = [], {}, {}
    for r in results:
        for pair, c in r.coherence.get("pairs", {}).items():
            if c["min_in_band"] is not None:
                mins.append(c["min_in_band"])
                per[f"{r.name}:{pair}"] = c["min_in_band"]
            if c["below_in_band_hz"]:
                below[f"{r.name}:{pair}"] = c["below_in_band_hz"]
    stat = min(mins) if mins else None
    thr = cfg.coherence_threshold
    return TestResult(
        stat,
        thr,
        stat is None or stat >= thr,
        details={"min_in_band": per, "below_threshold_hz": below},
    )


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
    fit = tests["fit"]
    if fit.details.get("diverged"):
        notes.append(
            "the simulation diverges on " + ", ".join(fit.details["diverged"]) + " (an unstable "
            "model cannot reproduce the data)"
        )
    elif not fit.passed and fit.statistic is not None:
        notes.append(
            f"the model does not simulate the validation data: fit {fit.statistic:.1f} % "
            f"against the limit {fit.threshold:.1f} % ({fit.details['rule']})"
        )
    if tests["whiteness"].details.get("predictor_diverged"):
        notes.append(tests["whiteness"].details["reason"] + ": the residual tests fail")
    mp = tests["minimum_phase"].details
    if not tests["minimum_phase"].passed:
        notes.append(
            f"non-minimum phase: zeros outside the unit circle beyond {mp['sigmas']:g} standard "
            "deviations of their radius (a note, not a failure)"
        )
    if mp["zeros_on_unit_circle"]:
        radii = ", ".join(f"{abs(complex(*z)):.4g}" for z in mp["zeros_on_unit_circle"])
        notes.append(
            f"zeros on the unit circle (a sampling or differentiating zero) within "
            f"{mp['sigmas']:g} standard deviations: |z| = {radii}"
        )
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
