"""Experiment configs: YAML validated by pydantic, ``--set`` overrides, did-you-mean errors.

Precedence: schema defaults < YAML file < ``--set section.key=value`` < explicit command flags
(the commands turn their flags into overrides applied last).
"""

from __future__ import annotations

import difflib
import os
import types
import typing
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, Field, ValidationError, field_validator

from sysdiag.acquire.checks import ChecksConfig
from sysdiag.acquire.importers import ImportConfig
from sysdiag.acquire.repairs import RepairConfig
from sysdiag.acquire.serial_stream import SerialConfig
from sysdiag.config.base import StrictModel
from sysdiag.data import QUANTITIES, Channel
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.errors import ConfigError
from sysdiag.frequency.config import BodeConfig
from sysdiag.identify.config import IdentifyConfig
from sysdiag.params.config import ExtractParamsConfig
from sysdiag.plants.faults import FaultConfig
from sysdiag.plants.noise import NoiseConfig
from sysdiag.plants.simulate import PlantConfig
from sysdiag.shaping.config import PidConfig, ShapeConfig
from sysdiag.signals.config import SignalConfig
from sysdiag.validation.config import ValidateConfig

CONFIG_SCHEMA_VERSION = 1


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

    def for_experiment(self, name: str | None) -> AcquireConfig:
        """This section with the named experiment's fields laid over it."""
        if name is None:
            return self
        if name not in self.experiments:
            known = ", ".join(sorted(self.experiments)) or "none defined"
            suggestion = _did_you_mean(name, list(self.experiments))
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


def read_yaml(path: str | os.PathLike) -> dict:
    """Parse a YAML config file into a dict, with one-line errors naming the file and line."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such config file")
    try:
        text = p.read_text(encoding="utf-8")
        raw = yaml.safe_load(text)
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not a UTF-8 text file") from exc
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ConfigError(f"{p}: YAML syntax error{where}: {problem}") from exc
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ConfigError(f"{p}: a config must be a mapping of sections, got {type(raw).__name__}")
    return raw


def apply_overrides(raw: dict, overrides: list[str] | None) -> dict:
    """Apply ``section.key=value`` overrides (values parsed as YAML) to a raw config dict."""
    for item in overrides or []:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"--set {item}: expected KEY=VALUE, e.g. acquire.seed=3")
        try:
            parsed = yaml.safe_load(value) if value.strip() else None
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {item}: value is not valid YAML") from exc
        set_dotted(raw, key.strip(), parsed)
    return raw


def set_dotted(raw: dict, dotted: str, value: Any) -> None:
    """Set ``raw['a']['b'] = value`` for ``dotted == 'a.b'``, creating mappings on the way.

    A numeric part indexes a list (``acquire.excitation.0.amplitude``).
    """
    parts = dotted.split(".")
    node: Any = raw
    for i, part in enumerate(parts):
        here = ".".join(parts[: i + 1])
        last = i == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ConfigError(f"--set {dotted}: '{here}' is not an index of the list")
            key: Any = int(part)
        elif isinstance(node, dict):
            key = part
        else:
            raise ConfigError(f"--set {dotted}: '{'.'.join(parts[:i])}' is not a section")
        if last:
            node[key] = value
            return
        nxt = node[key] if isinstance(node, list) else node.get(key)
        if nxt is None:
            nxt = node[key] = {}
        node = nxt


def load_config(
    path: str | os.PathLike | None = None, overrides: list[str] | None = None
) -> SysdiagConfig:
    """Load, override and validate a config.

    Parameters
    ----------
    path : path-like, optional
        YAML file; None starts from the defaults.
    overrides : list of str, optional
        ``section.key=value`` items, applied after the file.

    Returns
    -------
    SysdiagConfig

    Raises
    ------
    ConfigError
        One line naming the file, the dotted key and what is wrong.
    """
    raw = read_yaml(path) if path is not None else {}
    raw = apply_overrides(raw, overrides)
    return validate_config(raw, source=str(path) if path is not None else "config")


def validate_config(raw: dict, source: str = "config") -> SysdiagConfig:
    """Validate a raw dict against the schema, turning the first error into one line."""
    try:
        return SysdiagConfig.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(describe_validation_error(exc, source)) from exc


def config_json_schema() -> dict:
    """The JSON schema of a config file."""
    return SysdiagConfig.model_json_schema(by_alias=True)


def dump_section(model: BaseModel) -> dict:
    """A config section as a plain dict (aliases, no unset defaults dropped) for artifacts."""
    return model.model_dump(mode="json", by_alias=True)


# -- error messages -------------------------------------------------------------------------------


def describe_validation_error(exc: ValidationError, source: str) -> str:
    """One line for the first pydantic error: the dotted path, the problem, a suggestion."""
    err = exc.errors()[0]
    path, candidates = _resolve_loc(SysdiagConfig, list(err["loc"]))
    dotted = path or "(top level)"
    if err["type"] == "extra_forbidden":
        key = str(err["loc"][-1])
        suggestion = _did_you_mean(key, candidates)
        tail = f", {suggestion}" if suggestion else ""
        if not suggestion and candidates:
            tail = f" (known keys: {', '.join(sorted(candidates))})"
        return f"{source}: {dotted}: unknown key{tail}"
    msg = err["msg"].removeprefix("Value error, ")
    if err["type"] == "union_tag_invalid" or err["type"] == "union_tag_not_found":
        return f"{source}: {dotted}: {msg}"
    got = err.get("input")
    shown = "" if isinstance(got, (dict, list)) or got is None else f" (got {got!r})"
    return f"{source}: {dotted}: {msg}{shown}"


def _did_you_mean(key: str, candidates: list[str]) -> str:
    match = difflib.get_close_matches(key, candidates, n=1, cutoff=0.6)
    return f"did you mean '{match[0]}'?" if match else ""


def _resolve_loc(model: type, loc: list) -> tuple[str, list[str]]:
    """Walk a pydantic error location through the schema.

    Returns the user-facing dotted path (discriminator tags dropped, list indices as ``[i]``)
    and the valid keys at the point where the walk ends (for did-you-mean).
    """
    parts: list[str] = []
    tp: Any = model
    candidates: list[str] = []
    for i, item in enumerate(loc):
        tp = _unwrap(tp)
        last = i == len(loc) - 1
        if _is_model(tp):
            fields = {(f.alias or name): f for name, f in tp.model_fields.items()}
            candidates = list(fields)
            parts.append(str(item))
            if item not in fields:
                break
            tp = fields[item].annotation
            continue
        origin = typing.get_origin(tp)
        args = typing.get_args(tp)
        if origin is list and isinstance(item, int):
            parts[-1:] = [f"{parts[-1]}[{item}]"] if parts else [f"[{item}]"]
            tp = args[0] if args else Any
            continue
        if origin is dict:
            parts.append(str(item))
            tp = args[1] if len(args) == 2 else Any
            continue
        members = _union_models(tp)
        if members and isinstance(item, str):
            tagged = [m for m in members if _tag(m) == item]
            if tagged:
                tp = tagged[0]
                continue
        if not last:
            parts.append(str(item))
    return ".".join(parts), candidates


def _unwrap(tp):
    while True:
        origin = typing.get_origin(tp)
        if origin is Annotated:
            tp = typing.get_args(tp)[0]
            continue
        if origin in (typing.Union, types.UnionType):
            args = [a for a in typing.get_args(tp) if a is not type(None)]
            if len(args) == 1:
                tp = args[0]
                continue
        return tp


def _is_model(tp) -> bool:
    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _union_models(tp) -> list[type]:
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [_unwrap(a) for a in typing.get_args(tp) if _is_model(_unwrap(a))]
    return []


def _tag(model: type) -> str | None:
    for key in ("type", "kind"):
        field = model.model_fields.get(key)
        if field is not None:
            args = typing.get_args(field.annotation)
            if args:
                return str(args[0])
    return None
