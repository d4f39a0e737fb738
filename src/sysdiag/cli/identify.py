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


def _candidates(value: str | None) -> list[str] | None:
    """``"oe,arx"`` -> ``["oe", "arx"]`` (the schema checks the names)."""
    if value is None:
        return None
    return [p.strip().lower() for p in value.split(",") if p.strip()]


def _range(flag: str, value: str | None) -> list[int] | None:
    """``"1:6"`` -> [1, 6], the inclusive range of an order search; None for anything else."""
    if value is None or ":" not in value:
        return None
    low, _, high = value.partition(":")
    try:
        bounds = [int(low), int(high)]
    except ValueError as exc:
        from sysdiag.errors import UsageError

        raise UsageError(f"--{flag}: '{value}' is not a range LOW:HIGH of integers") from exc
    return bounds


def _orders(flag: str, value: str | None):
    """``"2"`` -> 2, ``"2,3"`` -> [2, 3] (one entry per input); a range ``"1:6"`` is not an
    order but a search (:func:`_range`), so None here."""
    if value is None or ":" in value:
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
@click.option(
    "--structure",
    type=schema_choice("identify.structure"),
    help="Model structure (default auto: chosen on held-out data, unless orders are given).",
)
@click.option(
    "--candidates",
    help="Automatic mode: the families tried, a comma list of arx, oe, armax, bj, moesp "
    "(identify.auto.candidates; default all).",
)
@click.option("--na", help="Order of A, or a range LOW:HIGH to search (implies --grid).")
@click.option("--nb", help="Order of B (one integer, a comma list per input, or LOW:HIGH).")
@click.option("--nc", help="Order of C (or LOW:HIGH).")
@click.option("--nd", help="Order of D (or LOW:HIGH).")
@click.option("--nf", help="Order of F (integer, comma list per input, or LOW:HIGH).")
@click.option("--nk", help="Input delay in samples (integer, comma list per input, or LOW:HIGH).")
@click.option("--order", type=int, help="State dimension of a subspace model.")
@click.option(
    "--np",
    "n_poles",
    type=int,
    help="Continuous transfer function (--structure tf): number of poles (identify.np).",
)
@click.option(
    "--nz",
    "n_zeros",
    type=int,
    help="Continuous transfer function: number of zeros (identify.nz, default 0).",
)
@click.option(
    "--delay",
    "tf_delay",
    is_flag=True,
    help="Continuous transfer function: estimate "
    "the input delay in seconds (identify.delay; zero-order hold).",
)
@click.option(
    "--hold",
    type=click.Choice(["zoh", "foh"]),
    help="Continuous models: the input "
    "between samples, held (zoh) or interpolated (foh) (identify.hold).",
)
@click.option(
    "--fmin",
    "frf_fmin",
    type=float,
    help="Fitting an FRF: lowest frequency used, Hz (identify.frf.fmin).",
)
@click.option(
    "--fmax",
    "frf_fmax",
    type=float,
    help="Fitting an FRF: highest frequency used, Hz (identify.frf.fmax).",
)
@click.option(
    "--weighting",
    "frf_weighting",
    type=click.Choice(["auto", "variance", "uniform", "relative"]),
    help="Fitting an FRF: weights of the nonlinear step (identify.frf.weighting; "
    "auto: the FRF's variance when known).",
)
@click.option(
    "--forgetting",
    type=float,
    help="Forgetting factor of recursive estimation, 0 < lambda <= 1 (identify.forgetting).",
)
@click.option(
    "--stabilize",
    is_flag=True,
    help="Subspace model: reflect poles outside the unit circle to 1/conj(p) and refit B, D "
    "(identify.stabilize); the model's warnings say so.",
)
@click.option(
    "--grid",
    is_flag=True,
    help="Search the orders of identify.grid (ARX, IV, OE, ARMAX, BJ; alone: ARX).",
)
@click.option(
    "--estimate-delay",
    "estimate_delays",
    is_flag=True,
    help="Estimate each input's delay from the impulse response and use it as nk.",
)
@file_option(
    "--export",
    "export_path",
    help="Also export the model for MATLAB (.mat: num/den per pair, A,B,C,D,K, noise model, "
    "channel names; bode, validate and diagnose read it back).",
)
@file_option(
    "--trajectory",
    "trajectory_path",
    help="Recursive estimation: write the parameter trajectory dataset (.h5/.csv).",
)
@click.option(
    "--threads",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="BLAS threads of the estimation, every structure (PEM included); recorded in the "
    "model as info.blas_threads. The estimate does not change beyond rounding; on small "
    "models more threads are rarely faster.",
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
    candidates,
    na,
    nb,
    nc,
    nd,
    nf,
    nk,
    order,
    n_poles,
    n_zeros,
    tf_delay,
    hold,
    frf_fmin,
    frf_fmax,
    frf_weighting,
    forgetting,
    stabilize,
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

    With neither a structure nor orders (identify.structure: auto, the default) the model is
    chosen: ARX over an order grid, MOESP, and OE, ARMAX, BJ by PEM are fitted to all the
    data and scored by their free-run NRMSE times the BIC factor exp(d ln(N) / (2 N)) (N
    samples, d parameters); the one with the fewest parameters within 5 % of the best
    (identify.auto.tolerance) is kept (identify.auto.scheme=holdout: fitted to the first 70 %
    of the record, identify.auto.holdout, scored on the rest, the winner refitted). The
    candidates table and the reason are printed and stored in the model (info.auto);
    identify.auto.budget_s (30 s) bounds the search. Orders given without a structure still
    mean ARX. --grid searches the orders of the named structure (ARX, IV, OE, ARMAX, BJ;
    alone: ARX).

    \b
    A model chosen automatically, and the same among OE and ARX only:
    $ sysdiag identify runs/nozzle/data.h5 -o runs/nozzle/model_auto.json
    $ sysdiag identify runs/nozzle/data.h5 --candidates oe,arx -o runs/nozzle/model_oe.json
    OE orders searched by BIC:
    $ sysdiag identify runs/nozzle/data.h5 --grid --structure oe --nk 0 -o runs/nozzle/oe.json
    Output-error model of the nozzle (its config's OE nb=3 nf=2 nk=0: the accelerometer sees
    the force at once), exported for MATLAB too:
    $ sysdiag identify runs/nozzle/data.h5 -c configs/nozzle.yaml -o runs/nozzle/model.json \\
          --export runs/nozzle/model.mat
    The same orders as flags, without a config:
    $ sysdiag identify runs/nozzle/data.h5 --structure oe --nb 3 --nf 2 --nk 0 \\
          -o runs/nozzle/model_flags.json
    ARMAX of the twin rotor from its PRBS record:
    $ sysdiag identify runs/trms/estimation.h5 --structure armax --na 4 --nb 4 --nc 1 --nk 1 \\
          -o runs/trms/model.json
    Subspace model of order 4 of the DaISy dryer, and an ARX order search on the rig:
    $ sysdiag identify dryer.h5 --structure n4sid --order 4 -o dryer_ss.json
    $ sysdiag identify rig/disp.h5 --structure arx --na 1:6 --nb 1:6 -o rig/best.json
    Recursive least squares that forgets with a 2 s memory (lambda = 1 - ts / 2 s):
    $ sysdiag identify runs/nozzle/today.h5 --structure rls --na 2 --nb 3 --nk 0 \\
          --forgetting 0.999 -o runs/nozzle/model_rls.json --trajectory runs/nozzle/trajectory.h5
    """
    from sysdiag.config.loader import load_config
    from sysdiag.pipeline.identify import run_identify

    orders = {"na": na, "nb": nb, "nc": nc, "nd": nd, "nf": nf, "nk": nk}
    ranges = {key: _range(key, value) for key, value in orders.items()}
    grid = grid or any(r is not None for r in ranges.values())
    flags = flag_overrides(
        {
            "identify.structure": structure,
            "identify.auto.candidates": _candidates(candidates),
            **{f"identify.{key}": _orders(key, value) for key, value in orders.items()},
            **{f"identify.grid.{key}": bounds for key, bounds in ranges.items()},
            "identify.order": order,
            "identify.np": n_poles,
            "identify.nz": n_zeros,
            "identify.delay": tf_delay,
            "identify.hold": hold,
            "identify.frf.fmin": frf_fmin,
            "identify.frf.fmax": frf_fmax,
            "identify.frf.weighting": frf_weighting,
            "identify.forgetting": forgetting,
            "identify.stabilize": stabilize,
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
