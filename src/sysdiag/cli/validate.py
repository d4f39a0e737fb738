"""``sysdiag validate``: a model and datasets in, the validation artifact out; exit 1 on failure."""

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

#: Column tags of the simulation figures, by ``validate.initial_state``.
INITIAL_STATE_SHORT = {"estimate": "(x0 fitted)", "zero": "(x0 = 0)", "discard": "(x0 = 0, cut)"}
BENCHMARK_SHORT = "(benchmark)"


@click.command("validate")
@click.argument("model_path", metavar="MODEL", type=click.Path(dir_okay=False))
@click.argument("data", nargs=-1, required=True, type=click.Path(dir_okay=False))
@config_options
@out_option("Validation artifact to write (.json).")
@file_option(
    "--estimation",
    "estimation_path",
    help="The estimation dataset (recognised among DATA by its content otherwise).",
)
@plot_option("PNGs of the residual correlations, outputs, PSDs, pole-zero map")
@click.option("--max-lag", type=int, help="Largest correlation lag M (validate.max_lag).")
@click.option("--horizon", type=int, help="k of the k-step prediction fit (validate.horizon).")
@click.option(
    "--min-fit",
    type=float,
    help="Least simulation fit in % on every validation dataset (validate.min_fit_percent, "
    "default -100; the fit must also reach the estimation fit less validate.fit_drop_max).",
)
@click.option(
    "--initial-state",
    type=schema_choice("validate.initial_state"),
    help="Initial state of simulation and prediction (validate.initial_state); the free-run "
    "RMS from a zero initial state with the transient discarded is reported beside it.",
)
@click.option(
    "--offsets",
    type=schema_choice("validate.offsets"),
    help="Levels of the datasets (validate.offsets): the model's own means (model, default), "
    "each dataset's own means removed (record), or none.",
)
@output_options
def validate(
    model_path,
    data,
    config_path,
    overrides,
    out_path,
    estimation_path,
    plot_dir,
    max_lag,
    horizon,
    min_fit,
    initial_state,
    offsets,
    out: Output,
):
    """Validate a model: residual tests, cross-validation fit, PSD, coherence, model checks.

    Whiteness (residual autocorrelation with its 95 % band and Ljung-Box) and independence
    (residual-input cross-correlation) decide the verdict by default (validate.require), and
    the model must simulate every validation dataset: a diverging simulation fails, and each
    output's simulation fit must reach max(min_fit_percent, estimation fit - fit_drop_max)
    (defaults -100 % and 20 points; the estimation fit is that of the estimation dataset when
    given, else the one the model recorded; both null: fit only reported). The artifact holds
    each test's statistic, threshold and pass/fail, per dataset too, the fit rule and the
    verdict. Exit 0 when the verdict passes, 1 when it fails (after writing the artifact).

    The simulation is judged against the model's own offsets (the estimation data's means,
    --offsets model). Its fit and RMS use --initial-state (default: estimated from the output);
    the RMS from a zero initial state after the model's transient (the benchmark protocol) is
    listed beside it, labelled.

    \b
    Twin rotor: ARMAX model, estimation record recognised among the data:
    $ sysdiag validate runs/trms/model.json runs/trms/estimation.h5 runs/trms/valid_3211.h5 \\
          runs/trms/valid_doublet.h5 -c configs/trms.yaml -o runs/trms/validation.json \\
          --plot runs/trms/validation
    A fit requirement and a 5-step prediction:
    $ sysdiag validate runs/nozzle/model.json runs/nozzle/valid.h5 --min-fit 80 --horizon 5 \\
          -o runs/nozzle/validation.json --json
    """
    from sysdiag.config.loader import load_config
    from sysdiag.errors import VerdictFailure
    from sysdiag.pipeline.validate import run_validate

    flags = flag_overrides(
        {
            "validate.max_lag": max_lag,
            "validate.horizon": horizon,
            "validate.min_fit_percent": min_fit,
            "validate.initial_state": initial_state,
            "validate.offsets": offsets,
        }
    )
    cfg = load_config(config_path, [*overrides, *flags])
    with out.progress("validate", None):
        result = run_validate(
            cfg,
            model_path,
            list(data),
            out_path,
            config_path=config_path,
            estimation_path=estimation_path,
            plot_dir=plot_dir,
        )
    report = result["report"]
    payload = {"path": result["path"], "plots": result["plots"], **result["payload"]}
    out.result(payload, lambda: _tables(report, result["path"]))
    if report.failed:
        raise VerdictFailure(
            f"validation failed: {', '.join(report.failed)} (see {result['path']})",
            hint="the tables list each test's statistic and threshold",
        )


def _tables(report, path: str):
    from rich.table import Table

    verdict = "[green]PASS[/]" if report.passed else "[red]FAIL[/]"
    tests = Table(title=f"{path}: validation {verdict}", title_justify="left")
    for col in ("test", "statistic", "threshold", "result", "required"):
        tests.add_column(col, justify="left" if col == "test" else "right")
    for name, t in report.tests.items():
        result = "[green]pass[/]" if t.passed else "[red]fail[/]"
        tests.add_row(
            name, number(t.statistic), number(t.threshold), result, "yes" if t.required else ""
        )
    k = report.tests["fit"].details.get("horizon", 1)
    first = report.datasets[0].fit if report.datasets else {}
    short = INITIAL_STATE_SHORT.get(first.get("initial_state"), "")
    fits = Table(
        title="fit per dataset",
        title_justify="left",
        caption=f"{short}: {first.get('simulation_label', '')}; "
        f"{BENCHMARK_SHORT}: zero initial state, the model's transient discarded",
    )
    cols = ("dataset", "role", f"sim fit % {short}", f"{k}-step fit %", f"RMS sim {short}",
            f"RMS sim {BENCHMARK_SHORT}")  # fmt: skip
    for col in cols:
        fits.add_column(col, justify="left" if col in ("dataset", "role") else "right")
    resid = Table(
        title="residuals per dataset",
        title_justify="left",
        caption="* used by the residual tests (pooled)",
    )
    for col in ("dataset", "ACF lag 1", "Ljung-Box p", "white", "CCF p", "indep"):
        resid.add_column(col, justify="left" if col == "dataset" else "right")
    for r in report.datasets:
        units = [u for u in r.fit["output_units"] if u]
        fits.add_row(
            r.name,
            r.role,
            number(r.fit["simulation_percent"], ".1f"),
            number(r.fit["prediction_percent"], ".1f"),
            number(r.fit["rms_simulation"], ".3g") + (f" {units[0]}" if len(units) == 1 else ""),
            number(r.fit["benchmark"]["rms_simulation"], ".3g")
            + (f" {units[0]}" if len(units) == 1 else ""),
        )
        white = list(r.whiteness.values())
        indep = list(r.independence.values())
        resid.add_row(
            r.name + (" *" if r.in_residual_tests else ""),
            number([w["lag1"] for w in white], ".3f"),
            number([w["p_value"] for w in white], ".3g"),
            _passes([w["passed"] for w in white]),
            number([d["p_value"] for d in indep], ".3g"),
            _passes([d["passed"] for d in indep]),
        )
    samp = report.sampling
    sampling = Table(title="sampling rate", title_justify="left")
    for col in ("diagnosis", "fs Hz", "bandwidth Hz", "fs/bandwidth", "recommended fs Hz"):
        sampling.add_column(col, justify="right")
    sampling.add_row(
        str(samp.get("diagnosis", "-")).replace("_", " "),
        *(number(samp.get(key)) for key in ("fs_hz", "bandwidth_hz", "ratio", "recommended_fs_hz")),
    )
    tables = [tests, fits, resid, sampling]
    if report.notes:
        notes = Table(title="notes", title_justify="left", show_header=False)
        notes.add_column("note", justify="left")
        for note in report.notes:
            notes.add_row(note)
        tables.append(notes)
    return tables


def _passes(flags: list[bool]) -> str:
    if not flags:
        return "-"
    return "[green]pass[/]" if all(flags) else "[red]fail[/]"
