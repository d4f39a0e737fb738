"""The whole config file: every command's section in one pydantic model, and its JSON schema.

Each section's model lives with the package that uses it (``identify.config``,
``frequency.config`` for ``bode:``, ...); this module only assembles them.
"""

from __future__ import annotations

from pydantic import BaseModel, Field, field_validator

from sysdiag.acquire.config import AcquireConfig
from sysdiag.config.base import StrictModel
from sysdiag.config.system import SystemConfig
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.frequency.config import BodeConfig
from sysdiag.identify.config import IdentifyConfig
from sysdiag.params.config import ExtractParamsConfig
from sysdiag.pid.config import PidConfig
from sysdiag.shaping.config import ShapeConfig
from sysdiag.validation.config import ValidateConfig

CONFIG_SCHEMA_VERSION = 1


class SysdiagConfig(StrictModel):
    """A whole experiment config file."""

    schema_version: int = CONFIG_SCHEMA_VERSION
    system: SystemConfig = SystemConfig()
    acquire: AcquireConfig = AcquireConfig()
    identify: IdentifyConfig = IdentifyConfig()
    bode: BodeConfig = BodeConfig()
    extract_params: ExtractParamsConfig = ExtractParamsConfig()
    validate_: ValidateConfig = Field(default=ValidateConfig(), alias="validate")
    diagnose: DiagnoseConfig = DiagnoseConfig()
    shape: ShapeConfig = ShapeConfig()
    pid: PidConfig = PidConfig()

    model_config = {**StrictModel.model_config, "populate_by_name": True}

    @field_validator("schema_version")
    @classmethod
    def _known_version(cls, v: int) -> int:
        if v > CONFIG_SCHEMA_VERSION or v < 1:
            raise ValueError(
                f"schema version {v} is not supported (this sysdiag reads {CONFIG_SCHEMA_VERSION})"
            )
        return v


def config_json_schema() -> dict:
    """The JSON schema of a config file."""
    return SysdiagConfig.model_json_schema(by_alias=True)


def dump_section(model: BaseModel) -> dict:
    """A config section as a plain dict (aliases, no unset defaults dropped) for artifacts."""
    return model.model_dump(mode="json", by_alias=True)
