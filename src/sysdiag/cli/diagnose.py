"""``sysdiag diagnose``: a healthy baseline and today's datasets in, a diagnosis out."""

from __future__ import annotations

import click

from sysdiag.cli.options import (
    Output,
    config_options,
    file_option,
    flag_overrides,
    out_option,
    output_options,
    plot_option,
    schema_choice,
)
from sysdiag.cli.views.format import number


@click.command("diagnose")
@click.argument("data", nargs=-1, required=True, type=click.Path(dir_okay=False))
@file_option(
    "--baseline",
    "baseline_path",
    required=True,
    help="Healthy baseline model artifact (.json, or the .mat of identify --export).",
)
@config_options
@out_option("Diagnosis artifact (.json); with --calibrate the calibrated model (.json).")
@plot_option("residuals, CUSUM/GLR, online trajectory (one set a dataset)")
@click.option(
    "--calibrate",
    is_flag=True,
    help="The datasets are healthy records: write a calibrated copy of the baseline.",
)
@click.option("--online", is_flag=True, help="Also run the online (recursive) detector.")
@click.option(
    "--false-alarm-rate",
    type=float,
    help="Overall false-alarm rate of each dataset's verdict (diagnose.false_alarm_rate).",
)
@click.option(
    "--offsets",
    type=schema_choice("diagnose.offsets"),
    help="Levels of the datasets (diagnose.offsets): against the baseline's own means (model, "
    "default: a sensor bias shows), each dataset's own means removed (record), or none.",
)
@output_options
def diagnose(
    data,
    baseline_path,
    config_path,
    overrides,
    out_path,
    plot_dir,
    calibrate,
    online,
    false_alarm_rate,
    offsets,
    out: Output,
):
    """Detect, isolate and size faults against a healthy baseline, at a known false-alarm rate.

    Each dataset is compared with the baseline by residual tests (mean and drift, whiteness,
    variance), change detection inside the record (CUSUM, GLR, with the alarm time), the
    parameter-change test (the baseline's structure identified again, compared in the model
    and in the physical parameters m, k, c against both covariances) and, with --online, a
    recursive estimate with change detection on its trajectory. The false-alarm rate is split
    over the detectors. A fault is named and sized ("stiffness -1.0 % (95 %: -1.1 to -0.9 %)").
    Exit 0 when every dataset is healthy, 1 when any has a fault.

    \b
    $ sysdiag diagnose --baseline runs/nozzle/model.json runs/nozzle/today.h5 \\
          -c configs/nozzle.yaml -o runs/nozzle/diagnosis.json --plot runs/nozzle/diag
    Calibrate the thresholds on healthy records first (writes a calibrated baseline):
    $ sysdiag acquire -c configs/nozzle.yaml -e validation --seed 21 -o runs/nozzle/healthy_21.h5
    $ sysdiag acquire -c configs/nozzle.yaml -e validation --seed 22 -o runs/nozzle/healthy_22.h5
    $ sysdiag diagnose --calibrate runs/nozzle/valid.h5 runs/nozzle/healthy_21.h5 \\
          runs/nozzle/healthy_22.h5 --baseline runs/nozzle/model.json \\
          -o runs/nozzle/model_calibrated.json
    Watch a 30 s record, stiffness 2 % low from t = 10 s, with the recursive estimator:
    $ sysdiag acquire -c configs/nozzle.yaml -e stiffness_fault_online -o runs/nozzle/online.h5
    $ sysdiag diagnose --online --baseline runs/nozzle/model.json runs/nozzle/online.h5 \\
          -c configs/nozzle.yaml -o runs/nozzle/diagnosis_online.json
    """
    from sysdiag.config.loader import load_config
    from sysdiag.errors import VerdictFailure
    from sysdiag.pipeline.diagnose import run_diagnose

    flags = flag_overrides(
        {
            "diagnose.online.enabled": online,
            "diagnose.false_alarm_rate": false_alarm_rate,
            "diagnose.offsets": offsets,
        }
    )
    cfg = load_config(config_path, [*overrides, *flags])
    with out.progress("diagnose", len(data)) as bar:
        result = run_diagnose(
            cfg,
            baseline_path,
            list(data),
            out_path,
            config_path=config_path,
            plot_dir=plot_dir,
            calibrate=calibrate,
            progress=bar.update,
        )
    for warning in result["warnings"]:
        if "advisory" in warning:
            out.log(f"note: {warning}", level=1)
        else:
            out.warn(warning)
    if calibrate:
        out.result(result["summary"], lambda: [_calibration_table(result["calibration"], out_path)])
        return
    diag = result["diagnosis"]
    out.result(result["summary"], lambda: [_diagnosis_table(diag)])
    if diag.verdict == "fault":
        bad = [d for d in diag.datasets if d.verdict == "fault"]
        first = bad[0].faults[0].label() if bad[0].faults else "fault"
        raise VerdictFailure(
            f"diagnosis: fault in {len(bad)} of {len(diag.datasets)} dataset(s); "
            f"{bad[0].source}: {first}"
        )


def _diagnosis_table(diag):
    from pathlib import Path

    from rich.table import Table

    table = Table(title=f"diagnosis: {diag.verdict}")
    table.add_column("dataset", overflow="fold")
    table.add_column("verdict", no_wrap=True)
    table.add_column("fault (95 % interval)", no_wrap=True)  # a fault and its interval read as one
    table.add_column("detectors")
    table.add_column("alarm at", no_wrap=True)
    for d in diag.datasets:
        faults = "\n".join(f.label() for f in d.faults) or "-"
        alarm = d.alarm_time
        table.add_row(
            Path(d.source).name,
            d.verdict,
            faults,
            ", ".join(d.alarms()) or "-",
            "-" if alarm is None else f"{number(alarm, '.3f')} s",
        )
    return table


def _calibration_table(block, out_path):
    from rich.table import Table

    table = Table(title=f"calibration on {block['n_records']} healthy records -> {out_path}")
    for col in ("detector", "mean statistic", "null mean", "threshold factor"):
        table.add_column(col)
    for name, d in block["detectors"].items():
        table.add_row(
            name, number(d["mean_statistic"]), number(d["null_mean"]), number(d["inflation"], ".3g")
        )
    var = block.get("variance")
    if var:
        spread = number(list(var["log_ratio_std"]), ".3g")
        table.add_row("variance", "log-ratio spread", spread, "calibrated")
    return table
