"""``sysdiag identify``: datasets in, a model artifact out."""

from __future__ import annotations

import click

from sysdiag.cli.options import (
    Output,
    config_options,
    file_option,
    flag_overrides,
    out_option,
    output_options,
    schema_choice,
)


def _orders(flag: str, value: str | None):
    """``"2"`` -> 2, ``"2,3"`` -> [2, 3] (one entry per input)."""
    if value is None:
        return None
    parts = [p.strip() for p in value.split(",")]
    try:
        nums = [int(p) for p in parts]
    except ValueError as exc:
        from sysdiag.errors import UsageError

        raise UsageError(
            f"--{flag}: '{value}' is not an integer or a comma list of integers (one per input)"
        ) from exc
    return nums[0] if len(nums) == 1 else nums


@click.command("identify")
@click.argument("data", nargs=-1, required=True, type=click.Path(dir_okay=False))
@config_options
@out_option("Model artifact to write (.json).")
@click.option("--structure", type=schema_choice("identify.structure"), help="Model structure.")
@click.option("--na", help="Order of A.")
@click.option("--nb", help="Order of B (one integer, or a comma list per input).")
@click.option("--nc", help="Order of C.")
@click.option("--nd", help="Order of D.")
@click.option("--nf", help="Order of F (integer or comma list per input).")
@click.option("--nk", help="Input delay in samples (integer or comma list per input).")
@click.option("--order", type=int, help="State dimension of a subspace model.")
@click.option("--grid", is_flag=True, help="Search the orders of identify.grid (ARX).")
@click.option(
    "--estimate-delay",
    "estimate_delays",
    is_flag=True,
    help="Estimate each input's delay from the impulse response and use it as nk.",
)
@file_option(
    "--export",
    "export_path",
    help="Also export the model for MATLAB (.mat: num/den and A,B,C,D).",
)
@file_option(
    "--trajectory",
    "trajectory_path",
    help="Recursive estimation: write the parameter trajectory dataset (.h5/.csv).",
)
@click.option(
    "--threads", type=int, default=1, show_default=True, help="BLAS threads for the linear algebra."
)
@click.option(
    "--allow-unconverged",
    is_flag=True,
    help="Keep a PEM estimate that stopped without converging (exit 0 with a warning; "
    "the model says converged: false). Default: exit 3.",
)
@output_options
def identify(
    data,
    config_path,
    overrides,
    out_path,
    structure,
    na,
    nb,
    nc,
    nd,
    nf,
    nk,
    order,
    grid,
    estimate_delays,
    export_path,
    trajectory_path,
    threads,
    allow_unconverged,
    out: Output,
):
    """Identify a model from one or more datasets (several = one multi-experiment estimate).

    The structure and orders come from the config's identify section, --set, or the flags.
    The model artifact holds the structure, orders, delays, coefficients, Ts, noise variance,
    parameter covariance, loss, AIC/FPE, the poles and zeros of every channel pair, and
    whether the estimator converged (converged, iterations).

    A prediction-error (armax, oe, bj, poly) search that stops without converging
    (identify.max_iter reached, or stalled) is exit 3 and writes nothing, unless
    --allow-unconverged (identify.allow_unconverged) keeps it with a warning.

    \b
    Output-error model of the nozzle, exported for MATLAB too:
    $ sysdiag identify runs/nozzle/data.h5 -c configs/nozzle.yaml --structure oe --nb 2 --nf 2 \\
          --nk 1 -o runs/nozzle/model.json --export runs/nozzle/model.mat
    ARMAX of the twin rotor from its PRBS record:
    $ sysdiag identify runs/trms/estimation.h5 --structure armax --na 4 --nb 4 --nc 1 --nk 1 \\
          -o runs/trms/model.json
    Subspace model of order 4, and an ARX order search:
    $ sysdiag identify dryer.h5 --structure n4sid --order 4 -o dryer_ss.json
    $ sysdiag identify data.h5 --grid --set identify.grid.na=[1,6] --set identify.grid.nb=[1,6] \\
          -o best.json
    """
    from sysdiag.config.loader import load_config
    from sysdiag.pipeline.identify import run_identify

    orders = {"na": na, "nb": nb, "nc": nc, "nd": nd, "nf": nf, "nk": nk}
    flags = flag_overrides(
        {
            "identify.structure": structure,
            **{f"identify.{key}": _orders(key, value) for key, value in orders.items()},
            "identify.order": order,
            "identify.allow_unconverged": allow_unconverged,
        }
    )
    cfg = load_config(config_path, [*overrides, *flags])
    with out.progress("identify", None) as bar:
        result = run_identify(
            cfg,
            list(data),
            out_path,
            config_path=config_path,
            export_path=export_path,
            trajectory_path=trajectory_path,
            threads=threads,
            grid=grid,
            estimate_delays=estimate_delays,
            progress=bar.update,
        )
    out.warn_all(result["warnings"])
    out.result(result["summary"], lambda: _tables(result))


def _tables(result: dict) -> list:
    from sysdiag.cli.views.identify import model_tables  # rich, only for a person

    return model_tables(result)
