"""``sysdiag shape``: a model and a command in, the shaped command dataset out."""

from __future__ import annotations

from pathlib import Path

import click

from sysdiag.cli.options import (
    Output,
    config_options,
    config_values,
    file_option,
    flag_overrides,
    out_option,
    output_options,
    plot_option,
)
from sysdiag.cli.views.format import number

#: The config key whose values name the command types ``--command`` takes besides a file.
COMMAND_TYPE_KEY = "shape.command.type"
#: Time rows of the table: (label, key of a shaper's summary, shown for the unshaped command).
TIME_ROWS = (
    ("move s", "move_time_s", True),
    ("added move s", "added_move_time_s", False),
    ("  theory s", "theory_added_move_time_s", False),
    ("settling s", "settling_time_s", True),
    ("added settling s", "added_settling_time_s", False),
)


class CommandOrFile(click.ParamType):
    """``--command``: a command type the schema allows, or a dataset file (checked once the
    config, which may give the default, is loaded)."""

    name = "command"

    def get_metavar(self, param, ctx) -> str:
        return "|".join([*config_values(COMMAND_TYPE_KEY), "FILE"])


@click.command("shape")
@click.argument("model", type=click.Path(dir_okay=False))
@click.option(
    "--command",
    "command",
    type=CommandOrFile(),
    help="Command to shape: a type (parameters from shape.command) or a dataset file "
    "(its first input channel). Default: shape.command.type.",
)
@config_options
@out_option(
    "Shaped command dataset (.csv or .h5): the primary shaper's command and the model's response."
)
@plot_option("PNGs of the commands, responses, response spectra and robustness curves")
@file_option(
    "--report",
    "report_path",
    help="Also write the full report (robustness curves included) as JSON.",
)
@click.option("--primary", help="Label of the shaper written to the dataset (shape.primary).")
@click.option(
    "--shapers",
    metavar="LIST",
    help="Comma list of shapers (shape.shapers): zv, zvd, zvdd, ei, notch (every mode), "
    "lowpass:CUTOFF_HZ, bandstop:LOW-HIGH_HZ; e.g. --shapers zvd,ei,lowpass:0.1.",
)
@output_options
def shape(
    model,
    command,
    config_path,
    overrides,
    out_path,
    plot_dir,
    report_path,
    primary,
    shapers,
    out: Output,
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
    $ sysdiag shape runs/trms/model.json -c configs/trms.yaml -o runs/trms/lowpass.csv \\
          --shapers lowpass:0.1
    Shape a recorded command (a dataset's first input), write the JSON report:
    $ sysdiag shape runs/trms/model.json --command runs/trms/valid_3211.h5 \\
          -o runs/trms/shaped_3211.csv --report runs/trms/shaping.json --json

    Exit codes: 2 for a shaper for a mode the model lacks, a frequency at or above Nyquist,
    or a bad command file.
    """
    from sysdiag.config.loader import load_config
    from sysdiag.errors import UsageError
    from sysdiag.pipeline.shape import run_shape

    flags = flag_overrides({"shape.primary": primary or None, "shape.shapers": _shapers(shapers)})
    cfg = load_config(config_path, [*overrides, *flags])
    command = command or cfg.shape.command.type
    types = config_values(COMMAND_TYPE_KEY)
    if command not in types and not Path(command).is_file():
        raise UsageError(
            f"--command: '{command}' is neither {', '.join(types)} nor an existing file"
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
    out.warn_all(result["warnings"])
    out.result(result["summary"], lambda: [summary_table(result["summary"])])


def _shapers(text: str | None) -> list[dict] | None:
    """``--shapers zvd,lowpass:0.1,bandstop:0.2-0.4`` as shape.shapers entries."""
    if text is None:
        return None
    from sysdiag.errors import UsageError

    specs = []
    for item in (part.strip() for part in text.split(",")):
        kind, _, arg = item.partition(":")
        try:
            if kind == "lowpass" and arg:
                specs.append({"type": kind, "cutoff_hz": float(arg)})
            elif kind == "bandstop" and arg:
                low, high = arg.split("-")
                specs.append({"type": kind, "band_hz": [float(low), float(high)]})
            elif not arg:
                specs.append({"type": kind})
            else:
                raise ValueError
        except ValueError as exc:
            raise UsageError(
                f"--shapers: '{item}' is not TYPE, lowpass:CUTOFF_HZ or bandstop:LOW-HIGH_HZ"
            ) from exc
    return specs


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
            f"dB @ {number(f['freq_hz'], '.3g')} Hz {src}",
            "0",
            *[number(s["attenuation_db"][i]["attenuation_db"], ".2f") for s in shapers],
        )
    for i, m in enumerate(summary["modes"]):
        table.add_row(
            f"residual % mode {m['index']}",
            "100",
            *[number(s["residual_pct"][i]["residual_pct"], ".3g") for s in shapers],
        )
        band = (
            100 * summary["shapers"][0]["robustness"][0]["band"]
            if shapers and shapers[0]["robustness"]
            else 20
        )
        table.add_row(
            f"  max, +/-{band:g} % freq.",
            "",
            *[number(_robust(s, m["index"]), ".3g") for s in shapers],
        )
    for label, key, of_unshaped in TIME_ROWS:
        unshaped = number(u[key], ".3g") if of_unshaped else ""
        table.add_row(label, unshaped, *[number(s.get(key), ".3g") for s in shapers])
    return table


def _robust(shaper: dict, mode: int):
    return next((r["max_in_band_pct"] for r in shaper["robustness"] if r["mode"] == mode), None)
