"""The ``extract_params:`` config section: which template or modal analysis, and how."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from sysdiag.config_base import StrictModel


class ExtractParamsConfig(StrictModel):
    """Options of ``sysdiag extract-params``."""

    template: Literal["sdof", "rigid_stage", "linear", "modal", "lscf"] = "sdof"
    quantity: Literal["displacement", "velocity", "acceleration"] | None = None
    method: Literal["model", "frf-reading", "both"] = "both"
    input: Annotated[int, Field(ge=0)] = 0
    output: Annotated[int, Field(ge=0)] = 0
    interval: Literal["delta", "bootstrap"] = "delta"
    n_boot: Annotated[int, Field(ge=10)] = 200
    equation: str | None = None
    """Linear template, e.g. ``force = m*d2(x)/dt2 + c*d(x)/dt + k*x``."""
    band_hz: tuple[Annotated[float, Field(ge=0)], Annotated[float, Field(gt=0)]] | None = None
    orders: tuple[Annotated[int, Field(ge=2)], Annotated[int, Field(ge=2)]] = (2, 40)
    seed: int = 0
