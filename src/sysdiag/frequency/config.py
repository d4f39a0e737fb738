"""The ``bode:`` config section: frequency grid, model bands, non-parametric estimate."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from sysdiag.config.base import StrictModel


class BodeConfig(StrictModel):
    """Options of ``sysdiag bode``.

    ``n_points``, ``scale``, ``f_min``, ``f_max``: the model's frequency grid in Hz (default:
    500 log-spaced points over the three decades below Nyquist). ``band``, ``n_mc``,
    ``confidence``, ``seed``: the model's confidence band (``auto`` = the delta method when the
    model has a parameter covariance). ``method`` and its settings (``window``, ``nperseg``,
    ``noverlap``, ``smoothing``, ``lag``, ``period_samples``, ``drop_periods``): the estimate from
    ``--data``; ``nperseg``/``noverlap`` and ``lag`` left unset are chosen from the record and
    the model's modes (:mod:`sysdiag.frequency.resolution`). ``coherence_threshold`` and
    ``coherence_min_points``: a coherent band is a run of
    at least ``coherence_min_points`` consecutive frequencies whose coherence exceeds the
    threshold.
    """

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
    coherence_min_points: Annotated[int, Field(ge=1)] = 3
    seed: int = 0
