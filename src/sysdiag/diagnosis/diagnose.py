"""Fault diagnosis against a healthy baseline: detect, isolate and size at known false-alarm rates.

The baseline is an identified polynomial model with its parameter covariance (the reference
state, as in the nozzle paper); each new record is compared with it by

* residual tests on the baseline's prediction errors (:mod:`sysdiag.diagnosis.residuals`):
  ``mean`` (bias and drift), ``whiteness`` (Ljung-Box) and ``variance`` (against the
  baseline's innovation variance);
* change detection inside the record (:mod:`sysdiag.diagnosis.change`): ``cusum`` and ``glr``
  with the alarm time;
* the parameter-change tests (:mod:`sysdiag.diagnosis.param_change`): the baseline's structure
  identified on the new record and compared in the model parameters (``parameters``) and in
  the physical ones ``m, k, c`` of the SDOF template (``physical``), against both covariances;
* optionally ``online``: a recursive estimate over the record with change detection on its
  trajectory (:mod:`sysdiag.diagnosis.online`).

False alarms. Each voting detector gets ``alpha_i = 1 - (1 - alpha)^(1/n)`` (Sidak; or
``alpha / n``, Bonferroni; :func:`sysdiag.stats.multiple.alpha_split`) of the configured rate
``alpha`` so that the verdict's false-alarm rate is at most ``alpha`` (exactly for independent
detectors; the union bound otherwise).
Thresholds come from the statistics' distributions where they are known (F, chi-square, the
Pickands bound), from a seeded Monte Carlo null with the theoretical tail where only the tail
is known (CUSUM, GLR), and are raised by the calibration factors measured on healthy records
(:mod:`sysdiag.diagnosis.calibration`) when the baseline carries them.

Both estimates are noisy: the parameter tests use both covariances, the mean test adds the
baseline's error ``J beta`` (``beta ~ N(0, P0)``) to its null, and when that error carries more
than ``BASELINE_SHARE_LIMIT`` of the residual power (a short baseline record) the whiteness,
CUSUM and GLR tests run on the residuals with it projected out (first order).

Isolation and sizing (:mod:`sysdiag.diagnosis.isolation`) name the fault: stiffness, mass,
damping, a sensor or actuator gain, a sensor bias or drift, a shifted or new mode, a noise
level change, or an unexplained change. When the change happened inside the record (and the
data before it agree with the baseline), the sizing uses the data after the estimated change
time (:mod:`sysdiag.diagnosis.segment`, with the initial state estimated).
"""

from __future__ import annotations

import math

import numpy as np

from sysdiag.data import IOData
from sysdiag.diagnosis.change import cusum_test, glr_test, min_segment
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.isolation import (
    bias_faults,
    isolate_general,
    isolate_sdof,
    mode_changes,
    sdof_change,
)
from sysdiag.diagnosis.param_change import (
    MIN_SAMPLES_PER_PARAMETER,
    check_baseline,
    check_compatible,
    n_samples,
    parameter_test,
    physical,
    physical_test,
    refit,
    refit_config,
    sdof_applicable,
)
from sysdiag.diagnosis.residuals import (
    baseline_error_share,
    error_jacobian,
    mean_test,
    prediction_errors,
    project_out,
    residual_whiteness,
    trend_fit,
    variance_test,
    whiteness_test,
    with_level_uncertainty,
)
from sysdiag.diagnosis.types import DatasetDiagnosis, DetectorResult, Diagnosis, Fault
from sysdiag.errors import EstimationError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.preprocess import deviations, prepare_record
from sysdiag.model.types import Model
from sysdiag.stats.multiple import alpha_split

#: A change counts as inside the record when estimated after this fraction of it.
INSIDE_FRACTION = 0.05
#: Time-resolved detectors whose change time places the refit segment, in order of preference.
SEGMENT_DETECTORS = ("online", "glr", "cusum")
#: Share of the residual power from the baseline's own error (a short baseline record) above
#: which whiteness, CUSUM and GLR run on the residuals with that error projected out.
BASELINE_SHARE_LIMIT = 0.005
#: Fraction of the record between an estimated change time and the sizing segment after it (and
#: the end of the data checked against the baseline before it).
SEGMENT_GUARD = 0.01


def _voting(cfg: DiagnoseConfig, quantity: str | None) -> list[str]:
    names = [n for n in cfg.detectors if n != "online"]
    if cfg.online.enabled or "online" in cfg.detectors:
        names.append("online")
    if quantity is None:
        names = [n for n in names if n != "physical"]
    if cfg.variance_test == "off":
        names = [n for n in names if n != "variance"]
    return names


def _variance_votes(cfg: DiagnoseConfig, calibration: dict | None) -> bool:
    return cfg.variance_test == "theory" or (calibration or {}).get("variance") is not None


def _apply_inflation(result: DetectorResult, calibration: dict | None) -> DetectorResult:
    factor = ((calibration or {}).get("detectors") or {}).get(result.name, {}).get("inflation")
    if factor and factor > 1.0 and result.name != "variance":
        result.threshold *= factor
        result.alarm = bool(result.statistic > result.threshold)
        result.method += f"; threshold x {factor:.3g} (calibration)"
        result.p_value = None
    return result


def _segment_start(results: dict, data: IOData, d: int, seg: int) -> int:
    """First sample of the refit: after a change detected inside the record, else 0."""
    for name in SEGMENT_DETECTORS:
        r = results.get(name)
        if r is None or not (r.alarm and r.votes) or r.change_time is None:
            continue
        k = int(round(r.change_time / data.ts)) + math.ceil(SEGMENT_GUARD * data.n_samples)
        rest = data.n_samples - k
        if k > INSIDE_FRACTION * data.n_samples and rest >= max(seg, MIN_SAMPLES_PER_PARAMETER * d):
            return k
    return 0


def diagnose_dataset(
    baseline: Model,
    data: IOData,
    cfg: DiagnoseConfig,
    icfg: IdentifyConfig,
    source: str = "dataset",
) -> DatasetDiagnosis:
    """Diagnose one record against the baseline.

    Parameters
    ----------
    baseline : Model
        Healthy polynomial model with covariance (calibration in
        ``info["diagnosis_calibration"]`` when calibrated).
    data : IOData
        The record (raw: the baseline's preprocessing is applied here, and its levels compared
        with the baseline's offsets unless ``cfg.offsets`` says otherwise).
    cfg : DiagnoseConfig
        Detectors and rates.
    icfg : IdentifyConfig
        How the baseline was identified (:func:`sysdiag.diagnosis.param_change.refit_config`).
    source : str
        Name of the record in the report.

    Returns
    -------
    DatasetDiagnosis
    """
    calibration = baseline.info.get("diagnosis_calibration")
    # Everything below filters the data itself: work in the baseline's deviation coordinates,
    # so that a level shift against the baseline's offsets (a sensor bias) stays in the data.
    view, data, levels = prepare_record(baseline, data, icfg.preprocess, cfg.offsets)
    estimated = icfg.preprocess.remove_mean or icfg.preprocess.detrend
    levels["samples"] = n_samples(baseline) if levels["mode"] == "model" and estimated else None
    baseline, data, levels["removed"] = deviations(view, data)
    quantity = sdof_applicable(baseline, cfg.template)
    names = _voting(cfg, quantity)
    var_votes = _variance_votes(cfg, calibration)
    n_vote = sum(1 for n in names if n != "variance" or var_votes)
    alpha = alpha_split(cfg.false_alarm_rate, n_vote, cfg.split)
    res0 = prediction_errors(baseline, data)
    jacs = error_jacobian(baseline, data)
    share = baseline_error_share(res0, jacs, baseline.covariance)
    res_w = project_out(res0, jacs) if share > BASELINE_SHARE_LIMIT else res0
    results: dict[str, DetectorResult] = {}
    series: dict = {"residuals": {"time": res0.time, "e": res0.e,
                                  "sigma0": np.sqrt(baseline.noise_variance)}}  # fmt: skip
    dof0 = max(n_samples(baseline) - baseline.parameter_vector().size, 1)
    phys0 = physical(baseline, quantity) if quantity else None
    for name in names:
        if name == "mean":
            results[name] = mean_test(res0, alpha, jacs, baseline.covariance, levels["samples"])
        elif name == "whiteness":
            results[name] = whiteness_test(res_w, cfg.whiteness_lags, alpha)
        elif name == "variance":
            mode = "theory" if cfg.variance_test == "theory" else "calibrated"
            results[name] = variance_test(res0, baseline.noise_variance, dof0, alpha, mode,
                                          (calibration or {}).get("variance"))  # fmt: skip
        elif name in ("cusum", "glr"):
            fn = cusum_test if name == "cusum" else glr_test
            results[name], series[name] = fn(res_w, alpha, cfg)
        elif name == "online":
            from sysdiag.diagnosis.online import online_test

            results[name], series[name] = online_test(baseline, data, cfg, alpha, quantity, phys0)
    d = baseline.parameter_vector().size
    info: dict = {"template": "sdof" if quantity else None, "baseline_error_share": share,
                  "residuals_projected": res_w is not res0, "offsets": levels}  # fmt: skip
    m1 = None
    if "parameters" in names or "physical" in names:
        m1, corrected = _refit(baseline, data, icfg, results.get("mean"))
        info["refit_bias_corrected"] = corrected
        if "parameters" in names:
            results["parameters"] = parameter_test(baseline, m1, alpha)
        if quantity:
            phys1 = physical(m1, quantity)
            nu = min(n_samples(baseline), n_samples(m1)) - d
            results["physical"] = physical_test(phys0, phys1, nu, alpha)
            info["physical"] = results["physical"].details
        info["modes"] = mode_changes(baseline, m1, cfg.isolation_alpha)
    for r in results.values():
        _apply_inflation(r, calibration)
        if r.name == "variance":
            r.votes = var_votes
    ordered = {n: results[n] for n in names if n in results}
    verdict = "fault" if any(r.alarm and r.votes for r in ordered.values()) else "healthy"
    faults: list[Fault] = []
    if verdict == "fault":
        k0 = _segment_start(ordered, data, d, min_segment(data.n_samples, cfg.change_min_segment))
        guard = 2 * math.ceil(SEGMENT_GUARD * data.n_samples)
        inside = cfg.refit_after_change and _before_is_healthy(baseline, data, k0 - guard, icfg,
                                                               cfg)  # fmt: skip
        k0 = k0 if inside else 0
        info["change_inside_record"] = {"start_sample": k0, "time": k0 * data.ts} if k0 else None
        faults = _isolate(baseline, data, k0, m1, ordered, cfg, quantity, phys0, info, icfg)
    return DatasetDiagnosis(source, verdict, ordered, faults, alpha, data.n_samples, info, series)


def _before_is_healthy(baseline: Model, data: IOData, k0: int, icfg, cfg) -> bool:
    """Whether the data before a detected change agree with the baseline (else the fault was
    there from the start and the change time only marks a fluctuation of the residuals)."""
    d = baseline.parameter_vector().size
    if k0 < MIN_SAMPLES_PER_PARAMETER * d:
        return True
    try:
        before = refit(data.select(0, k0), icfg)
    except EstimationError:
        return True
    return not parameter_test(baseline, before, cfg.isolation_alpha).alarm


def _refit(baseline: Model, data: IOData, icfg: IdentifyConfig, mean: DetectorResult | None):
    """Identify the baseline's structure on the record, a detected bias or drift removed first."""
    if mean is not None and mean.alarm:
        res = prediction_errors(baseline, data)
        fit = trend_fit(res.e, res.time)
        tau = data.time - data.t0 - res.time.mean()
        y = data.y - fit["mean"] - np.outer(tau, fit["slope"])
        data = IOData(data.u, y, data.ts, list(data.inputs), list(data.outputs), data.t0, data.meta)
        return refit(data, icfg), True
    return refit(data, icfg), False


def _structure_changed(model: Model, data: IOData, cfg: DiagnoseConfig) -> bool:
    """Whether the baseline's structure, identified again on the whole record, still leaves
    non-white residuals (Ljung-Box at ``isolation_alpha``): dynamics its orders cannot describe.
    (Not asked for a change inside the record, whose two halves no single model fits.)"""
    e = prediction_errors(model, data).e
    test = residual_whiteness(e, cfg.whiteness_lags, cfg.isolation_alpha)
    return bool(np.any(test.statistic > test.threshold))


def _isolate(baseline, data, k0, m1, results, cfg, quantity, phys0, info, icfg) -> list[Fault]:
    """Name and size the faults behind the alarms.

    A change inside the record (from sample ``k0``) is sized on the data after it
    (:func:`sysdiag.diagnosis.segment.segment_refit`), a bias or drift from the refit model's
    residuals after the change.
    """
    faults: list[Fault] = []
    alarmed = {n for n, r in results.items() if r.alarm and r.votes}
    since = k0 * data.ts if k0 else None
    if "mean" in alarmed and m1 is not None:
        res1 = prediction_errors(m1, data)
        after = res1.time >= k0 * data.ts
        rms = np.sqrt(np.mean(prediction_errors(baseline, data).y_sim ** 2, axis=0))
        unit = baseline.outputs[0].unit if baseline.outputs else ""
        trend = trend_fit(res1.e[after], res1.time[after])
        trend = with_level_uncertainty(trend, (info.get("offsets") or {}).get("samples"))
        faults += bias_faults(trend, rms, results["mean"], cfg.isolation_alpha, unit, since)
    param = next((results[n] for n in ("physical", "parameters") if n in alarmed), None)
    if param is not None:
        m_size = m1
        if k0:
            from sysdiag.diagnosis.segment import segment_refit

            m_size = segment_refit(baseline, data, k0, icfg)
        if quantity:
            delta, cov = sdof_change(phys0, physical(m_size, quantity))
            found, table = isolate_sdof(delta, cov, param, cfg.isolation_alpha, since)
        else:
            found, table = isolate_general(baseline, m_size, param, cfg.isolation_alpha, since)
        info["isolation"] = {**table, "sized_on": "after the change" if k0 else "whole record"}
        if cfg.new_mode and not k0 and _structure_changed(m1, data, cfg):
            from sysdiag.diagnosis.segment import probe_new_mode

            probe = probe_new_mode(baseline, m1, data, icfg, param, cfg.isolation_alpha, since)
            found = probe or found
        faults += found
    if "variance" in alarmed and param is None:
        r = results["variance"]
        ratio = float(np.max(r.details["ratio"]))
        faults.append(Fault(
            "noise_level", 100.0 * (ratio - 1.0), None, "variance", r.statistic, r.threshold,
            note="residual variance changed while the model did not", since=since,
        ))  # fmt: skip
    explained = {f.detector for f in faults}
    for name in sorted(alarmed - explained - {"variance"}):
        if faults and name in ("whiteness", "cusum", "glr", "online", "parameters", "physical"):
            continue
        r = results[name]
        faults.append(Fault(
            "unexplained", None, None, name, r.statistic, r.threshold,
            note=f"the {name} detector alarmed without a change the isolation can name",
            since=r.change_time if r.change_time is not None else since,
        ))  # fmt: skip
    return faults


def check_inputs(
    baseline: Model,
    records: list[tuple[str, IOData]],
    envelope: dict | None = None,
    source: str = "baseline",
) -> IdentifyConfig:
    """Refuse a baseline or a record diagnose cannot use, before any computation (exit 2).

    Parameters
    ----------
    baseline : Model
        The baseline (:func:`~sysdiag.diagnosis.param_change.check_baseline`).
    records : list of (str, IOData)
        ``(name, record)`` pairs (:func:`~sysdiag.diagnosis.param_change.check_compatible`).
    envelope : dict, optional
        The baseline artifact's envelope.
    source : str
        Name of the baseline in the messages.

    Returns
    -------
    IdentifyConfig
        The refit config (:func:`~sysdiag.diagnosis.param_change.refit_config`).
    """
    check_baseline(baseline, source)
    icfg = refit_config(baseline, envelope)
    for name, data in records:
        check_compatible(baseline, data, icfg, name)
    return icfg


def diagnose(
    baseline: Model,
    records: list[tuple[str, IOData]],
    cfg: DiagnoseConfig | None = None,
    envelope: dict | None = None,
) -> Diagnosis:
    """Diagnose several records against one baseline.

    Parameters
    ----------
    baseline : Model
        Healthy model with covariance.
    records : list of (str, IOData)
        ``(name, record)`` pairs.
    cfg : DiagnoseConfig, optional
        Default :class:`DiagnoseConfig()`.
    envelope : dict, optional
        The baseline artifact's envelope (its ``identify`` config is reused for the refit).

    Returns
    -------
    Diagnosis
        ``verdict`` is ``fault`` when any record has one.

    Raises
    ------
    InputDataError
        A baseline without covariance, a record with other channels or sample time, or one
        too short for the structure (all checked before any computation).
    EstimationError
        The refit on a record failed.
    """
    cfg = cfg or DiagnoseConfig()
    icfg = check_inputs(baseline, records, envelope)
    out = [diagnose_dataset(baseline, data, cfg, icfg, name) for name, data in records]
    calib = baseline.info.get("diagnosis_calibration")
    summary = {
        "structure": baseline.structure,
        "n_parameters": int(baseline.parameter_vector().size),
        "n_samples": n_samples(baseline),
        "noise_variance": [float(v) for v in np.atleast_1d(baseline.noise_variance)],
        "calibrated": calib is not None,
        "calibration_records": None if calib is None else calib.get("n_records"),
        "ts": baseline.ts,
    }
    return Diagnosis(out, cfg.false_alarm_rate, summary)
