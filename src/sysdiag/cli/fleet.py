"""``sysdiag fleet``: identify and diagnose every unit of a fleet, on Dask."""

from __future__ import annotations

import click

from sysdiag.cli.options import Output, config_options, output_options
from sysdiag.cli.views.format import number
from sysdiag.errors import SysdiagError

#: Fleet-wide corrections (kept here so that ``--help`` imports no fleet module).
CORRECTIONS = ("none", "sidak", "bh")


class FleetFailure(SysdiagError):
    """A fleet run whose worst unit failed: its exit code is that unit's (1 fault, 2-4 error)."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code


def _engine_options(f):
    f = click.option(
        "--scheduler",
        metavar="ADDRESS",
        help="Use an existing Dask scheduler (tcp://host:port) instead of a local cluster; "
        "its workers must see the same files.",
    )(f)
    f = click.option(
        "--workers",
        type=click.IntRange(min=0),
        help="Worker processes of the local Dask cluster (default: the CPU count); 0 runs "
        "the units one after another in this process, without Dask.",
    )(f)
    return f


def _out_dir_option(f):
    return click.option(
        "-o",
        "--out",
        "out_dir",
        required=True,
        type=click.Path(dir_okay=True, file_okay=False),
        metavar="DIR",
        help="Output folder: units/UNIT/model.json and diagnosis.json, fleet.h5, fleet.json.",
    )(f)


def _force_option(f):
    return click.option(
        "--force",
        is_flag=True,
        help="Recompute every unit; by default a unit whose artifacts are up to date with "
        "its inputs (sha256 of records, config and baseline) is skipped.",
    )(f)


@click.group("fleet")
def fleet():
    """Identify and diagnose every unit of a fleet against its own baseline, on Dask.

    A manifest (CSV or YAML) lists each unit's id, baseline record(s), new records and
    optional config; paths are relative to the manifest. One task per unit reads its own
    files on a worker of a local Dask cluster (--workers, default the CPU count) or of an
    existing one (--scheduler tcp://host:port) and writes the unit's artifacts; a unit that
    fails is an error row with its one-line error and the others go on.

    \b
    $ sysdiag fleet simulate -c configs/nozzle.yaml --units 200 --faults 20 -o runs/fleet
    $ sysdiag fleet identify runs/fleet/manifest.csv -c configs/nozzle.yaml -o runs/fleet/out
    $ sysdiag fleet diagnose runs/fleet/manifest.csv -c configs/nozzle.yaml -o runs/fleet/out

    Exit code: the worst unit's (0 healthy, 1 a fault, 2 bad input, 3 estimation failed).
    """


@fleet.command("identify")
@click.argument("manifest", type=click.Path(dir_okay=False))
@config_options
@_out_dir_option
@_engine_options
@_force_option
@output_options
def identify(manifest, config_path, overrides, out_dir, workers, scheduler, force, out: Output):
    """Identify every unit's baseline model (OUT/units/UNIT/model.json).

    \b
    $ sysdiag fleet identify runs/fleet/manifest.csv -c configs/nozzle.yaml -o runs/fleet/out
    """
    from sysdiag.pipeline.fleet import run_fleet_identify

    with out.progress("fleet identify", None) as bar:
        result = run_fleet_identify(
            manifest,
            out_dir,
            config_path=config_path,
            overrides=tuple(overrides),
            workers=workers,
            scheduler=scheduler,
            force=force,
            progress=bar.update,
        )
    summary = result["summary"]
    out.log(
        f"fleet identify: {summary['identified']} identified, {summary['reused']} up to date, "
        f"{summary['errors']} error(s) on {summary['engine']}",
        level=1,
    )
    out.result(summary, lambda: [_identify_table(summary)])
    bad = [m for m in summary["models"] if m["exit_code"]]
    if bad:
        raise FleetFailure(
            f"fleet identify: {len(bad)} of {summary['units']} unit(s) failed; "
            f"{bad[0]['unit']}: {bad[0]['error']}",
            result["exit_code"],
        )


@fleet.command("diagnose")
@click.argument("manifest", type=click.Path(dir_okay=False))
@config_options
@_out_dir_option
@_engine_options
@_force_option
@click.option(
    "--false-alarm-rate",
    type=float,
    help="False-alarm rate of each record's verdict (diagnose.false_alarm_rate).",
)
@click.option(
    "--fleet-rate",
    "correction",
    type=click.Choice(CORRECTIONS),
    default="none",
    show_default=True,
    help="Fleet-wide rate on top: sidak (the whole fleet false-alarms at the rate) or bh "
    "(Benjamini-Hochberg: that fraction of the alarms false); none keeps each record's.",
)
@click.option("--all", "show_all", is_flag=True, help="Print every record, not only the faults.")
@output_options
def diagnose(
    manifest,
    config_path,
    overrides,
    out_dir,
    workers,
    scheduler,
    force,
    false_alarm_rate,
    correction,
    show_all,
    out: Output,
):
    """Identify each unit's baseline (unless up to date) and diagnose its new records.

    Writes each unit's model and diagnosis, the fleet table OUT/fleet.h5 (one row a record:
    unit, record, verdict, fault kind, size with its 95 % interval, alarm time, detectors,
    p-value, error) and its summary OUT/fleet.json: how many false alarms the fleet size
    implies by chance at the rate, the bound chance exceeds in 1 % of fleets, and the faulty
    units ranked by the size of their change, with the first record that showed it. Prints
    the ranking (--json: the summary).

    \b
    $ sysdiag fleet diagnose runs/fleet/manifest.csv -c configs/nozzle.yaml -o runs/fleet/out
    Fleet-wide false discovery rate of 5 %, on an existing Dask cluster:
    $ sysdiag fleet diagnose runs/fleet/manifest.csv -c configs/nozzle.yaml -o runs/fleet/out \\
          --fleet-rate bh --false-alarm-rate 0.05 --scheduler tcp://10.0.0.5:8786
    """
    from sysdiag.cli.options import flag_overrides
    from sysdiag.pipeline.fleet import run_fleet_diagnose

    flags = flag_overrides({"diagnose.false_alarm_rate": false_alarm_rate})
    with out.progress("fleet diagnose", None) as bar:
        result = run_fleet_diagnose(
            manifest,
            out_dir,
            config_path=config_path,
            overrides=(*overrides, *flags),
            workers=workers,
            scheduler=scheduler,
            force=force,
            correction=correction,
            progress=bar.update,
        )
    run = result["run"]
    out.log(
        f"fleet diagnose: {run['diagnosed']} unit(s) diagnosed, {run['reused']} up to date, "
        f"{run['errors']} error(s) on {run['engine']}",
        level=1,
    )
    summary = result["summary"]
    out.result({**summary, "run": run}, lambda: _diagnose_tables(summary, show_all))
    if result["exit_code"]:
        stats = summary["statistics"]
        first = (summary["errors"] or summary["ranking"])[0]
        what = first.get("error") or first.get("fault")
        raise FleetFailure(
            f"fleet diagnose: {stats['fleet_faults']} fault(s), {stats['errors']} error(s) in "
            f"{stats['records']} record(s) of {stats['units']} unit(s); "
            f"{first['unit']} {first['record']}: {what}",
            result["exit_code"],
        )


@fleet.command("simulate")
@config_options
@click.option(
    "-o", "--out", "out_dir", required=True, type=click.Path(file_okay=False), metavar="DIR",
    help="Folder for records/UNIT/*.h5, manifest.csv and truth.csv.",
)  # fmt: skip
@click.option("--units", "n_units", type=click.IntRange(min=1), default=200, show_default=True)
@click.option(
    "--faults",
    "n_faults",
    type=click.IntRange(min=0),
    default=20,
    show_default=True,
    help="Units with an injected fault (stiffness, mass, damping, sensor bias, sensor gain "
    "in turn, sizes of a few percent).",
)
@click.option(
    "--days",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="New records per unit (a fault appears on one of them and stays).",
)
@click.option(
    "--spread",
    type=click.FloatRange(min=0, max=0.2),
    default=0.05,
    show_default=True,
    help="Relative spread of each unit's m, k and c about the config's plant.",
)
@click.option("--seed", type=int, default=1, show_default=True, help="Seed of the design.")
@_engine_options
@output_options
def simulate(
    config_path,
    overrides,
    out_dir,
    n_units,
    n_faults,
    days,
    spread,
    seed,
    workers,
    scheduler,
    out: Output,
):
    """Simulate a fleet of SDOF units with the config's plant: records, manifest and truth.

    Each unit gets its own m, k, c (the config's, spread by --spread), a healthy baseline
    record and --days new records; --faults of the units get a fault of known kind and size.
    truth.csv lists what was injected, for checking a fleet diagnosis.

    \b
    $ sysdiag fleet simulate -c configs/nozzle.yaml --units 200 --faults 20 -o runs/fleet
    """
    from sysdiag.errors import UsageError
    from sysdiag.pipeline.fleet import run_fleet_simulate

    if config_path is None:
        raise UsageError("fleet simulate: give the plant's config with -c")
    with out.progress("fleet simulate", None) as bar:
        result = run_fleet_simulate(
            config_path,
            out_dir,
            overrides=tuple(overrides),
            n_units=n_units,
            n_faults=n_faults,
            days=days,
            spread=spread,
            seed=seed,
            workers=workers,
            scheduler=scheduler,
            progress=bar.update,
        )
    summary = result["summary"]
    out.result(summary, lambda: [_simulate_table(summary)])


# --- tables -------------------------------------------------------------------------------------


def _identify_table(summary):
    from rich.table import Table

    title = (
        f"fleet identify: {summary['units']} unit(s), {summary['identified']} identified, "
        f"{summary['reused']} up to date, {summary['errors']} error(s)"
    )
    table = Table(title=title)
    for col in ("unit", "model", "fit %", "error"):
        table.add_column(col, overflow="fold")
    for m in summary["models"]:
        if m["exit_code"] or len(summary["models"]) <= 20:
            fit = "-" if m["fit_percent"] is None else number(m["fit_percent"], ".1f")
            table.add_row(m["unit"], m["structure"] or "-", fit, m["error"] or "-")
    return table


def _diagnose_tables(summary, show_all: bool) -> list:
    from rich.table import Table

    stats = summary["statistics"]
    rate = number(100 * stats["false_alarm_rate"], ".3g")
    head = Table(title=f"fleet: {stats['units']} unit(s), {stats['records']} record(s)")
    head.add_column("quantity")
    head.add_column("value", justify="right")
    head.add_row("records with a fault", str(stats["faults"]))
    head.add_row("errors", str(stats["errors"]))
    head.add_row(f"false alarms expected by chance at {rate} %",
                 number(stats["expected_chance_alarms"], ".3g"))  # fmt: skip
    head.add_row("more than this by chance in 1 % of fleets", str(stats["chance_alarm_bound"]))
    if stats["correction"] != "none":
        head.add_row(f"fleet-wide faults ({stats['correction']})", str(stats["fleet_faults"]))
    tables = [head]
    ranked = Table(title="units ranked by the size of their change")
    for col in ("#", "unit", "since", "fault (95 % interval)", "detectors", "alarm at"):
        ranked.add_column(col, overflow="fold")
    for i, r in enumerate(summary["ranking"], 1):
        alarm = "-" if r["alarm_time"] is None else f"{number(r['alarm_time'], '.3f')} s"
        ranked.add_row(str(i), r["unit"], r["first_fault_record"], r["fault"] or r["fault_kind"],
                       r["detectors"].replace(",", ", "), alarm)  # fmt: skip
    if summary["ranking"]:
        tables.append(ranked)
    if summary["errors"]:
        errors = Table(title="units that could not be diagnosed")
        for col in ("unit", "record", "exit", "error"):
            errors.add_column(col, overflow="fold")
        for r in summary["errors"]:
            errors.add_row(r["unit"], r["record"], str(r["exit_code"]), r["error"])
        tables.append(errors)
    if show_all:
        every = Table(title="every record")
        for col in ("unit", "record", "verdict", "fault (95 % interval)", "p-value"):
            every.add_column(col, overflow="fold")
        for r in summary["rows"]:
            p = "-" if r["p_value"] is None else number(r["p_value"], ".3g")
            every.add_row(r["unit"], r["record"], r["verdict"], r["fault"] or "-", p)
        tables.append(every)
    return tables


def _simulate_table(summary):
    from rich.table import Table

    table = Table(title=f"fleet simulate: {summary['units']} unit(s) -> {summary['manifest']}")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    for key in ("units", "faults", "records"):
        table.add_row(key, str(summary[key]))
    table.add_row("truth", summary["truth"])
    return table
