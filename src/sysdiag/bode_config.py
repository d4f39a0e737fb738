"""The ``bode:`` config section: frequency grid, model bands, non-parametric estimate."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from sysdiag.config_base import StrictModel


class BodeConfig(StrictModel):
    """Options of ``sysdiag bode``."""

    n_points: Annotated[int, Field(ge=2)] = 500
    scale: Literal["log", "linear"] = "log"
    f_min: Annotated[float, Field(gt=0)] | None = None
    f_max: Annotated[float, Field(gt=0)] | None = None
    band: Literal["auto", "delta", "montecarlo", "none"] = "auto"
    n_mc: Annotated[int, Field(ge=10)] = 500
    confidence: Annotated[float, Field(gt=0, lt=1)] = 0.95
    method: Literal["h1", "h2", "hv", "etfe", "spa", "periodic"] = "h1"
    window: str = "hann"
    nperseg: Annotated[int, Field(ge=8)] | None = None
    noverlap: Annotated[int, Field(ge=0)] | None = None
    smoothing: Annotated[int, Field(ge=1)] | None = None
    lag: Annotated[int, Field(ge=1)] | None = None
    period_samples: Annotated[int, Field(ge=2)] | None = None
    drop_periods: Annotated[int, Field(ge=0)] = 1
    coherence_threshold: Annotated[float, Field(gt=0, lt=1)] = 0.9
    seed: int = 0
