"""The ``bode:`` config section: frequency grid, model bands, non-parametric estimate."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from sysdiag.config.base import StrictModel


class ImpactConfig(StrictModel):
    """Impact-hammer processing of ``bode --method impact`` (:mod:`sysdiag.frequency.impact`).

    ``trigger``: level as a fraction of the record's largest force; ``pretrigger``: samples
    kept before the trigger; ``record_samples``: samples per hit (default: the shortest
    spacing of the hits); ``min_spacing_s``: force pulses closer than this are one hit (a
    double hit); ``force_window``: fraction of the hit record the force window keeps (at
    least the pulse); ``exp_end``: value of the exponential response window at the record's
    end (1: none; its added damping is removed from the reported damping);
    ``overload_samples``: samples at a channel's largest magnitude that mark it clipped;
    ``offset``: remove the mean of the pre-trigger samples (``pretrigger``) or not.
    """

    trigger: Annotated[float, Field(gt=0, lt=1)] = 0.1
    pretrigger: Annotated[int, Field(ge=0)] = 16
    record_samples: Annotated[int, Field(ge=8)] | None = None
    min_spacing_s: Annotated[float, Field(gt=0)] = 0.05
    force_window: Annotated[float, Field(gt=0, le=1)] = 0.01
    exp_end: Annotated[float, Field(gt=0, le=1)] = 1.0
    overload_samples: Annotated[int, Field(ge=2)] = 3
    offset: Literal["pretrigger", "none"] = "pretrigger"


class BodeConfig(StrictModel):
    """Options of ``sysdiag bode``.

    ``n_points``, ``scale``, ``f_min``, ``f_max``: the model's frequency grid in Hz (default:
    500 log-spaced points over the three decades below Nyquist). ``band``, ``n_mc``,
    ``confidence``, ``seed``: the model's confidence band (``auto`` = the delta method when the
    model has a parameter covariance). ``method`` and its settings (``window``, ``nperseg``,
    ``noverlap``, ``smoothing``, ``lag``, ``period_samples``, ``drop_periods``;
    ``impact`` and ``impact_estimator`` for the impact-hammer method): the estimate from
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
    method: Literal["h1", "h2", "hv", "etfe", "spa", "periodic", "impact"] = "h1"
    impact_estimator: Literal["h1", "h2"] = "h1"
    impact: ImpactConfig = Field(default_factory=ImpactConfig)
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
