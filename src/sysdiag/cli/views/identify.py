"""Rich tables for an identified model: summary, parameters, poles, order grid, the automatic
mode's candidates."""

from __future__ import annotations

from rich.table import Table

from sysdiag.cli.views.format import number
from sysdiag.model.poles import pole_modes

MAX_PARAMETER_ROWS = 40
#: A pole is real when ``|Im z| <= REAL_POLE_TOL * max(1, |Re z|)``.
REAL_POLE_TOL = 1e-9


def model_tables(result: dict) -> list[Table]:
    """Tables for a person reading ``sysdiag identify``'s result."""
    model = result["model"]
    tables = [_summary(model, result["summary"]["path"])]
    if model.poly is not None and model.parameter_vector().size:
        tables.append(_parameters(model))
    tables.append(_poles(model))
    if result.get("grid"):
        tables.append(_grid(result["grid"]))
    if model.info.get("auto"):
        tables.append(_auto(model.info["auto"]))
    return tables


def _auto(auto: dict) -> Table:
    """The automatic mode's candidates, the winner marked, the rule and the reason below."""
    table = Table(
        title=f"automatic structure choice ({auto.get('holdout')})",
        title_justify="left",
        caption=f"rule: {auto.get('rule')}\nchosen: {auto.get('chosen')}, {auto.get('reason')}",
        caption_justify="left",
    )
    table.add_column("candidate", no_wrap=True)  # a structure and its orders read as one
    scored = "held-out" if auto.get("scheme", "holdout") == "holdout" else "in-sample"
    for col in ("n_params", "score", f"{scored} RMS", "fit %", "time (s)"):
        table.add_column(col, justify="right")
    table.add_column("note")
    for r in auto.get("candidates", []):
        label = r["label"]
        if r.get("selected"):
            label = f"[bold]{label} *[/bold]"
        note = r.get("note") or ("" if r.get("status") in ("ok", "summary") else r["status"])
        table.add_row(
            label,
            number(r.get("n_params")),
            number(r.get("score"), ".4g"),
            number(r.get("heldout_rms"), ".4g"),
            number(r.get("heldout_fit"), ".2f"),
            number(r.get("time_s"), ".2f"),
            note,
        )
    return table


def _summary(model, path) -> Table:
    fit = model.fit
    table = Table(title=f"{path}: {model.structure} model, ts {model.ts:g} s", title_justify="left")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("orders", model.orders_label())
    for key in (
        "n_samples",
        "n_params",
        "loss",
        "noise_variance",
        "aic",
        "aicc",
        "bic",
        "fpe",
        "fit_percent",
        "fit_percent_prediction",
        "fit_percent_simulation",
    ):
        if key in fit:
            table.add_row(key, number(fit[key], ".5g"))
    for key in ("method", "iterations", "converged", "estimated_delays"):
        if key in model.info:
            table.add_row(key, str(model.info[key]))
    return table


def _parameters(model) -> Table:
    names = model.parameter_names()
    values = model.parameter_vector()
    std = model.standard_errors()
    table = Table(title="parameters (95 % interval = value +/- 1.96 std)", title_justify="left")
    for col in ("name", "value", "std", "|value|/std"):
        table.add_column(col, justify="left" if col == "name" else "right")
    for k, (name, value) in enumerate(zip(names, values, strict=True)):
        if k >= MAX_PARAMETER_ROWS:
            table.add_row(f"... {len(names) - k} more (see --json)", "", "", "")
            break
        s = None if std is None else std[k]
        ratio = None if s is None or s == 0 else abs(value) / s
        table.add_row(name, number(value, ".5g"), number(s, ".5g"), number(ratio, ".3g"))
    return table


def _poles(model) -> Table:
    table = Table(title="poles per channel pair (continuous: s = ln z / ts)", title_justify="left")
    for col in ("pair", "pole", "|z|", "fn (Hz)", "zeta", "tau (s)"):
        table.add_column(col, justify="left" if col in ("pair", "pole") else "right")
    for pair, pz in model.poles_zeros().items():
        modes = pole_modes([complex(re, im) for re, im in pz["poles"]], model.ts)
        for k, (re, im) in enumerate(pz["poles"]):
            if abs(im) <= REAL_POLE_TOL * max(1.0, abs(re)):
                # Only a stable lag gets a time constant; the note says what the others are.
                tau = float(modes.tau_s[k]) if 0 < re < 1 else None
                note = "integrator" if re == 1 else ("no continuous equivalent" if re <= 0 else "-")
                table.add_row(pair, f"{re:.5f} (real)", f"{abs(re):.5f}", "-", note, number(tau))
                continue
            if im < 0:
                continue
            table.add_row(
                pair,
                f"{re:.5f} + {im:.5f}j",
                f"{abs(complex(re, im)):.5f}",
                number(float(modes.fn_hz[k]), ".5g"),
                number(float(modes.zeta[k])),
                "-",
            )
    return table


def _grid(rows: list[dict]) -> Table:
    keys = [
        k
        for k in (
            "na",
            "nb",
            "nc",
            "nd",
            "nf",
            "nk",
            "n_params",
            "loss",
            "aic",
            "aicc",
            "bic",
            "fpe",
            "val_fit",
            "note",
        )
        if any(r.get(k) not in (None, "") for r in rows)
    ]
    table = Table(title="order search", title_justify="left")
    for k in keys:
        table.add_column(k, justify="right")
    best = {
        k: min((r[k] for r in rows if r.get(k) is not None), default=None)
        for k in ("aic", "aicc", "bic", "fpe")
    }
    for r in rows:
        cells = []
        for k in keys:
            text = number(r.get(k), ".6g")
            if k in best and r.get(k) is not None and r.get(k) == best[k]:
                text = f"[bold]{text}*[/bold]"
            cells.append(text)
        table.add_row(*cells)
    return table
