"""``sysdiag report``: a run folder (or artifact files) in, one self-contained HTML page out."""

from __future__ import annotations

import click

from sysdiag.cli.options import Output, out_option, output_options


@click.command("report")
@click.argument("paths", nargs=-1, metavar="[RUN_DIR] [FILE]...", type=click.Path())
@out_option("The page to write (.html).")
@click.option(
    "--artifacts",
    "artifacts_only",
    is_flag=True,
    help="The paths are artifact files, not a run folder: --artifacts A B C ...",
)
@output_options
def report(paths, out_path, artifacts_only, out: Output):
    """Write one self-contained HTML page of a run: verdicts, experiment, model, Bode plot,
    parameters, validation, diagnosis, shaping and PID, the envelope folded away.

    Every artifact under RUN_DIR (searched recursively) is read, with any FILE named after it:
    datasets, models, FRFs, params, validation, diagnosis, shaping and PID results; PNGs the
    commands wrote with --plot are inlined where the artifacts hold no line to draw. The page
    needs no network: CSS, script and images are inside it; the plots zoom (drag a box,
    double-click to reset) and the magnitude switches between dB and linear. Exit 0 once the
    page is written, also when a verdict in it failed (the banner shows each verdict with the
    exit code of its command).

    \b
    The nozzle run, and two artifacts alone:
    $ sysdiag report sample_runs/nozzle/runs -o sample_runs/nozzle/runs/report.html
    $ sysdiag report -o review.html --artifacts runs/model.json runs/validation.json
    """
    import os

    from sysdiag.errors import UsageError
    from sysdiag.pipeline.report import run_report

    folders = [p for p in paths if os.path.isdir(p)]
    files = [p for p in paths if not os.path.isdir(p)]
    if artifacts_only and folders:
        raise UsageError(f"{folders[0]}: is a folder; --artifacts takes artifact files")
    if len(folders) > 1:
        raise UsageError(f"{folders[1]}: one run folder per report ({folders[0]} is the first)")
    if not paths:
        raise UsageError("name a run folder or --artifacts FILE ...")
    run_dir = folders[0] if folders else None
    result = run_report(run_dir, out_path, files)
    out.warn_all(result["notes"])
    out.result(result, lambda: _tables(result))


def _tables(result: dict):
    from rich.table import Table

    table = Table(title=f"{result['path']}: {result['bytes']:,} bytes", title_justify="left")
    table.add_column("verdict")
    table.add_column("artifact")
    table.add_column("exit", justify="right")
    for v in result["verdicts"]:
        colour = "green" if v["ok"] else "red"
        table.add_row(f"[{colour}]{v['text']}[/]", v["path"], str(v["exit_code"]))
    yield table
