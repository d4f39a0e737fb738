"""Rich tables for an identified model: summary, parameters, poles, order grid."""

from __future__ import annotations

import math

import numpy as np
from rich.table import Table

MAX_PARAMETER_ROWS = 40


def model_tables(result: dict) -> list[Table]:
    """Tables for a person reading ``sysdiag identify``'s result."""
    model = result["model"]
    tables = [_summary(model, result["summary"]["path"])]
    if model.poly is not None and model.parameter_vector().size:
        tables.append(_parameters(model))
    tables.append(_poles(model))
    if result.get("grid"):
        tables.append(_grid(result["grid"]))
    return tables


def _fmt(x, spec=".5g") -> str:
    if x is None:
        return "-"
    if isinstance(x, (list, tuple)):
        return ", ".join(_fmt(v, spec) for v in x)
    try:
        return format(float(x), spec)
    except (TypeError, ValueError):
        return str(x)


def _summary(model, path) -> Table:
    fit = model.fit
    table = Table(title=f"{path}: {model.structure} model, ts {model.ts:g} s", title_justify="left")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    orders = model.to_dict()["orders"]
    table.add_row("orders", str(orders))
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
            table.add_row(key, _fmt(fit[key]))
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
        table.add_row(name, _fmt(value), _fmt(s), _fmt(ratio, ".3g"))
    return table


def _poles(model) -> Table:
    table = Table(title="poles per channel pair (continuous: s = ln z / ts)", title_justify="left")
    for col in ("pair", "pole", "|z|", "fn (Hz)", "zeta", "tau (s)"):
        table.add_column(col, justify="left" if col in ("pair", "pole") else "right")
    for pair, pz in model.poles_zeros().items():
        for re, im in pz["poles"]:
            if abs(im) <= 1e-9 * max(1.0, abs(re)):
                tau = -model.ts / math.log(re) if 0 < re < 1 else None
                note = "integrator" if re == 1 else ("no continuous equivalent" if re <= 0 else "-")
                table.add_row(
                    pair, f"{re:.5f} (real)", f"{abs(re):.5f}", "-", note, _fmt(tau, ".4g")
                )
                continue
            if im < 0:
                continue
            z = complex(re, im)
            fn, zeta = _modal(z, model.ts)
            table.add_row(
                pair,
                f"{re:.5f} + {im:.5f}j",
                f"{abs(z):.5f}",
                _fmt(fn, ".5g"),
                _fmt(zeta, ".4g"),
                "-",
            )
    return table


def _modal(z: complex, ts: float):
    if abs(z) == 0:
        return None, None
    s = np.log(z) / ts
    wn = abs(s)
    if wn == 0:
        return 0.0, None
    return wn / (2 * math.pi), -s.real / wn


def _grid(rows: list[dict]) -> Table:
    keys = [
        k
        for k in (
            "na",
            "nb",
            "nc",
            "nk",
            "n_params",
            "loss",
            "aic",
            "aicc",
            "bic",
            "fpe",
            "val_fit",
        )
        if any(k in r for r in rows)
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
            text = _fmt(r.get(k), ".6g")
            if k in best and r.get(k) is not None and r.get(k) == best[k]:
                text = f"[bold]{text}*[/bold]"
            cells.append(text)
        table.add_row(*cells)
    return table
