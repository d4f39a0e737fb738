"""The ``acquire:`` config section: where a dataset comes from, and its named experiments."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, PrivateAttr, field_validator

from sysdiag.acquire.checks import ChecksConfig
from sysdiag.acquire.importers import ImportConfig
from sysdiag.acquire.repairs import RepairConfig
from sysdiag.acquire.serial_stream import SerialConfig
from sysdiag.config.base import StrictModel
from sysdiag.config.messages import did_you_mean
from sysdiag.errors import ConfigError
from sysdiag.plants.config import PlantConfig
from sysdiag.plants.faults import FaultConfig
from sysdiag.plants.noise import NoiseConfig
from sysdiag.signals.config import SignalConfig


def _as_list(value):
    if value is None or isinstance(value, list):
        return value
    return [value]


class ExperimentConfig(StrictModel):
    """A named variant of the acquisition (e.g. estimation, validation, a faulty run)."""

    description: str = ""
    excitation: list[SignalConfig] | None = None
    duration: Annotated[float, Field(gt=0)] | None = None
    seed: int | None = None
    noise: NoiseConfig | None = None
    faults: list[FaultConfig] | None = None

    _wrap = field_validator("excitation", mode="before")(_as_list)


class AcquireConfig(StrictModel):
    """The ``acquire:`` section: where the dataset comes from."""

    source: Literal["simulate", "signal", "import", "serial"] = "simulate"
    duration: Annotated[float, Field(gt=0)] | None = None
    seed: int = 0
    excitation: list[SignalConfig] = []
    plant: PlantConfig | None = None
    noise: NoiseConfig | None = None
    faults: list[FaultConfig] = []
    import_: ImportConfig | None = Field(default=None, alias="import")
    serial: SerialConfig | None = None
    checks: ChecksConfig = ChecksConfig()
    repair: RepairConfig = RepairConfig()
    experiments: dict[str, ExperimentConfig] = {}

    model_config = {**StrictModel.model_config, "populate_by_name": True}

    _wrap = field_validator("excitation", mode="before")(_as_list)
    _applied_experiment: str | None = PrivateAttr(default=None)

    def for_experiment(self, name: str | None) -> AcquireConfig:
        """This section with the named experiment's fields laid over it.

        A config loaded with the experiment (:func:`sysdiag.config.loader.load_config`) has it
        laid over already, under the ``--set`` overrides and flags, and is returned as it is.
        """
        if name is None or name == self._applied_experiment:
            return self
        if name not in self.experiments:
            known = ", ".join(sorted(self.experiments)) or "none defined"
            suggestion = did_you_mean(name, list(self.experiments))
            raise ConfigError(
                f"acquire.experiments: no experiment '{name}'"
                + (f", {suggestion}" if suggestion else "")
                + f" (known: {known})"
            )
        exp = self.experiments[name]
        update = {
            k: getattr(exp, k)
            for k in ("excitation", "duration", "seed", "noise", "faults")
            if k in exp.model_fields_set
        }
        return self.model_copy(update=update)
