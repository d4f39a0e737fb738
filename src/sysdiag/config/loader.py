"""Loading a config: YAML file, ``--set`` overrides, validation against the schema.

Precedence: schema defaults < YAML file < ``--set section.key=value`` < explicit command flags
(the commands turn their flags into overrides applied last).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from sysdiag.config.messages import describe_validation_error, did_you_mean
from sysdiag.config.schema import SysdiagConfig
from sysdiag.errors import ConfigError


def _parse(text: str):
    """``yaml.safe_load`` through libyaml when PyYAML has it (eight times faster: a fleet
    worker reads the config twice a unit); a document it refuses is parsed again by the
    Python parser, whose error marks and wording the messages are written for."""
    loader = getattr(yaml, "CSafeLoader", None)
    if loader is not None:
        try:
            return yaml.load(text, Loader=loader)  # noqa: S506 - the safe loader
        except yaml.YAMLError:
            pass
    return yaml.safe_load(text)


def read_yaml(path: str | os.PathLike) -> dict:
    """Parse a YAML config file into a dict, with one-line errors naming the file and line."""
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"{p}: no such config file")
    try:
        text = p.read_text(encoding="utf-8")
        raw = _parse(text)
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


#: The fields of an ``acquire.experiments`` entry that replace the section's.
EXPERIMENT_FIELDS = ("excitation", "duration", "seed", "noise", "faults")


def load_config(
    path: str | os.PathLike | None = None,
    overrides: list[str] | None = None,
    experiment: str | None = None,
) -> SysdiagConfig:
    """Load, override and validate a config.

    Precedence: schema defaults < the YAML file < the named experiment's fields < ``overrides``
    (``--set``, then the command's flags).

    Parameters
    ----------
    path : path-like, optional
        YAML file; None starts from the defaults.
    overrides : list of str, optional
        ``section.key=value`` items, applied after the file and the experiment.
    experiment : str, optional
        An entry of ``acquire.experiments`` to lay over the ``acquire`` section first.

    Returns
    -------
    SysdiagConfig

    Raises
    ------
    ConfigError
        One line naming the file, the dotted key and what is wrong.
    """
    raw = read_yaml(path) if path is not None else {}
    source = str(path) if path is not None else "config"
    raw = apply_overrides(raw, overrides)
    if experiment is not None:
        # overrides may edit the experiment itself (acquire.experiments.NAME.faults=...): apply
        # them, lay the experiment over the section, then apply them again so that the ones on
        # the section's own keys win over the experiment
        _lay_experiment_over(raw, experiment, source)
        raw = apply_overrides(raw, overrides)
    cfg = validate_config(raw, source=source)
    if experiment is not None:
        cfg.acquire._applied_experiment = experiment
    return cfg


def _lay_experiment_over(raw: dict, name: str, source: str) -> None:
    acquire = raw.get("acquire") if isinstance(raw.get("acquire"), dict) else {}
    experiments = acquire.get("experiments") if isinstance(acquire.get("experiments"), dict) else {}
    if name not in experiments:
        known = ", ".join(sorted(experiments)) or "none defined"
        suggestion = did_you_mean(name, list(experiments))
        raise ConfigError(
            f"{source}: acquire.experiments: no experiment '{name}'"
            + (f", {suggestion}" if suggestion else "")
            + f" (known: {known})"
        )
    entry = experiments[name] if isinstance(experiments[name], dict) else {}
    raw.setdefault("acquire", acquire)
    for key in EXPERIMENT_FIELDS:
        if key in entry:
            acquire[key] = entry[key]


def validate_config(raw: dict, source: str = "config") -> SysdiagConfig:
    """Validate a raw dict against the schema, turning the first error into one line."""
    try:
        return SysdiagConfig.model_validate(raw)
    except ValidationError as exc:
        raise ConfigError(describe_validation_error(exc, source, SysdiagConfig)) from exc
