"""The ``shape:`` and ``pid:`` config sections."""

from __future__ import annotations

from sysdiag.config_base import StrictModel


class ShapeConfig(StrictModel):
    """Options of ``sysdiag shape``."""


class PidConfig(StrictModel):
    """Options of ``sysdiag pid``."""
