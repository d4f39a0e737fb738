"""The ``validate:`` config section: which tests run and their thresholds."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from sysdiag.config_base import StrictModel


class ValidateConfig(StrictModel):
    """Options and thresholds of ``sysdiag validate``."""

    max_lag: Annotated[int, Field(ge=1)] = 25
    confidence: Annotated[float, Field(gt=0, lt=1)] = 0.95
    max_lags_outside: Annotated[int, Field(ge=0)] | None = None
    """Lags allowed outside the band; None: what the confidence level expects by chance."""
    ljung_box_alpha: Annotated[float, Field(gt=0, lt=1)] = 0.01
    min_fit_percent: float | None = None
    horizon: Annotated[int, Field(ge=1)] = 1
    """k of the k-step-ahead prediction fit."""
    initial_state: Literal["estimate", "zero", "discard"] = "estimate"
    discard_samples: Annotated[int, Field(ge=0)] = 0
    coherence_threshold: Annotated[float, Field(gt=0, lt=1)] = 0.9
    psd_peaks: Annotated[int, Field(ge=1)] = 5
    peak_match_tolerance: Annotated[float, Field(gt=0)] = 0.05
    """Relative frequency tolerance when matching PSD peaks of model and data."""
    require: list[str] = ["whiteness", "independence"]
    """Tests whose failure fails the verdict; the others are reported only."""
