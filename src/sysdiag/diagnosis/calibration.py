"""Calibration of the diagnosis on healthy records: what theory cannot know about the rig.

``sysdiag diagnose --calibrate healthy/*.h5 --baseline model.json -o calibrated.json`` runs
every detector on records known to be healthy and stores, in a copy of the baseline model
artifact under ``info["diagnosis_calibration"]`` (so that it travels with the model through
:meth:`~sysdiag.model.types.Model.to_dict` / ``from_dict`` and the model readers), what it measured:

``variance``
    The spread of the residual-variance ratio between records: ``log_ratio_mean`` and
    ``log_ratio_std`` of ``log(s^2 / sigma0^2)`` per output. The variance test then votes,
    with a Student prediction interval (:func:`sysdiag.diagnosis.residuals.variance_test`).
``detectors``
    For every other detector the mean statistic on the healthy records against its null mean
    (the chi-square or F mean, or the Monte Carlo null's): ``inflation = max(1, mean / null
    mean)`` multiplies its threshold. Residuals that are not quite white (a real sensor, an
    imperfect model) make the theoretical thresholds too low; this is the scaled-null
    correction (Satterthwaite's idea), which can only raise a threshold.

The calibration does not depend on the false-alarm rate, which stays a diagnose setting. It
needs at least ``MIN_CALIBRATION_RECORDS`` records (the variance spread has ``n - 1`` degrees of
freedom). The calibrated copy gets a new envelope listing the baseline and the healthy records.
"""

from __future__ import annotations

import copy

import numpy as np

from sysdiag.data import IOData
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.diagnose import check_inputs, diagnose_dataset
from sysdiag.errors import InputDataError
from sysdiag.model.types import Model

MIN_CALIBRATION_RECORDS = 3
CALIBRATION_KEY = "diagnosis_calibration"


def _null_mean(result) -> float | None:
    name, det = result.name, result.details
    if name == "mean":
        return 2.0
    if name == "whiteness":
        return float(det["lags"])
    if name in ("parameters", "physical"):
        return float(det["dof"])
    return det.get("null_mean")


def calibrate(
    baseline: Model,
    records: list[tuple[str, IOData]],
    cfg: DiagnoseConfig | None = None,
    envelope: dict | None = None,
) -> dict:
    """Measure the detectors on healthy records.

    Parameters
    ----------
    baseline : Model
        The healthy baseline (an existing calibration is ignored and replaced).
    records : list of (str, IOData)
        Healthy records, ``(name, record)``.
    cfg : DiagnoseConfig, optional
        Which detectors to calibrate (all that run are).
    envelope : dict, optional
        The baseline's envelope (its identify config is reused for the refits).

    Returns
    -------
    dict
        The ``diagnosis_calibration`` block: ``n_records``, ``records`` (names and verdicts of
        the uncalibrated run), ``variance``, ``detectors``.

    Raises
    ------
    InputDataError
        Fewer than ``MIN_CALIBRATION_RECORDS`` records, or records the baseline cannot be
        compared with.
    """
    cfg = cfg or DiagnoseConfig()
    if len(records) < MIN_CALIBRATION_RECORDS:
        raise InputDataError(
            f"calibration needs at least {MIN_CALIBRATION_RECORDS} healthy records, got "
            f"{len(records)}",
            hint="record more healthy runs (each with new input and noise)",
        )
    icfg = check_inputs(baseline, records, envelope)
    plain = copy.copy(baseline)
    plain.info = {k: v for k, v in baseline.info.items() if k != CALIBRATION_KEY}
    run_cfg = cfg.model_copy(update={"variance_test": "theory"})
    stats: dict[str, list[float]] = {}
    nulls: dict[str, float] = {}
    log_ratios, summary = [], []
    for name, data in records:
        dd = diagnose_dataset(plain, data, run_cfg, icfg, name)
        summary.append({"dataset": name, "uncalibrated_verdict": dd.verdict, "alarms": dd.alarms()})
        for det_name, r in dd.detectors.items():
            if det_name == "variance":
                log_ratios.append(np.log(np.asarray(r.details["ratio"], dtype=float)))
                continue
            stats.setdefault(det_name, []).append(float(r.statistic))
            null = _null_mean(r)
            if null:
                nulls[det_name] = float(null)
    detectors = {}
    for det_name, values in stats.items():
        if det_name not in nulls:
            continue
        mean = float(np.mean(values))
        detectors[det_name] = {
            "mean_statistic": mean,
            "null_mean": nulls[det_name],
            "inflation": max(1.0, mean / nulls[det_name]),
        }
    block: dict = {"n_records": len(records), "records": summary, "detectors": detectors}
    if log_ratios:
        lr = np.vstack(log_ratios)
        block["variance"] = {
            "n_records": len(records),
            "log_ratio_mean": lr.mean(axis=0).tolist(),
            "log_ratio_std": lr.std(axis=0, ddof=1).tolist(),
        }
    return block


def calibrated_model(baseline: Model, block: dict) -> Model:
    """A copy of the baseline carrying the calibration in ``info``."""
    out = copy.copy(baseline)
    out.info = {**baseline.info, CALIBRATION_KEY: block}
    return out
