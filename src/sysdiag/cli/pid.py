"""``sysdiag pid``: a model (or the configured plant) in, a tuned and verified PID out."""

from __future__ import annotations

import click

from sysdiag.cli.options import (
    Output,
    config_options,
    flag_overrides,
    out_option,
    output_options,
    plot_option,
    schema_choice,
)
from sysdiag.cli.views.format import number


@click.command("pid")
@click.argument("model", required=False, type=click.Path(dir_okay=False))
@config_options
@out_option("PID result (.json): gains, margins, step and disturbance metrics, comparison.")
@plot_option("PNGs of the setpoint and disturbance steps, sensitivity, shaped setpoint")
@click.option("--method", type=schema_choice("pid.method"), help="Tuning method (pid.method).")
@click.option("--compare", help="Comma list of methods for the comparison table (pid.compare).")
@click.option("--ms-max", type=float, help="Largest maximum sensitivity (pid.ms_max).")
@click.option("--ts", type=float, help="Controller sample time for a continuous plant (pid.ts).")
@output_options
def pid(
    model, config_path, overrides, out_path, plot_dir, method, compare, ms_max, ts, out: Output
):
    """Tune a PID loop on a model, or on the plant pid.plant describes, and verify it.

    Tuning: SIMC or IMC from a fitted low-order model, Ziegler-Nichols from the ultimate
    gain, or an optimisation: minimum IAE subject to Ms <= pid.ms_max (1.6), a phase margin
    of at least pid.min_phase_margin and an overshoot of at most pid.max_overshoot. The PID
    has a filtered derivative, setpoint weights, output and rate limits and anti-windup.

    Every tuning is verified by closed-loop simulation (with and without the actuator
    limits) and by python-control: gain and phase margins, Ms, the setpoint step (rise time,
    overshoot, settling time, peak actuator effort, time the actuator spent limited) and the
    load-disturbance step; the table compares the methods on the same plant. With
    pid.shaped_setpoint the shape.shapers, designed for the closed loop's modes, shape the
    setpoint.

    \b
    The nozzle on its gimbal, tuned by the optimiser against SIMC and Ziegler-Nichols:
    $ sysdiag pid -c configs/nozzle-gimbal.yaml -o runs/nozzle/pid.json --plot runs/nozzle
    An identified model, SIMC only:
    $ sysdiag pid runs/trms/model.json --method simc --compare '' -o runs/trms/pid.json --json

    Exit codes: 2 for an unstable plant given to a rule that needs a stable one (SIMC,
    IMC, Ziegler-Nichols) or a bad config; 3 when no stabilising PID meets the limits.
    """
    from sysdiag.config.loader import load_config
    from sysdiag.pipeline.pid import run_pid

    compared = None if compare is None else [c.strip() for c in compare.split(",") if c.strip()]
    flags = flag_overrides(
        {"pid.method": method, "pid.compare": compared, "pid.ms_max": ms_max, "pid.ts": ts}
    )
    cfg = load_config(config_path, [*overrides, *flags])
    with out.progress("pid", None):
        result = run_pid(cfg, model, out_path, config_path=config_path, plot_dir=plot_dir)
    out.warn_all(result["warnings"])
    out.result(result["summary"], lambda: [comparison_table(result["summary"])])


#: Rows of the comparison table: (label, key of the comparison row, format).
TABLE_ROWS = (
    ("kp", "kp", ".4g"),
    ("ki", "ki", ".4g"),
    ("kd", "kd", ".4g"),
    ("b", "b", ".3g"),
    ("Ms", "ms", ".4g"),
    ("GM dB", "gm_db", ".3g"),
    ("PM deg", "pm_deg", ".3g"),
    ("rise s", "linear_rise_time", ".3g"),
    ("overshoot %", "linear_overshoot_pct", ".3g"),
    ("settling s", "linear_settling_time", ".3g"),
    ("limited: rise s", "limited_rise_time", ".3g"),
    ("limited: overshoot %", "limited_overshoot_pct", ".3g"),
    ("limited: settling s", "limited_settling_time", ".3g"),
    ("peak actuator", "peak_effort", ".3g"),
    ("time limited s", "time_limited_s", ".3g"),
    ("disturbance peak", "disturbance_peak", ".3g"),
    ("recovery s", "recovery_time", ".3g"),
)


def comparison_table(summary: dict):
    """The rich comparison table: one column per tuning method, one row per metric ("limited":
    the run with the actuator limits; the others are linear)."""
    from rich.table import Table

    p = summary["plant"]
    title = (
        f"PID on the {p['source']} plant ({p['kind']}, ts {p['ts']:g} s), chosen: "
        f"{summary['method']} -> {summary['files']['pid']}"
    )
    table = Table(title=title, title_justify="left")
    rows = summary["comparison"]
    table.add_column("")
    for r in rows:
        table.add_column(r["method"] + ("" if r["stable"] else " (unstable)"), justify="right")
    for label, key, spec in TABLE_ROWS:
        table.add_row(label, *[number(r[key], spec) for r in rows])
    return table
