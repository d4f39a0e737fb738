"""``sysdiag shape``: a model and a command in, the shaped command dataset out."""

from __future__ import annotations

import math
from pathlib import Path

import click

from sysdiag.cli.options import Output, config_options, out_option, output_options

COMMAND_TYPES = ("doublet", "3211", "step")


@click.command("shape")
@click.argument("model", type=click.Path(dir_okay=False))
@click.option(
    "--command",
    "command",
    metavar="doublet|3211|step|FILE",
    help="Command to shape: a type (parameters from shape.command) or a dataset file "
    "(its first input channel). Default: shape.command.type.",
)
@config_options
@out_option(
    "Shaped command dataset (.csv or .h5): the primary shaper's command and the model's response."
)
@click.option(
    "--plot", "plot_dir", type=click.Path(file_okay=False), help="Folder for the plots (PNG)."
)
@click.option(
    "--report",
    "report_path",
    type=click.Path(dir_okay=False),
    help="Also write the full report (robustness curves included) as JSON.",
)
@click.option("--primary", help="Label of the shaper written to the dataset (shape.primary).")
@output_options
def shape(
    model, command, config_path, overrides, out_path, plot_dir, report_path, primary, out: Output
):
    """Shape a command so that it does not excite the model's modes.

    Designs the shape.shapers from the model's modes (Butterworth low-pass and band-stop of
    any order, notch, and the ZV, ZVD, ZVDD and EI impulse shapers of Singer and Seering for
    one or several modes; default: ZV, ZVD, ZVDD and EI for every mode), simulates each shaped
    command through the model beside the unshaped one and reports, per shaper: the
    attenuation of the response spectrum at each mode (and at the next peaks of the response
    spectrum, up to shape.report_modes frequencies), the residual vibration after the move in
    percent of the unshaped command's, the move time, the added move time and the settling
    time, and the robustness curve (residual against a +/- 50 % error of the modal frequency;
    the table shows its largest value over +/- shape.robustness.band).

    \b
    The twin rotor's doublet shaped by ZV, ZVD, ZVDD and EI, then by the paper's low-pass:
    $ sysdiag shape runs/trms/model.json --command doublet -c configs/trms.yaml \\
          -o runs/trms/shaped.csv --plot runs/trms/plots
    $ sysdiag shape runs/trms/model.json -c configs/trms.yaml -o lowpass.csv \\
          --set 'shape.shapers=[{type: lowpass, order: 3, cutoff_hz: 0.1}]'
    Shape a recorded command, write the JSON report:
    $ sysdiag shape model.json --command manoeuvre.csv -o shaped.csv --report shaping.json --json

    Exit codes: 2 for a shaper for a mode the model lacks, a frequency at or above Nyquist,
    or a bad command file.
    """
    from sysdiag.config.loader import load_config
    from sysdiag.errors import UsageError
    from sysdiag.pipeline.shape import run_shape

    flags = [f"shape.primary={primary}"] if primary else []
    cfg = load_config(config_path, [*overrides, *flags])
    command = command or cfg.shape.command.type
    if command not in COMMAND_TYPES and not Path(command).is_file():
        raise UsageError(
            f"--command: '{command}' is neither {', '.join(COMMAND_TYPES)} nor an existing file"
        )
    result = run_shape(
        cfg,
        model,
        command,
        out_path,
        config_path=config_path,
        plot_dir=plot_dir,
        report_path=report_path,
    )
    for warning in result["warnings"]:
        out.warn(warning)
    if out.json:
        out.result_json(result["summary"])
        return
    out.table(summary_table(result["summary"]))


def _num(x, spec: str = ".3g") -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return format(float(x), spec)


def summary_table(summary: dict):
    """The rich table of a ``shape`` summary: one column per shaper (the unshaped command
    first), one row per metric: attenuation (dB) at each report frequency, residual vibration
    (percent of unshaped) per mode and its largest value over the robustness band, move time,
    added move time with its theory, settling time and added settling time."""
    from rich.table import Table

    u, shapers = summary["unshaped"], summary["shapers"]
    title = (
        f"{summary['model']}: {summary['command'].get('type', 'file')} command, ts "
        f"{summary['ts']:g} s -> {summary['files']['dataset']} (primary "
        f"{summary['primary']})"
    )
    table = Table(title=title, title_justify="left")
    table.add_column("")
    table.add_column("unshaped", justify="right")
    for s in shapers:
        table.add_column(s["label"], justify="right")
    for i, f in enumerate(summary["frequencies"]):
        src = f["source"].replace("response ", "")
        table.add_row(
            f"dB @ {f['freq_hz']:.3g} Hz {src}",
            "0",
            *[_num(s["attenuation_db"][i]["attenuation_db"], ".2f") for s in shapers],
        )
    for i, m in enumerate(summary["modes"]):
        table.add_row(
            f"residual % mode {m['index']}",
            "100",
            *[_num(s["residual_pct"][i]["residual_pct"], ".3g") for s in shapers],
        )
        band = (
            100 * summary["shapers"][0]["robustness"][0]["band"]
            if shapers and shapers[0]["robustness"]
            else 20
        )
        table.add_row(
            f"  max, +/-{band:g} % freq.",
            "",
            *[_num(_robust(s, m["index"]), ".3g") for s in shapers],
        )
    table.add_row("move s", _num(u["move_time_s"]), *[_num(s["move_time_s"]) for s in shapers])
    table.add_row("added move s", "", *[_num(s["added_move_time_s"]) for s in shapers])
    table.add_row("  theory s", "", *[_num(s.get("theory_added_move_time_s")) for s in shapers])
    table.add_row(
        "settling s", _num(u["settling_time_s"]), *[_num(s["settling_time_s"]) for s in shapers]
    )
    table.add_row("added settling s", "", *[_num(s["added_settling_time_s"]) for s in shapers])
    return table


def _robust(shaper: dict, mode: int):
    return next((r["max_in_band_pct"] for r in shaper["robustness"] if r["mode"] == mode), None)
