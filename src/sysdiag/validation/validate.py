"""Model validation: residual tests, cross-validation fit, PSD and coherence, model checks.

``validate(model, datas, cfg, estimation_data=None)`` runs every test on every dataset and
returns a :class:`ValidationReport` (``to_dict()``: ``verdict``, ``tests: {name: {statistic,
threshold, passed, required, ...}}``, ``datasets`` with the per-record results, ``notes``).

Which data each test uses
-------------------------
* ``whiteness``, ``independence``, ``feedback`` -- the one-step prediction errors of the
  records chosen by ``cfg.residual_data``. By default (``"estimation"``) those of the
  estimation data when given, as the paper does (its section 5.3, step 6), else those of the
  validation data. The choice matters: on fresh data the residuals also carry the model's
  estimation error, ``(A/C)(G0 - G) u``, and a low-frequency validation input (a 3211, a
  doublet) shows it. On the twin rotor of configs/trms.yaml (300 PRBS samples for
  estimation) the true-order ARMAX(4,4,1,1) model fails whiteness or independence on 2 of 90
  noise seeds with the estimation record (about the tests' false-alarm rate), 4 of 90 with all
  records pooled (``"all"``) and 17 of 90 on the two validation records alone
  (``"validation"``), while ARX(2,2,1) fails whiteness on all 90 whichever records are used.
  Several records are pooled into one test (see :mod:`sysdiag.validation.residuals`), so more
  records add power instead of multiplying the chances of a false alarm; every record's own
  result is reported under ``datasets`` whichever records the test uses. A MIMO model passes
  when every output (pair) passes; the test's statistic is that of the worst one.
* ``fit``, ``psd`` -- the validation datasets (cross-validation, the paper's sections 5.4
  and 5.5); the estimation data, when given, are scored too but only reported. ``fit``'s
  statistic is the smallest free-run simulation fit over the validation datasets and outputs.
  The model must simulate every validation record (:func:`~sysdiag.validation.verdict.
  build_tests`): each output's fit at least ``max(min_fit_percent, fit_est - fit_drop_max)``
  (defaults 0 % and 20 points), ``fit_est`` the simulation fit on the estimation record when
  given, else the one the model recorded; a diverging simulation (non-finite, or a thousand
  times the record's RMS) fails. A model that cannot reproduce new data -- a record the
  plant answered nonlinearly (saturation), an unstable model -- thus fails however white its
  residuals: on the twin rotor the 3211 and doublet records score 91 to 95 %, the PRBS
  estimation record 92 %.
* ``coherence`` -- every record, validation records included (linearity and SNR on new data
  as well as on the experiment). On a transient input (a 3211 that is over after a third of
  the record) the Welch coherence is low wherever the input has little power, so the test
  informs unless required.
* ``sampling``, ``stability``, ``minimum_phase``, ``parameter_significance`` -- the model.

A record on which the model's predictor diverges (an unstable noise model, an unstable OE
model) enters no residual test; when it is one of the records the residual tests use,
whiteness and independence fail (residuals that cannot be computed are not white).

The verdict is ``"pass"`` unless a required test fails: ``cfg.require`` (whiteness and
independence by default), plus ``fit`` while ``min_fit_percent`` or ``fit_drop_max`` is set
(by default). The other tests inform: a non-minimum-phase model, suspected feedback or a poor
sampling rate give notes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sysdiag.data import IOData, check_channels, check_like, same_ts
from sysdiag.errors import InputDataError
from sysdiag.model.simulate import prediction_start, residuals
from sysdiag.model.types import Model
from sysdiag.validation.config import TEST_NAMES, ValidateConfig
from sysdiag.validation.model_checks import criteria, pair_weights, sampling_diagnosis
from sysdiag.validation.residuals import (
    MIN_SAMPLES,
    Segment,
    independence,
    noise_parameter_count,
    whiteness,
)
from sysdiag.validation.signals import coherence_check, fit_metrics, psd_comparison
from sysdiag.validation.verdict import TestResult, build_notes, build_tests

__all__ = ["DatasetResult", "TestResult", "ValidationReport", "validate"]

#: The PSD entry of an output whose simulation diverged (a failed match).
DIVERGED_PSD = {"skipped": "the simulation diverges", "diverged": True}


@dataclass
class DatasetResult:
    """The results of one record; ``series`` (time series, spectra) is kept for plotting only."""

    name: str
    role: str
    n_samples: int
    residual_start: int
    in_residual_tests: bool
    fit: dict
    whiteness: dict
    independence: dict
    psd: dict
    coherence: dict
    predictor_diverged: bool = False
    series: dict = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        """Plain form (series left out)."""
        return _strip_series(
            {
                "name": self.name,
                "role": self.role,
                "n_samples": self.n_samples,
                "residual_start": self.residual_start,
                "in_residual_tests": self.in_residual_tests,
                "predictor_diverged": self.predictor_diverged,
                "fit": self.fit,
                "whiteness": self.whiteness,
                "independence": self.independence,
                "psd": self.psd,
                "coherence": self.coherence,
            }
        )


@dataclass
class ValidationReport:
    """Everything ``sysdiag validate`` found, with :meth:`to_dict` for the artifact."""

    verdict: str
    tests: dict[str, TestResult]
    datasets: list[DatasetResult]
    notes: list[str]
    model: dict
    sampling: dict
    criteria: dict
    residual_datasets: list[str]
    series: dict = field(default_factory=dict, repr=False)

    @property
    def failed(self) -> list[str]:
        """Required tests that failed."""
        return [n for n, t in self.tests.items() if t.required and not t.passed]

    @property
    def passed(self) -> bool:
        """Whether the verdict is ``"pass"``."""
        return self.verdict == "pass"

    def to_dict(self) -> dict:
        """The validation artifact's content (without the envelope)."""
        return {
            "verdict": self.verdict,
            "failed_tests": self.failed,
            "tests": {n: t.to_dict() for n, t in self.tests.items()},
            "datasets": [d.to_dict() for d in self.datasets],
            "notes": list(self.notes),
            "model": self.model,
            "sampling": self.sampling,
            "criteria": self.criteria,
            "residual_datasets": list(self.residual_datasets),
        }


def validate(
    model: Model,
    datas: IOData | list[IOData],
    cfg: ValidateConfig | None = None,
    estimation_data: IOData | None = None,
    names: list[str] | None = None,
    estimation_name: str = "estimation",
) -> ValidationReport:
    """Validate a model on one or more datasets.

    Parameters
    ----------
    model : Model
        The model (any structure).
    datas : IOData or list of IOData
        Validation records, with the model's channels and sample time; a long record may be
        given as a :class:`~sysdiag.validation.streamed.StreamedRecord` (validated in one
        pass over its blocks).
    cfg : ValidateConfig, optional
        Tests, thresholds, initial-state handling (defaults when None).
    estimation_data : IOData, optional
        The estimation record: its residuals join the residual tests (``cfg.residual_data``)
        and its fit is reported.
    names : list of str, optional
        Dataset names for the report (default ``dataset1``, ...).
    estimation_name : str
        Name of the estimation record.

    Returns
    -------
    ValidationReport

    Raises
    ------
    InputDataError
        No dataset, channels or sample time that do not match the model, records too short
        for the residual tests.
    """
    cfg = cfg or ValidateConfig()
    records = datas if isinstance(datas, list | tuple) else [datas]
    if not records:
        raise InputDataError("validate: no validation dataset given")
    names = list(names) if names else [f"dataset{k + 1}" for k in range(len(records))]
    entries = [(n, "validation", d) for n, d in zip(names, records, strict=True)]
    if estimation_data is not None:
        entries.append((estimation_name, "estimation", estimation_data))
    for name, _, data in entries:
        _check_compatible(model, data, name)
    use = _residual_roles(cfg.residual_data, estimation_data is not None)
    results, pooled = _evaluate(model, entries, cfg, use)
    from sysdiag.validation.streamed import record_rms

    u_rms = record_rms([d for _, _, d in entries], "u")
    y_rms = record_rms([d for _, _, d in entries], "y")
    sampling = sampling_diagnosis(model, pair_weights(model, u_rms, y_rms))
    tests = build_tests(model, cfg, results, pooled, sampling)
    fit_rule = cfg.min_fit_percent is not None or cfg.fit_drop_max is not None
    required = set(cfg.require) | ({"fit"} if fit_rule else set())
    for name, test in tests.items():
        test.required = name in required
    verdict = "fail" if any(t.required and not t.passed for t in tests.values()) else "pass"
    return ValidationReport(
        verdict=verdict,
        tests={n: tests[n] for n in TEST_NAMES if n in tests},
        datasets=results,
        notes=build_notes(tests, sampling) + _streamed_notes(entries),
        model={
            "structure": model.structure,
            "ts": model.ts,
            "orders": _orders(model),
            "channel_pairs": model.poles_zeros(),
        },
        sampling=sampling,
        criteria=criteria(model),
        residual_datasets=[r.name for r in results if r.in_residual_tests],
        series={"pooled": pooled},
    )


# -- evaluation per dataset -----------------------------------------------------------------------


def _residual_roles(choice: str, has_estimation: bool) -> set[str]:
    if choice == "validation" or (choice == "estimation" and not has_estimation):
        return {"validation"}
    return {"estimation"} if choice == "estimation" else {"validation", "estimation"}


def _evaluate(model: Model, entries, cfg: ValidateConfig, use: set[str]):
    ny, nu, max_lag = model.n_outputs, model.n_inputs, cfg.max_lag
    n_noise = noise_parameter_count(model)
    segs: dict[int, list[Segment]] = {i: [] for i in range(ny)}
    results = []
    for name, role, data in entries:
        if isinstance(data, IOData):
            result, data_segs = _evaluate_one(model, name, role, data, cfg, n_noise)
        else:  # a long record (sysdiag.validation.streamed): one pass over its blocks
            from sysdiag.validation.streamed import evaluate_streamed

            result, data_segs = evaluate_streamed(model, name, role, data, cfg, n_noise)
        result.in_residual_tests = role in use and bool(data_segs)
        if result.in_residual_tests:
            for i, seg in enumerate(data_segs):
                segs[i].append(seg)
        results.append(result)
    pooled: dict = {"whiteness": {}, "independence": {}}
    pooled["predictor_diverged"] = [
        r.name for r in results if r.predictor_diverged and r.role in use
    ]
    if not any(segs[i] for i in range(ny)):
        if pooled["predictor_diverged"]:
            return results, pooled  # nothing to pool: the residual tests fail
        raise InputDataError(
            f"validate: no record has the {max(MIN_SAMPLES, max_lag + 2)} residual samples the "
            f"residual tests need with max_lag = {max_lag}",
            hint="give longer records or a smaller validate.max_lag",
        )
    outputs, inputs = entries[0][2].outputs, entries[0][2].inputs
    for i in range(ny):
        white = whiteness(segs[i], max_lag, cfg, n_noise)
        pooled["whiteness"][outputs[i].name] = white
        for j in range(nu):
            pair = f"{outputs[i].name}/{inputs[j].name}"
            pooled["independence"][pair] = _assess_feedback(
                independence(segs[i], j, max_lag, cfg), white
            )
    return results, pooled


def _assess_feedback(indep: dict, white: dict) -> dict:
    """Feedback is only diagnosed from white residuals (see the module docstring of
    :mod:`sysdiag.validation.residuals`)."""
    fb = indep["feedback"]
    fb["assessed"] = bool(white["passed"])
    fb["correlated"] = fb["suspected"]
    fb["suspected"] = fb["suspected"] and fb["assessed"]
    return indep


def _evaluate_one(model: Model, name: str, role: str, data: IOData, cfg, n_noise: int):
    """Residuals, per-record residual tests, fit, PSD and coherence of one record."""
    max_lag = cfg.max_lag
    with np.errstate(all="ignore"):  # an unstable predictor overflows: a verdict, not a warning
        e = residuals(model, data, cfg.initial_state, cfg.discard_samples)
    start = prediction_start(model, cfg.initial_state, cfg.discard_samples, data.n_samples)
    diverged = not np.all(np.isfinite(e[start:]))
    white, indep, segs = {}, {}, []
    if not diverged and data.n_samples - start >= max(MIN_SAMPLES, max_lag + 2):
        for i, cout in enumerate(data.outputs):
            seg = Segment(e[start:, i], data.u[start:])
            segs.append(seg)
            white[cout.name] = whiteness([seg], max_lag, cfg, n_noise)
            for j, cin in enumerate(data.inputs):
                ind = independence([seg], j, max_lag, cfg)
                indep[f"{cout.name}/{cin.name}"] = _assess_feedback(ind, white[cout.name])
    fit = fit_metrics(model, data, cfg)
    y_sim = fit["_series"]["y_sim"]
    psd = {
        c.name: DIVERGED_PSD
        if fit["simulation_diverged"][i]
        else psd_comparison(data.y[:, i], y_sim[:, i], data.ts, cfg)
        for i, c in enumerate(data.outputs)
    }
    coherence = coherence_check(data, cfg.coherence_threshold)
    result = DatasetResult(
        name=name,
        role=role,
        n_samples=data.n_samples,
        residual_start=start,
        in_residual_tests=False,
        predictor_diverged=diverged,
        fit=fit,
        whiteness=white,
        independence=indep,
        psd=psd,
        coherence=coherence,
    )
    result.series = {"time": data.time, "y": data.y, "u": data.u, "e": e, **fit["_series"]}
    result.series["psd"] = {k: v.get("_series") for k, v in psd.items()}
    result.series["coherence"] = coherence.get("_series")
    return result, segs


# -- tests ----------------------------------------------------------------------------------------


def _orders(model: Model):
    if model.poly is not None:
        return [b.orders for b in model.poly]
    return {"nx": int(model.ss.A.shape[0])}


def _streamed_notes(entries) -> list[str]:
    """What differs for a long record validated block by block (its plots, its spectra)."""
    from sysdiag.validation.streamed import streamed_note

    return [streamed_note(name) for name, _, data in entries if not isinstance(data, IOData)]


def _check_compatible(model: Model, data: IOData, name: str) -> None:
    """Refuse a record with other channel counts or sample time than the model, or with
    non-finite samples; a sample time that differs gets a hint."""
    if not isinstance(data, IOData):  # a long record: its blocks are checked as they are read
        from sysdiag.validation.streamed import check_stream

        check_stream(model, data, name)
        return
    try:
        check_channels(
            (data.inputs, data.outputs), (model.inputs, model.outputs), name, "the model's"
        )
        check_like(data, model.n_inputs, model.n_outputs, model.ts, name, "the model's")
    except InputDataError as err:
        if not same_ts(data.ts, model.ts):
            err.hint = "validate on data sampled like the estimation data"
        raise
    if not (np.all(np.isfinite(data.u)) and np.all(np.isfinite(data.y))):
        raise InputDataError(f"{name}: the data contain NaN or infinite values")


def _strip_series(obj):
    if isinstance(obj, dict):
        return {k: _strip_series(v) for k, v in obj.items() if k != "_series"}
    if isinstance(obj, list):
        return [_strip_series(v) for v in obj]
    return obj
