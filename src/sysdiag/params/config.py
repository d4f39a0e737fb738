"""The ``extract_params:`` config section: which template or modal analysis, and how.

Fields
------
``template``
    ``sdof`` (a model or a frf), ``modal`` (a model), ``lscf`` (a frf), ``rigid_stage`` and
    ``linear`` (a dataset).
``quantity``
    What the output measures for the SDOF template; None takes it from the input's output
    channel, else from ``system.outputs``. None known, or a value that contradicts the
    input's channel (its quantity or unit), is an input-data error (exit 2).
``method``
    SDOF on a model: the exact pole/gain map (``model``), the paper's FRF reading
    (``frf-reading``) or both side by side. A frf is always read (``frf-reading``).
``input``, ``output``
    Channel pair (indices).
``interval``
    ``delta`` (model covariance, or Newey-West for time-data templates) or ``bootstrap``
    (time-data templates: ``n_boot`` replicates of ``segments`` contiguous pieces; a frf's
    reading: ``n_boot`` Monte Carlo draws from its random error, always, and as many
    simulated replicates of a Welch estimate).
``equation``
    The linear template, e.g. ``force = m*d2(x)/dt2 + c*d(x)/dt + k*x``.
``band_hz``
    Frequency band of a frf (default: the coherent span of a data estimate, or all of a
    model's response).
``orders``
    Lowest and highest LSCF model order (every order in between is fitted).
``peak_relation``
    The peak-ratio to damping-ratio relation of the FRF reading.
``coherence_threshold``, ``coherence_min_points``
    A coherent band is a run of at least ``coherence_min_points`` frequencies whose coherence
    exceeds the threshold.
``cutoff_hz``, ``zoh_inputs``
    Time-data templates: the common low-pass cut-off, and whether the inputs were held by a
    zero-order hold (None: yes for simulated datasets, no for imported ones). The reading of a
    measured frf also removes the hold's half-sample lag when its input was held (None: what
    ``bode`` recorded from its datasets, yes for a model's response).
``seed``
    Of the bootstrap and Monte Carlo draws (and of a Welch frf's simulated replicates).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from sysdiag.config.base import StrictModel


class ExtractParamsConfig(StrictModel):
    """Options of ``sysdiag extract-params`` (see the module docstring)."""

    template: Literal["sdof", "rigid_stage", "linear", "modal", "lscf"] = "sdof"
    quantity: Literal["displacement", "velocity", "acceleration"] | None = None
    method: Literal["model", "frf-reading", "both"] = "both"
    input: Annotated[int, Field(ge=0)] = 0
    output: Annotated[int, Field(ge=0)] = 0
    interval: Literal["delta", "bootstrap"] = "delta"
    n_boot: Annotated[int, Field(ge=10)] = 200
    segments: Annotated[int, Field(ge=2)] = 10
    equation: str | None = None
    """Linear template, e.g. ``force = m*d2(x)/dt2 + c*d(x)/dt + k*x``."""
    band_hz: tuple[Annotated[float, Field(ge=0)], Annotated[float, Field(gt=0)]] | None = None
    orders: tuple[Annotated[int, Field(ge=2)], Annotated[int, Field(ge=2)]] = (2, 40)
    peak_relation: Literal["exact", "approximate"] = "exact"
    coherence_threshold: Annotated[float, Field(gt=0, lt=1)] = 0.9
    coherence_min_points: Annotated[int, Field(ge=1)] = 3
    cutoff_hz: Annotated[float, Field(gt=0)] | None = None
    zoh_inputs: bool | None = None
    seed: int = 0

    @model_validator(mode="after")
    def _ordered(self) -> ExtractParamsConfig:
        if self.orders[0] > self.orders[1]:
            raise ValueError(f"orders {list(self.orders)} must be [lowest, highest]")
        if self.band_hz is not None and not self.band_hz[0] < self.band_hz[1]:
            raise ValueError(f"band_hz {list(self.band_hz)} must be [low, high] with low < high")
        return self
