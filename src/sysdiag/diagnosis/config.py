"""The ``diagnose:`` config section: detectors, false-alarm rate, isolation, online monitoring.

Every detector that votes gets the false-alarm rate ``alpha_i`` of the Sidak (or Bonferroni)
split of ``false_alarm_rate`` over the voting detectors, so that the verdict of one dataset
raises a false alarm with probability at most ``false_alarm_rate`` (exactly for independent
statistics, conservatively otherwise). See :mod:`sysdiag.diagnosis.diagnose` for the detectors.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from sysdiag.config.base import StrictModel

DETECTORS = ("variance", "mean", "whiteness", "cusum", "glr", "parameters", "physical", "online")
#: Detectors run by default (``online`` needs a long record and is asked for explicitly).
DEFAULT_DETECTORS = ["variance", "mean", "whiteness", "cusum", "glr", "parameters", "physical"]


class OnlineConfig(StrictModel):
    """Recursive estimation over the record and change detection on its trajectory."""

    enabled: bool = False
    """Run the online detector (also ``sysdiag diagnose --online``)."""
    forgetting: Annotated[float, Field(gt=0.9, lt=1)] = 0.995
    """Forgetting factor lambda of the recursive estimates (the detection trajectory, recursive
    Gauss-Newton from the baseline, and the tracked one): memory 1/(1-lambda) samples."""
    warmup: Annotated[float, Field(ge=0)] = 1.0
    """Seconds at the start of the record in which no online alarm is raised (at least three
    memories)."""
    track: bool = True
    """Also run the recursive estimator of the baseline's structure (RPEM for output error) for
    the plotted trajectory and the parameters before and after the change."""
    p0: Annotated[float, Field(gt=0)] = 1e-3
    """Initial covariance of the tracking recursion (normalised parameters), started at the
    baseline."""


class DiagnoseConfig(StrictModel):
    """Options and thresholds of ``sysdiag diagnose``."""

    false_alarm_rate: Annotated[float, Field(gt=0, lt=0.5)] = 0.01
    """Overall false-alarm rate of the verdict per dataset (split over the detectors)."""
    split: Literal["sidak", "bonferroni"] = "sidak"
    """How ``false_alarm_rate`` is split over the voting detectors."""
    detectors: list[Literal[DETECTORS]] = list(DEFAULT_DETECTORS)  # type: ignore[valid-type]
    """Detectors to run (``online`` is added by ``online.enabled``)."""
    variance_test: Literal["calibrated", "theory", "off"] = "calibrated"
    """``calibrated``: the residual-variance test votes only once ``--calibrate`` has measured
    the record-to-record spread of the noise level (before that it is reported, advisory);
    ``theory``: it votes with the F threshold (noise level constant between records)."""
    template: Literal["auto", "sdof", "none"] = "auto"
    """Physical template of the parameter test: ``auto`` uses the SDOF template for a one-input,
    one-output model from a force to a displacement, velocity or acceleration."""
    whiteness_lags: Annotated[int, Field(ge=1)] = 20
    """Lags of the Ljung-Box whiteness test."""
    cusum_variance_ratio: Annotated[float, Field(gt=1)] = 1.5
    """Design variance ratio rho of the variance CUSUM."""
    cusum_mean_shift: Annotated[float, Field(gt=0)] = 0.5
    """Design mean shift nu (in residual standard deviations) of the two mean CUSUMs."""
    change_min_segment: Annotated[float, Field(gt=0, lt=0.5)] = 0.02
    """Shortest segment, as a fraction of the record, of the GLR and CUSUM warm-up."""
    monte_carlo_runs: Annotated[int, Field(ge=100)] = 600
    """Null simulations that set the CUSUM and GLR thresholds (white Gaussian residuals)."""
    monte_carlo_seed: int = 20240601
    """Seed of those simulations (the thresholds are reproducible)."""
    isolation_alpha: Annotated[float, Field(gt=0, lt=0.5)] = 0.001
    """Level below which a fault signature is rejected as not explaining the change."""
    refit_after_change: bool = True
    """When a change inside the record is detected (and the data before it agree with the
    baseline), size it on the data after the change instead of the whole record."""
    new_mode: bool = True
    """When the baseline's structure identified again on the whole record leaves non-white
    residuals (dynamics its orders cannot describe), probe for a new mode: a refit with two more
    poles (not for a change inside the record)."""
    offsets: Literal["model", "record", "none"] = "model"
    """Levels of the records: ``model`` compares them with the baseline's offsets (the
    estimation data's means), so that a sensor bias shows; ``record`` removes each record's own
    means (a bias then goes unseen); ``none`` removes nothing (see
    :mod:`sysdiag.identify.preprocess`)."""
    online: OnlineConfig = OnlineConfig()
