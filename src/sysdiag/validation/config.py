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
    min_fit_percent: float | None = None
    """Least simulation fit on every validation dataset; when set, ``fit`` is required."""
    horizon: Annotated[int, Field(ge=1)] = 1
    """k of the k-step-ahead prediction fit."""
    initial_state: Literal["estimate", "zero", "discard"] = "estimate"
    discard_samples: Annotated[int, Field(ge=0)] = 0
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
