"""One unit's work as a function of file paths: the tasks a fleet run sends to its workers.

A task gets the unit's paths and the fleet's settings (a few strings), reads its own records,
runs the ``identify`` and ``diagnose`` runners and writes the unit's artifacts under
``OUT/units/UNIT/`` (``model.json``, ``diagnosis.json``); it returns small result rows. Any
:class:`~sysdiag.errors.SysdiagError` of a unit (a missing or corrupt record, a failed
estimate) becomes that unit's error row with the error's one line and exit code; the other
units go on.

A stage is skipped when its artifact is up to date: a stamp beside the artifact
(``model.stamp.json``, ``diagnosis.stamp.json``) records the sha256 of the stage's inputs
(config file, records, the baseline model), of the resolved config sections it used and of
the artifact it wrote; the stage reruns when any of them changed.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from sysdiag import __version__
from sysdiag.artifacts.atomic import write_text_atomic
from sysdiag.artifacts.envelope import sha256_file
from sysdiag.artifacts.jsonio import dumps
from sysdiag.errors import EXIT_INTERNAL, EXIT_VERDICT, InputDataError, SysdiagError
from sysdiag.fleet.manifest import UnitSpec
from sysdiag.fleet.stats import record_p_value

#: Per-unit artifacts, under ``OUT/units/UNIT/``.
MODEL_FILE, DIAGNOSIS_FILE = "model.json", "diagnosis.json"
UNITS_DIR = "units"


@dataclass(frozen=True)
class FleetSettings:
    """What every unit's task shares.

    Attributes
    ----------
    out_dir : str
        The fleet's output folder.
    config : str or None
        The fleet's config file (a unit's own config replaces it).
    overrides : tuple of str
        ``--set`` items and the command's flags, applied to every unit's config.
    force : bool
        Recompute even what is up to date.
    """

    out_dir: str
    config: str | None = None
    overrides: tuple[str, ...] = ()
    force: bool = False


@dataclass(frozen=True)
class UnitTask:
    """A task's argument: the unit and the settings."""

    spec: UnitSpec
    settings: FleetSettings


def unit_dir(settings: FleetSettings, unit: str) -> Path:
    """The folder of a unit's artifacts."""
    return Path(settings.out_dir) / UNITS_DIR / unit


def identify_unit(task: UnitTask) -> dict:
    """Identify one unit's baseline model (unless up to date).

    Parameters
    ----------
    task : UnitTask

    Returns
    -------
    dict
        ``unit``, ``status`` (``ok`` or ``error``), ``reused`` (the model was up to date),
        ``model`` (its path), ``structure``, ``fit_percent``, ``exit_code``, ``error``.
    """
    spec = task.spec
    try:
        model_path, reused = _identify(spec, task.settings)
        model = json.loads(Path(model_path).read_text(encoding="utf-8"))
        fits = (model.get("fit") or {}).get("fit_percent") or [None]
        return {
            "unit": spec.unit,
            "status": "ok",
            "reused": reused,
            "model": model_path,
            "structure": model.get("structure", ""),
            "fit_percent": fits[0],
            "exit_code": 0,
            "error": "",
        }
    except SysdiagError as exc:
        return identify_error(spec, exc.exit_code, exc.one_line())
    except Exception as exc:  # a bug in one unit must not stop the fleet
        return identify_error(spec, EXIT_INTERNAL, _internal(exc))


def diagnose_unit(task: UnitTask) -> dict:
    """Identify one unit's baseline (unless up to date), then diagnose its new records.

    Parameters
    ----------
    task : UnitTask

    Returns
    -------
    dict
        ``unit``, ``status``, ``reused`` (``{"identify": bool, "diagnose": bool}``) and
        ``rows``: one per new record (see :func:`diagnosis_rows`), or one error row per
        record with the unit's error.
    """
    spec, settings = task.spec, task.settings
    try:
        model_path, model_reused = _identify(spec, settings)
        diag_path, diag_reused = _diagnose(spec, settings, model_path)
        payload = json.loads(Path(diag_path).read_text(encoding="utf-8"))
        rows = diagnosis_rows(spec, payload)
        reused = {"identify": model_reused, "diagnose": diag_reused}
        return {"unit": spec.unit, "status": "ok", "reused": reused, "rows": rows}
    except SysdiagError as exc:
        code, message = exc.exit_code, exc.one_line()
    except Exception as exc:  # a bug in one unit must not stop the fleet
        code, message = EXIT_INTERNAL, _internal(exc)
    return unit_error(spec, code, message)


def unit_error(spec: UnitSpec, exit_code: int, message: str) -> dict:
    """A unit's result when it failed: one error row per new record."""
    rows = [error_row(spec.unit, spec.name(p), exit_code, message) for p in spec.new]
    return {"unit": spec.unit, "status": "error", "reused": {}, "rows": rows}


def error_row(unit: str, record: str, exit_code: int, message: str) -> dict:
    """A fleet table row for a record that could not be diagnosed."""
    return {
        **_EMPTY_ROW,
        "unit": unit,
        "record": record,
        "verdict": "error",
        "exit_code": int(exit_code),
        "error": message,
    }


_EMPTY_ROW = {
    "unit": "",
    "record": "",
    "verdict": "",
    "exit_code": 0,
    "fault_kind": "",
    "change_percent": None,
    "ci_low": None,
    "ci_high": None,
    "fault": "",
    "alarm_time": None,
    "since": None,
    "detectors": "",
    "p_value": None,
    "false_alarm_rate": None,
    "statistic_ratio": None,
    "error": "",
}


def diagnosis_rows(spec: UnitSpec, payload: dict) -> list[dict]:
    """The fleet table rows of one unit's diagnosis artifact, one per record.

    The primary (first) fault gives ``fault_kind``, ``change_percent`` and its 95 % interval
    ``ci_low``/``ci_high``; ``fault`` lists every fault's label; ``p_value`` is the record's
    (:func:`sysdiag.fleet.stats.record_p_value`).
    """
    rows = []
    for path, ds in zip(spec.new, payload["datasets"], strict=True):
        faults = ds.get("faults") or []
        first = faults[0] if faults else {}
        ci = first.get("ci95") or [None, None]
        stat, thr = first.get("statistic"), first.get("threshold")
        row = {
            **_EMPTY_ROW,
            "unit": spec.unit,
            "record": spec.name(path),
            "verdict": ds["verdict"],
            "exit_code": EXIT_VERDICT if ds["verdict"] == "fault" else 0,
            "fault_kind": first.get("kind", ""),
            "change_percent": first.get("change_percent"),
            "ci_low": ci[0],
            "ci_high": ci[1],
            "fault": "; ".join(f.get("label", f.get("kind", "")) for f in faults),
            "alarm_time": ds.get("alarm_time"),
            "since": first.get("since"),
            "detectors": ",".join(ds.get("alarms") or []),
            "p_value": record_p_value(ds.get("detectors") or {}, ds["alpha_per_detector"]),
            "false_alarm_rate": payload.get("false_alarm_rate"),
            "statistic_ratio": stat / thr if stat is not None and thr else None,
        }
        rows.append(row)
    return rows


# --- the stages -------------------------------------------------------------------------------


def _identify(spec: UnitSpec, settings: FleetSettings) -> tuple[str, bool]:
    from sysdiag.config.schema import dump_section
    from sysdiag.pipeline.identify import run_identify

    config = spec.config or settings.config
    cfg = _config(config, settings.overrides)
    out = unit_dir(settings, spec.unit) / MODEL_FILE
    _check_records(spec, spec.baseline)
    sections = {"system": dump_section(cfg.system), "identify": dump_section(cfg.identify)}
    key = _key("identify", sections, [config, *spec.baseline])
    if not settings.force and _up_to_date(out, key):
        return out.as_posix(), True
    run_identify(cfg, list(spec.baseline), out, config_path=config)
    _stamp(out, key)
    return out.as_posix(), False


def _diagnose(spec: UnitSpec, settings: FleetSettings, model_path: str) -> tuple[str, bool]:
    from sysdiag.config.schema import dump_section
    from sysdiag.pipeline.diagnose import run_diagnose

    config = spec.config or settings.config
    cfg = _config(config, settings.overrides)
    out = unit_dir(settings, spec.unit) / DIAGNOSIS_FILE
    _check_records(spec, spec.new)
    sections = {"system": dump_section(cfg.system), "diagnose": dump_section(cfg.diagnose)}
    key = _key("diagnose", sections, [config, model_path, *spec.new])
    if not settings.force and _up_to_date(out, key):
        return out.as_posix(), True
    run_diagnose(cfg, model_path, list(spec.new), out, config_path=config)
    _stamp(out, key)
    return out.as_posix(), False


def _config(path: str | None, overrides: tuple[str, ...]):
    from sysdiag.config.loader import load_config

    return load_config(path, list(overrides))


def _check_records(spec: UnitSpec, paths) -> None:
    for p in paths:
        if not os.path.isfile(p):
            raise InputDataError(f"{spec.name(p)}: record not found (unit {spec.unit})")


# --- up-to-date stamps ------------------------------------------------------------------------


def _key(stage: str, sections: dict, inputs: list[str | None]) -> str:
    payload = {
        "stage": stage,
        "sysdiag_version": __version__,
        "config": sections,
        "inputs": [sha256_file(p) for p in inputs if p is not None],
    }
    return hashlib.sha256(dumps(payload).encode("utf-8")).hexdigest()


def _stamp_path(artifact: Path) -> Path:
    return artifact.with_suffix(".stamp.json")


def _stamp(artifact: Path, key: str) -> None:
    stamp = {"key": key, "artifact": artifact.name, "sha256": sha256_file(artifact)}
    write_text_atomic(_stamp_path(artifact), dumps(stamp))


def _up_to_date(artifact: Path, key: str) -> bool:
    """The artifact exists, is the one the stamp recorded, and was made from these inputs."""
    stamp_path = _stamp_path(artifact)
    if not artifact.is_file() or not stamp_path.is_file():
        return False
    try:
        stamp = json.loads(stamp_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return stamp.get("key") == key and stamp.get("sha256") == sha256_file(artifact)


def identify_error(spec: UnitSpec, code: int, message: str) -> dict:
    """A unit's :func:`identify_unit` result when it failed."""
    return {
        "unit": spec.unit,
        "status": "error",
        "reused": False,
        "model": "",
        "structure": "",
        "fit_percent": None,
        "exit_code": int(code),
        "error": message,
    }


def _internal(exc: Exception) -> str:
    text = " ".join(str(exc).split())[:300]
    return f"internal error: {type(exc).__name__}: {text} (a bug in sysdiag)"


# --- simulated fleets -------------------------------------------------------------------------


@dataclass(frozen=True)
class SimulateTask:
    """One simulated unit's records to acquire.

    Attributes
    ----------
    unit : str
    folder : str
        Where its records go.
    config : str or None
        The config whose ``acquire`` section simulates the plant.
    overrides : tuple of str
        The unit's plant (``acquire.plant.m=...``) and the user's ``--set`` items.
    records : tuple of (str, int, str)
        File name, seed and ``acquire.faults`` (YAML) of each record.
    """

    unit: str
    folder: str
    config: str | None
    overrides: tuple[str, ...]
    records: tuple[tuple[str, int, str], ...]


def simulate_unit(task: SimulateTask) -> dict:
    """Acquire one simulated unit's records with the ``acquire`` runner.

    Returns
    -------
    dict
        ``unit``, ``files`` written, ``exit_code`` and ``error`` (empty when it worked).
    """
    from sysdiag.pipeline.acquire import run_acquire

    files = []
    try:
        for name, seed, faults in task.records:
            items = [*task.overrides, f"acquire.seed={seed}", f"acquire.faults={faults}"]
            path = Path(task.folder) / name
            run_acquire(_config(task.config, tuple(items)), path, config_path=task.config)
            files.append(path.as_posix())
    except SysdiagError as exc:
        return {
            "unit": task.unit,
            "files": files,
            "exit_code": exc.exit_code,
            "error": exc.one_line(),
        }
    return {"unit": task.unit, "files": files, "exit_code": 0, "error": ""}
