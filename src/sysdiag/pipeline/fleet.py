"""``fleet identify``, ``fleet diagnose`` and ``fleet simulate``: a manifest in, one task a unit
on Dask, per-unit artifacts and the fleet artifact out.

Layout of the output folder ``OUT``::

    OUT/units/UNIT/model.json        the unit's baseline model (identify runner)
    OUT/units/UNIT/diagnosis.json    its new records diagnosed against it (diagnose runner)
    OUT/units/UNIT/*.stamp.json      what each was made from (a rerun skips what is up to date)
    OUT/fleet.h5, OUT/fleet.json     the fleet table and its summary (fleet diagnose)

The config of a unit is its manifest ``config``, else the command's ``-c``, else the
manifest's top-level ``config``; ``--set`` items apply to every unit. The exit code of a fleet
run is its worst unit's: 0 every record healthy, 1 a fault, 2 a unit's input was bad (a
missing or corrupt record), 3 a unit's estimate failed, 4 an internal error.
"""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Callable
from pathlib import Path

from sysdiag.artifacts.atomic import text_writer, write_all
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.fleet_io import write_fleet
from sysdiag.config.loader import load_config
from sysdiag.config.schema import dump_section
from sysdiag.errors import EXIT_INTERNAL, EXIT_OK, EXIT_VERDICT, OutputPathError, UsageError
from sysdiag.fleet.engine import default_workers, run_tasks
from sysdiag.fleet.manifest import UnitSpec, read_manifest, write_manifest_csv
from sysdiag.fleet.stats import CORRECTIONS, fleet_statistics, rank_by_change
from sysdiag.fleet.tasks import (
    FleetSettings,
    SimulateTask,
    UnitTask,
    diagnose_unit,
    identify_error,
    identify_unit,
    simulate_unit,
    unit_error,
)

TABLE_FILE, SUMMARY_FILE = "fleet.h5", "fleet.json"
MANIFEST_FILE, TRUTH_FILE, RECORDS_DIR = "manifest.csv", "truth.csv", "records"


def _check_out_dir(out_dir) -> Path:
    p = Path(out_dir)
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"{p}: the fleet's output is a folder, but this is a file")
    return p


def _engine(workers: int | None, scheduler: str | None, n_tasks: int) -> str:
    if scheduler is not None:
        return f"scheduler {scheduler}"
    if workers == 0:
        return "this process"
    n = min(workers or default_workers(), max(n_tasks, 1))
    return f"local cluster, {n} worker(s)"


def _settings(manifest, out_dir, config_path, overrides, force) -> tuple[FleetSettings, object]:
    config = Path(config_path).as_posix() if config_path is not None else manifest.config
    cfg = load_config(config, list(overrides))  # a bad fleet config stops the run (exit 2)
    settings = FleetSettings(Path(out_dir).as_posix(), config, tuple(overrides), force)
    return settings, cfg


def _lost_message(exc: BaseException) -> str:
    return f"task lost ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})"


def _lost(item: UnitTask, exc: BaseException) -> dict:
    return unit_error(item.spec, EXIT_INTERNAL, _lost_message(exc))


def _lost_identify(item: UnitTask, exc: BaseException) -> dict:
    return identify_error(item.spec, EXIT_INTERNAL, _lost_message(exc))


def run_fleet_identify(
    manifest_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    config_path: str | os.PathLike | None = None,
    overrides: tuple[str, ...] = (),
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    progress: Callable | None = None,
) -> dict:
    """Identify every unit's baseline model, one task a unit.

    Parameters
    ----------
    manifest_path : path-like
        The fleet manifest (:mod:`sysdiag.fleet.manifest`).
    out_dir : path-like
        Output folder (``OUT/units/UNIT/model.json``).
    config_path : path-like, optional
        The fleet's config (else the manifest's).
    overrides : tuple of str
        ``--set`` items for every unit.
    workers, scheduler
        The engine (:func:`sysdiag.fleet.engine.run_tasks`).
    force : bool
        Identify again even the models that are up to date.
    progress : callable, optional
        ``progress(done, total)`` in units.

    Returns
    -------
    dict
        ``units`` (one result a unit), ``summary`` (JSON-ready), ``exit_code``.
    """
    manifest = read_manifest(manifest_path)
    out = _check_out_dir(out_dir)
    settings, _ = _settings(manifest, out, config_path, overrides, force)
    tasks = [UnitTask(spec, settings) for spec in manifest.units]
    results = run_tasks(
        identify_unit,
        tasks,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        on_lost=_lost_identify,
        name="sysdiag-identify",
    )
    exit_code = max([r["exit_code"] for r in results] + [EXIT_OK])
    summary = {
        "manifest": Path(manifest.path).name,
        "units": len(results),
        "identified": sum(r["status"] == "ok" and not r["reused"] for r in results),
        "reused": sum(bool(r["reused"]) for r in results),
        "errors": sum(r["status"] == "error" for r in results),
        "engine": _engine(workers, scheduler, len(tasks)),
        "models": [{k: v for k, v in r.items() if k != "status"} for r in results],
    }
    return {"units": results, "summary": summary, "exit_code": exit_code}


def run_fleet_diagnose(
    manifest_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    config_path: str | os.PathLike | None = None,
    overrides: tuple[str, ...] = (),
    workers: int | None = None,
    scheduler: str | None = None,
    force: bool = False,
    correction: str = "none",
    progress: Callable | None = None,
) -> dict:
    """Identify each unit's baseline (unless up to date) and diagnose its new records.

    Parameters
    ----------
    manifest_path, out_dir, config_path, overrides, workers, scheduler, force, progress
        As for :func:`run_fleet_identify`.
    correction : {"none", "sidak", "bh"}
        Fleet-wide rate on top of each record's (:mod:`sysdiag.fleet.stats`): with ``sidak``
        or ``bh`` a record counts as a fault (the exit code) only when it alarms fleet-wide.

    Returns
    -------
    dict
        ``rows`` (the fleet table), ``summary`` (the fleet.json content without the
        envelope), ``run`` (engine, units computed and reused), ``paths``, ``exit_code``.
    """
    if correction not in CORRECTIONS:
        raise UsageError(f"fleet correction '{correction}': expected one of {CORRECTIONS}")
    manifest = read_manifest(manifest_path)
    out = _check_out_dir(out_dir)
    settings, cfg = _settings(manifest, out, config_path, overrides, force)
    tasks = [UnitTask(spec, settings) for spec in manifest.units]
    results = run_tasks(
        diagnose_unit,
        tasks,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        on_lost=_lost,
        name="sysdiag-diagnose",
    )
    rows = [row for r in results for row in r["rows"]]
    stats = fleet_statistics(rows, correction)
    for row, alarm in zip(rows, stats.pop("fleet_alarms"), strict=True):
        row["fleet_alarm"] = alarm
    summary = {
        "manifest": Path(manifest.path).name,
        "statistics": stats,
        "ranking": _ranking(rows, manifest.units),
        "errors": [r for r in rows if r["verdict"] == "error"],
        "rows": rows,
    }
    section = {
        "system": dump_section(cfg.system),
        "diagnose": dump_section(cfg.diagnose),
        "fleet": {"correction": correction, "overrides": list(overrides)},
    }
    envelope = make_envelope("fleet", [manifest.path, settings.config], section)
    table, summary_path = out / TABLE_FILE, out / SUMMARY_FILE
    write_fleet(table, summary_path, rows, summary, envelope)
    errors = [r["exit_code"] for r in rows if r["verdict"] == "error"]
    faults = any(r["fleet_alarm"] for r in rows)
    exit_code = max([*errors, EXIT_VERDICT if faults else EXIT_OK])
    run = {
        "engine": _engine(workers, scheduler, len(tasks)),
        "units": len(results),
        "identified": sum(not r["reused"].get("identify", True) for r in results),
        "diagnosed": sum(not r["reused"].get("diagnose", True) for r in results),
        "reused": sum(bool(r["reused"].get("diagnose")) for r in results),
        "errors": sum(r["status"] == "error" for r in results),
    }
    return {
        "rows": rows,
        "summary": summary,
        "run": run,
        "paths": [table, summary_path],
        "exit_code": exit_code,
    }


def _ranking(rows: list[dict], units: list[UnitSpec]) -> list[dict]:
    """One entry a faulty unit, largest change first: its largest fault and its first faulty
    record (since when, in the manifest's order of records)."""
    order = {(u.unit, u.name(p)): i for u in units for i, p in enumerate(u.new)}
    first: dict[str, dict] = {}
    for row in rows:
        if row["verdict"] == "fault" and row.get("fleet_alarm"):
            seen = first.get(row["unit"])
            if (
                seen is None
                or order[(row["unit"], row["record"])] < order[(seen["unit"], seen["record"])]
            ):
                first[row["unit"]] = row
    ranked, taken = [], set()
    for row in rank_by_change([r for r in rows if r.get("fleet_alarm")]):
        if row["unit"] in taken:
            continue
        taken.add(row["unit"])
        keep = (
            "unit",
            "record",
            "fault_kind",
            "change_percent",
            "ci_low",
            "ci_high",
            "fault",
            "alarm_time",
            "detectors",
            "p_value",
        )
        entry = {k: row[k] for k in keep}
        entry["first_fault_record"] = first[row["unit"]]["record"]
        ranked.append(entry)
    return ranked


def run_fleet_simulate(
    config_path: str | os.PathLike,
    out_dir: str | os.PathLike,
    overrides: tuple[str, ...] = (),
    n_units: int = 200,
    n_faults: int = 10,
    days: int = 1,
    spread: float = 0.05,
    seed: int = 1,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable | None = None,
) -> dict:
    """Simulate a fleet of SDOF units with the config's ``acquire`` section: each unit's
    baseline and new records, a manifest and the truth.

    Writes ``OUT/records/UNIT/baseline.h5`` and ``dayN.h5``, ``OUT/manifest.csv`` (paths
    relative to it) and ``OUT/truth.csv`` (each unit's m, k, c and injected fault: kind, the
    kinds a diagnosis may name for it, size in percent, the records that have it). The design is
    :func:`sysdiag.fleet.design.design_fleet`.

    Returns
    -------
    dict
        ``summary`` (JSON-ready), ``paths`` (manifest, truth), ``units`` (the designs),
        ``exit_code`` (the worst unit's acquire).
    """
    from sysdiag.fleet.design import ACCEPTED_KINDS, design_fleet

    cfg = load_config(config_path, list(overrides))
    plant = cfg.acquire.plant
    if cfg.acquire.source != "simulate" or getattr(plant, "type", None) != "sdof":
        raise UsageError(
            f"{config_path}: fleet simulate needs acquire.source simulate with an sdof plant"
        )
    if n_units < 1 or not 0 <= n_faults <= n_units or days < 1:
        raise UsageError("fleet simulate: need --units >= 1, 0 <= --faults <= --units, --days >= 1")
    out = _check_out_dir(out_dir)
    units = design_fleet(n_units, n_faults, plant.m, plant.k, plant.c, days, spread, seed)
    config = Path(config_path).as_posix()
    tasks = []
    for u in units:
        plant_items = (f"acquire.plant.m={u.m}", f"acquire.plant.k={u.k}", f"acquire.plant.c={u.c}")
        records = [("baseline.h5", u.baseline_seed, "[]")]
        records += [
            (f"day{d + 1}.h5", s, json.dumps(u.faults_on(d))) for d, s in enumerate(u.record_seeds)
        ]
        folder = (out / RECORDS_DIR / u.unit).as_posix()
        tasks.append(
            SimulateTask(u.unit, folder, config, (*overrides, *plant_items), tuple(records))
        )
    results = run_tasks(
        simulate_unit,
        tasks,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
        name="sysdiag-simulate",
    )
    failed = [r for r in results if r["exit_code"]]
    if failed:
        raise UsageError(f"fleet simulate: unit {failed[0]['unit']}: {failed[0]['error']}")
    specs = []
    for u in units:
        rel = [f"{RECORDS_DIR}/{u.unit}/baseline.h5"]
        rel += [f"{RECORDS_DIR}/{u.unit}/day{d + 1}.h5" for d in range(days)]
        specs.append(UnitSpec(u.unit, (rel[0],), tuple(rel[1:]), None, {p: p for p in rel}))
    truth = _truth_csv(units, ACCEPTED_KINDS)
    manifest_path, truth_path = out / MANIFEST_FILE, out / TRUTH_FILE
    write_all(
        [(manifest_path, text_writer(write_manifest_csv(specs))), (truth_path, text_writer(truth))]
    )
    summary = {
        "manifest": manifest_path.as_posix(),
        "truth": truth_path.as_posix(),
        "units": n_units,
        "faults": n_faults,
        "records": n_units * (1 + days),
        "engine": _engine(workers, scheduler, len(tasks)),
    }
    return {
        "summary": summary,
        "paths": [manifest_path, truth_path],
        "units": units,
        "exit_code": EXIT_OK,
    }


#: Columns of the simulated fleet's truth table.
TRUTH_COLUMNS = (
    "unit",
    "m",
    "k",
    "c",
    "fault_kind",
    "accepted_kinds",
    "truth_percent",
    "fault_records",
)


def _truth_csv(units, accepted) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(TRUTH_COLUMNS)
    for u in units:
        kind = u.fault_kind
        writer.writerow(
            [
                u.unit,
                repr(u.m),
                repr(u.k),
                repr(u.c),
                kind,
                ";".join(accepted.get(kind, (kind,))) if kind else "",
                "" if u.truth_percent is None else repr(round(u.truth_percent, 6)),
                ";".join(
                    f"{RECORDS_DIR}/{u.unit}/day{d + 1}.h5"
                    for d in range(len(u.record_seeds))
                    if u.faults_on(d)
                ),
            ]
        )
    return buf.getvalue()


def read_truth(path: str | os.PathLike) -> dict[str, dict]:
    """Read a simulated fleet's ``truth.csv``: unit -> its row (numbers as floats, kinds split).

    Raises
    ------
    InputDataError
        Missing file or column.
    """
    from sysdiag.errors import InputDataError

    p = Path(path)
    if not p.is_file():
        raise InputDataError(f"{p}: truth table not found")
    reader = csv.DictReader(io.StringIO(p.read_text(encoding="utf-8")))
    missing = [c for c in TRUTH_COLUMNS if c not in (reader.fieldnames or [])]
    if missing:
        raise InputDataError(f"{p}: line 1: missing column(s) {', '.join(missing)}")
    out = {}
    for row in reader:
        out[row["unit"]] = {
            **row,
            "m": float(row["m"]),
            "k": float(row["k"]),
            "c": float(row["c"]),
            "accepted_kinds": [k for k in row["accepted_kinds"].split(";") if k],
            "fault_records": [r for r in row["fault_records"].split(";") if r],
            "truth_percent": float(row["truth_percent"]) if row["truth_percent"] else None,
        }
    return out
