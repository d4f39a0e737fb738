"""The ``validate:`` config section: which tests run and their thresholds."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from sysdiag.config.base import StrictModel

#: Every test of ``sysdiag validate``, in report order; any of them may be required.
TEST_NAMES = (
    "whiteness",
    "independence",
    "feedback",
    "fit",
    "psd",
    "coherence",
    "sampling",
    "stability",
    "minimum_phase",
    "parameter_significance",
)

TestName = Literal[TEST_NAMES]  # type: ignore[valid-type]


class ValidateConfig(StrictModel):
    """Options and thresholds of ``sysdiag validate``."""

    max_lag: Annotated[int, Field(ge=1)] = 25
    confidence: Annotated[float, Field(gt=0, lt=1)] = 0.95
    max_lags_outside: Annotated[int, Field(ge=0)] | None = None
    """Lags allowed outside the band; None: what the confidence level expects by chance."""
    ljung_box_alpha: Annotated[float, Field(gt=0, lt=1)] = 0.01
    min_fit_percent: float | None = -100.0
    """Least simulation fit in % on every validation record, the floor of the fit rule. The
    default -100 % (an error twice the output's spread, what a model of the wrong sign scores)
    catches a model that does not simulate the data at all, even where no estimation fit is
    known; a right model scores about 0 % or more however noisy the record (a correct ARX
    model of a closed loop at low SNR: -0.5 to 2.5 %), so a floor of 0 would fail it. None:
    no floor."""
    fit_drop_max: Annotated[float, Field(ge=0)] | None = 20.0
    """Largest drop in points of a validation record's simulation fit below the fit on the
    estimation data (that record when given, else the fit the model recorded). None: no such
    rule. The ``fit`` test is required while either rule is set; a simulation that diverges
    (non-finite, or ``DIVERGENCE_RATIO`` times the record's RMS) fails it."""
    horizon: Annotated[int, Field(ge=1)] = 1
    """k of the k-step-ahead prediction fit."""
    initial_state: Literal["estimate", "zero", "discard"] = "estimate"
    """Initial state of the simulation and prediction the tests and the fit use
    (:mod:`sysdiag.model.simulate`). Whatever it is, the free-run RMS and fit from a zero
    initial state with the transient discarded (the benchmark protocol) are reported beside
    it (:func:`sysdiag.validation.signals.fit_metrics`)."""
    discard_samples: Annotated[int, Field(ge=0)] = 0
    offsets: Literal["model", "record", "none"] = "model"
    """Levels of the validation records: ``model`` judges them against the model's own offsets
    (the estimation data's means), ``record`` removes each record's own means (the model used
    without offsets), ``none`` removes nothing (see :mod:`sysdiag.identify.preprocess`)."""
    coherence_threshold: Annotated[float, Field(gt=0, lt=1)] = 0.9
    psd_peaks: Annotated[int, Field(ge=1)] = 5
    peak_match_tolerance: Annotated[float, Field(gt=0)] = 0.05
    """Relative frequency tolerance when matching PSD peaks of model and data."""
    require: list[TestName] = ["whiteness", "independence"]
    """Tests whose failure fails the verdict; the others are reported only."""
    residual_data: Literal["estimation", "validation", "all"] = "estimation"
    """Records the residual tests use: the estimation data when given (as the paper does), else
    the validation data; only the validation data; or all records pooled."""
    significance_ratio: Annotated[float, Field(gt=0)] = 2.0
    """A parameter with ``|estimate| / std`` at most this is flagged insignificant."""
