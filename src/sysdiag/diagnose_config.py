"""The ``diagnose:`` config section: detectors, false-alarm rate, isolation."""

from __future__ import annotations

from typing import Annotated

from pydantic import Field

from sysdiag.config_base import StrictModel


class DiagnoseConfig(StrictModel):
    """Options and thresholds of ``sysdiag diagnose``."""

    false_alarm_rate: Annotated[float, Field(gt=0, lt=0.5)] = 0.01
    """Overall false-alarm rate of the verdict per dataset (split over the detectors)."""
