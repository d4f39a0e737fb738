"""``sysdiag extract-params``: a model, frf or dataset in, a params artifact out."""

from __future__ import annotations

import math

import click

from sysdiag.cli.options import (
    Output,
    config_options,
    flag_overrides,
    out_option,
    output_options,
    plot_option,
    renamed,
    schema_choice,
)
from sysdiag.cli.views.format import number
from sysdiag.params.truth import as_complex, match_mode, nearest, percent_error, truth_channel

#: Rows of the SDOF table, in order.
SDOF_ROWS = ("m", "k", "c", "fn_hz", "zeta")


@click.command("extract-params")
@click.argument("source", metavar="MODEL|FRF|DATA", type=click.Path(dir_okay=False))
@config_options
@out_option("Params artifact to write (.json).")
@click.option("--template", type=schema_choice("extract_params.template"), help="What to extract.")
@click.option(
    "--quantity",
    type=schema_choice("extract_params.quantity"),
    help="What the output measures (sdof).",
)
@click.option(
    "--method",
    type=schema_choice("extract_params.method"),
    help="SDOF from a model: pole/gain map, the paper's FRF reading, or both side by side.",
)
@click.option("--fmin", type=float, help="Lowest frequency of a frf used, in Hz.")
@click.option("--fmax", type=float, help="Highest frequency of a frf used, in Hz.")
@click.option("--band", "band_alias", nargs=2, type=float, hidden=True)
@plot_option(
    "PNGs of the pole-zero map (model), stabilization chart (lscf), AutoMAC (lscf of "
    "several channel pairs)"
)
@output_options
def extract_params(
    source,
    config_path,
    overrides,
    out_path,
    template,
    quantity,
    method,
    fmin,
    fmax,
    band_alias,
    plot_dir,
    out: Output,
):
    """Extract physical (m, k, c) or modal parameters with 95 % intervals.

    The input's kind decides the templates: a model (.json) gives sdof (m, k, c, fn, zeta by
    the exact pole/gain map and by the paper's FRF reading, side by side) or modal (modes,
    time constants, zeros, delay); a frf (.csv or .uff from bode, a UFF58 .uff from another
    tool; receptance, mobility or accelerance) gives lscf (stabilization chart, AutoMAC for
    several pairs) or sdof by reading the measured curve; a dataset gives rigid_stage or
    linear (the equation in extract_params.equation). When the config holds the simulated
    plant, the table shows the truth and the error of each estimate.

    The FRF reading removes what biases a read-off value: the zero-order hold's half-sample
    lag (a model is read on its continuous equivalent), the grid of a measured frf's lines
    and the leakage of a Welch estimate (its resonance is read on an SDOF curve fitted
    through a model of the estimator); its intervals carry the random error that is left.

    \b
    The nozzle's m, k, c from its OE model, both methods, with the truth of the config:
    $ sysdiag extract-params runs/nozzle/model.json -c configs/nozzle.yaml \\
          -o runs/nozzle/params.json
    Modes, time constants and zeros of the twin rotor, with its pole-zero map:
    $ sysdiag extract-params runs/trms/model.json -c configs/trms.yaml --template modal \\
          -o runs/trms/modal.json --plot runs/trms/plots
    Modes of an impact test's UFF58 FRF (the exponential window's damping removed):
    $ sysdiag extract-params runs/hammer/frf.uff --template lscf --fmin 10 --fmax 300 \\
          -o runs/hammer/modes.json
    LSCF stabilization chart of a measured FRF between 2 and 40 Hz:
    $ sysdiag extract-params runs/nozzle/frf_data.csv --template lscf --fmin 2 --fmax 40 \\
          -o runs/nozzle/lscf.json --plot runs/nozzle/plots
    A user template on time data:
    $ sysdiag extract-params rig/data.h5 --template linear \\
          --set 'extract_params.equation=force = m*d2(disp)/dt2 + c*d(disp)/dt + k*disp' \\
          -o rig/params_linear.json

    The sdof template needs the output's quantity: --quantity, the model's output channel,
    or its quantity in the config's system.outputs; nothing is assumed.

    Exit codes: 2 for the wrong artifact kind, a template that does not fit the input, or a
    quantity that is unknown or contradicts the input's output channel (its quantity or
    unit); 3 when no oscillatory mode, coherent band or stable pole is found, or when m, k,
    c, fn or zeta comes out negative or not finite (not a physical spring-mass-damper). In
    the side-by-side frf reading such a value is withheld (null) with a note in the checks.
    """
    from sysdiag.config.loader import load_config
    from sysdiag.pipeline.extract_params import run_extract_params

    flags = flag_overrides(
        {
            "extract_params.template": template,
            "extract_params.quantity": quantity,
            "extract_params.method": method,
            "extract_params.band_hz": _band(out, fmin, fmax, band_alias),
        }
    )
    cfg = load_config(config_path, [*overrides, *flags])
    result = run_extract_params(cfg, source, out_path, config_path=config_path, plot_dir=plot_dir)
    out.warn_all(result["warnings"])
    for path in result["plots"]:
        out.log(f"wrote {path}", level=1)
    out.result(result["payload"], lambda: params_tables(result["payload"]))


def _band(out: Output, fmin, fmax, band_alias) -> list[float] | None:
    """``extract_params.band_hz`` from ``--fmin``/``--fmax`` (either may be left open)."""
    if band_alias:
        fmin, fmax = renamed(out, "--band LOW HIGH", "--fmin LOW --fmax HIGH", None, band_alias)
    if fmin is None and fmax is None:
        return None
    return [0.0 if fmin is None else fmin, math.inf if fmax is None else fmax]


# --- tables -------------------------------------------------------------------------------------


def _fmt(x, spec: str = ".5g") -> str:
    """A cell of the params tables: five significant digits unless told otherwise."""
    return number(x, spec)


def _ci(p: dict | None) -> str:
    ci = None if p is None else p.get("ci95")
    return "-" if not ci else f"[{_fmt(ci[0])}, {_fmt(ci[1])}]"


def _err(e) -> str:
    return "-" if e is None else f"{e:+.3f} %"


def _z(v) -> str:
    if isinstance(v, (int, float)):
        return _fmt(v)
    re, im = v
    return _fmt(re) if im == 0 else f"{_fmt(re)} {'+-'[im < 0]} {_fmt(abs(im))}j"


def params_tables(payload: dict) -> list:
    """Rich tables for a person reading the params artifact (see the command's help)."""
    tables = []
    template = payload["template"]
    if template == "sdof":
        tables.append(_sdof_table(payload))
    elif template == "lscf":
        tables.append(_lscf_table(payload))
    elif template != "modal":
        tables.append(_generic_table(payload))
    if "modal" in payload:
        tables.extend(_modal_tables(payload))
    if "mac" in payload:
        tables.append(_mac_table(payload["mac"]))
    checks = [*payload.get("checks", []), *payload.get("frf_reading", {}).get("checks", [])]
    if checks:
        tables.append(_checks_table(sorted(set(checks), key=checks.index)))
    return tables


def _mac_table(mac: dict):
    """The MAC (AutoMAC) matrix, two decimals per cell."""
    table = _table(mac.get("title", "MAC"))
    table.add_column("")
    for col in mac["columns"]:
        table.add_column(col, justify="right")
    for row, values in zip(mac["rows"], mac["values"], strict=True):
        table.add_row(row, *(f"{v:.2f}" for v in values))
    return table


def _title(payload: dict) -> str:
    parts = [f"{payload['input']['path']} ({payload['input']['kind']}): {payload['template']}"]
    if payload.get("quantity"):
        parts.append(payload["quantity"])
    if payload.get("band"):
        lo, hi = payload["band"]["band_hz"]
        parts.append(f"band {lo:g}-{hi:g} Hz ({payload['band']['from']})")
    return ", ".join(parts)


def _table(title: str):
    from rich import box
    from rich.table import Table

    return Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)


def _sdof_table(payload: dict):
    """m, k, c, fn, zeta: the truth, then per method a cell 'value error / 95 % interval'."""
    truth = payload.get("truth")
    errs = (truth or {}).get("error_percent", {})
    method = payload.get("method", "model")
    blocks = [
        ("model" if method == "both" else method, payload["parameters"], errs.get("parameters"))
    ]
    if method == "both":
        blocks.append(
            ("frf-reading", payload["frf_reading"]["parameters"], errs.get("frf_reading"))
        )
    table = _table(_title(payload))
    table.add_column("parameter", no_wrap=True)
    table.add_column("unit", no_wrap=True)
    if truth:
        table.add_column("truth", justify="right", no_wrap=True)
    for name, _, _ in blocks:
        table.add_column(name, justify="right", no_wrap=True)
    for row in SDOF_ROWS:
        cells = [row, payload["parameters"][row]["unit"]]
        if truth:
            cells.append(_fmt(truth["values"].get(row)))
        for _, params, err in blocks:
            value = _fmt(params[row]["value"])
            if err is not None:
                value += f"  {_err(err.get(row))}"
            cells.append(f"{value}\n{_ci(params[row])}")
        table.add_row(*cells)
    table.caption = "each cell: value" + ("  error vs truth" if truth else "")
    table.caption += " / 95 % interval" + (f"; truth: {truth['source']}" if truth else "")
    return table


def _generic_table(payload: dict):
    truth = payload.get("truth")
    err = (truth or {}).get("error_percent", {}).get("parameters", {})
    table = _table(_title(payload))
    for col in ("parameter", "unit", "value", "95 % interval", "std"):
        table.add_column(
            col, justify="left" if col in ("parameter", "unit") else "right", no_wrap=True
        )
    if err:
        table.add_column("truth", justify="right", no_wrap=True)
        table.add_column("error", justify="right", no_wrap=True)
    for name, p in payload["parameters"].items():
        cells = [name, p["unit"], _fmt(p["value"]), _ci(p), _fmt(p.get("std"), ".3g")]
        if err:
            cells += [_fmt(truth["values"].get(name)), _err(err.get(name))]
        table.add_row(*cells)
    methods = sorted({p["method"] for p in payload["parameters"].values()})
    table.caption = "method: " + "; ".join(methods)
    return table


def _vs(est, truth) -> str:
    """``truth (error %)``."""
    if truth is None:
        return "-"
    pct = percent_error(est, truth)
    return _fmt(truth) + ("" if pct is None else f" ({pct:+.2f} %)")


def _lscf_table(payload: dict):
    lscf = payload["lscf"]
    table = _table(_title(payload))
    for col in ("mode", "fn [Hz]", "zeta", "orders"):
        table.add_column(col, justify="left" if col == "mode" else "right", no_wrap=True)
    truth_modes = truth_channel(payload.get("truth")).get("modes", [])
    if truth_modes:
        table.add_column("truth (error)", justify="right", no_wrap=True)
    for k, m in enumerate(lscf["selected"], 1):
        fp, zp = payload["parameters"][f"mode{k}_fn_hz"], payload["parameters"][f"mode{k}_zeta"]
        cells = [
            str(k),
            f"{_fmt(m['freq_hz'])}\n{_ci(fp)}",
            f"{_fmt(m['damping_ratio'])}\n{_ci(zp)}",
            str(m["n_orders"]),
        ]
        if truth_modes:
            t = match_mode(truth_modes, m["freq_hz"])
            cells.append(
                "-"
                if t is None
                else f"{_vs(m['freq_hz'], t['freq_hz'])}\n"
                f"{_vs(m['damping_ratio'], t['damping_ratio'])}"
            )
        table.add_row(*cells)
    table.caption = (
        f"orders {lscf['orders'][0]}-{lscf['orders'][-1]}; a mode is stable in "
        f"{lscf['min_orders']}+ orders; interval = value +/- 1.96 spread"
    )
    return table


def _pm(value, std) -> str:
    return _fmt(value) + ("" if std is None else f"\n+/-{_fmt(std, '.2g')}")


def _modal_tables(payload: dict) -> list:
    """Per channel pair: modes (fn, zeta), real poles (tau) and delay; then the zeros."""
    tables = []
    modal = payload["modal"]
    for pair, ch in modal["channels"].items():
        truth = truth_channel(payload.get("truth"), pair)
        table = _table(f"modal analysis {pair} ({modal['structure']}, ts {modal['ts']:g} s)")
        flagged = any(m["flags"] for m in ch["modes"]) or any(p["flags"] for p in ch["real_poles"])
        for col in ("pole", "z", "fn Hz | tau s", "zeta"):
            table.add_column(col, justify="left" if col == "pole" else "right", no_wrap=True)
        if truth:
            table.add_column("truth (error)", justify="right", no_wrap=True)
        if flagged:
            table.add_column("flags")
        for k, m in enumerate(ch["modes"], 1):
            cells = [
                f"mode {k}",
                _z(m["pole_z"]),
                _pm(m["freq_hz"], m.get("freq_std_hz")),
                _pm(m["damping_ratio"], m.get("damping_std")),
            ]
            if truth:
                t = nearest(truth.get("modes", []), "pole_z", as_complex(m["pole_z"]))
                cells.append(
                    "-"
                    if t is None
                    else f"{_vs(m['freq_hz'], t['freq_hz'])}\n"
                    f"{_vs(m['damping_ratio'], t['damping_ratio'])}"
                )
            table.add_row(*cells, *(["; ".join(m["flags"])] if flagged else []))
        for k, p in enumerate(ch["real_poles"], 1):
            cells = [f"{p['kind']} {k}", _z(p["pole_z"]), _fmt(p["tau_s"]), ""]
            if truth:
                t = nearest(truth.get("real_poles", []), "pole_z", complex(p["pole_z"]))
                cells.append("-" if t is None else _vs(p["tau_s"], t["tau_s"]))
            table.add_row(*cells, *(["; ".join(p["flags"])] if flagged else []))
        cells = ["delay", f"{ch['delay_samples']} sample(s)", _fmt(ch["delay_s"]), ""]
        if truth:
            cells.append(f"{truth['delay_samples']} sample(s)")
        table.add_row(*cells, *([""] if flagged else []))
        table.caption = "tau: time constant of a real pole; fn, zeta: +/- 1 std"
        if ch["poles_at_origin"]:
            table.caption += f"; {ch['poles_at_origin']} pole(s) at z = 0"
        if truth:
            table.caption += f"; truth: {payload['truth']['source']}"
        tables.append(table)
        if ch["zeros"]:
            tables.append(_zeros_table(pair, ch, truth))
    return tables


def _zeros_table(pair: str, ch: dict, truth: dict):
    table = _table(f"zeros {pair}")
    for col in ("zero", "z", "|z|"):
        table.add_column(col, justify="left" if col == "zero" else "right", no_wrap=True)
    if truth:
        table.add_column("truth", justify="right", no_wrap=True)
    table.add_column("flags")
    for k, z in enumerate(ch["zeros"], 1):
        cells = [f"zero {k}", _z(z["zero_z"]), _fmt(z["magnitude"])]
        if truth:
            t = nearest(truth.get("zeros", []), "zero_z", as_complex(z["zero_z"]))
            cells.append("-" if t is None else _z(t["zero_z"]))
        table.add_row(*cells, "; ".join(z["flags"]) or "minimum phase")
    return table


def _checks_table(checks: list[str]):
    table = _table("checks")
    table.show_header = False
    table.add_column("finding")
    for line in checks:
        table.add_row(line)
    return table
