"""The ``system:`` block of a config: the rig's name, sample time and channels."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from sysdiag.config.base import StrictModel
from sysdiag.data import QUANTITIES, Channel


class ChannelSpec(StrictModel):
    """A channel as declared in the ``system:`` block."""

    name: str = Field(min_length=1)
    unit: str = ""
    quantity: Literal[QUANTITIES] = "other"  # type: ignore[valid-type]

    def to_channel(self, role: str) -> Channel:
        """The :class:`~sysdiag.data.Channel` for this spec with the given role."""
        return Channel(self.name, self.unit, self.quantity, role)


class SystemConfig(StrictModel):
    """The rig: its name, sample time and channels."""

    name: str = "system"
    ts: Annotated[float, Field(gt=0)] | None = None
    inputs: list[ChannelSpec] = []
    outputs: list[ChannelSpec] = []
