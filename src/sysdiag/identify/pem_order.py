"""Order search for the PEM structures (OE, ARMAX, BJ, poly): a grid of PEM fits.

Every candidate of the grid is estimated by :func:`~sysdiag.identify.pem.estimator.fit_pem` and
scored by an information criterion of its own prediction errors (``aic``, ``aicc``, ``bic``,
``fpe``; the default is BIC, which over many nested candidates does not over-fit the way AIC
does) or by ``validation``: the one-step prediction fit on the last ``validation_fraction`` of
every record (for OE the free-run simulation), the candidates being estimated on the rest. A
candidate that fails (singular Jacobian of an over-parameterised model, too few samples) or does
not converge stays in the table with a note and cannot be chosen; the search fails only when
no candidate is left.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError, SysdiagError
from sysdiag.identify.config import GridConfig, IdentifyConfig
from sysdiag.identify.criteria import nrmse_fit
from sysdiag.model.types import Model

#: Order range searched when neither the grid nor the config gives one.
DEFAULT_PEM_RANGE = (1, 4)
#: Noise orders (``nc``, ``nd``) of BJ and ARMAX: a smaller default range.
DEFAULT_NOISE_RANGE = (1, 2)
#: Criterion when ``identify.grid.criterion`` is not given.
DEFAULT_PEM_CRITERION = "bic"
#: Largest grid run without narrowing the ranges.
MAX_CANDIDATES = 200
#: Orders searched per structure (the others must be 0 or unset).
GRID_ORDERS = {
    "oe": ("nb", "nf"),
    "armax": ("na", "nb", "nc"),
    "bj": ("nb", "nc", "nd", "nf"),
    "poly": ("na", "nb", "nc", "nd", "nf"),
}
CRITERIA = ("aic", "aicc", "bic", "fpe")


def _values(key: str, grid: GridConfig, cfg: IdentifyConfig, structure: str) -> list[int]:
    rng, fixed = getattr(grid, key), getattr(cfg, key)
    if rng is None:
        if isinstance(fixed, int):
            return [int(fixed)]
        if fixed is not None:
            if len(set(fixed)) != 1:
                raise ConfigError(
                    f"order selection uses one {key} for every input, got identify.{key} = {fixed}",
                    hint=f"give identify.grid.{key} or an integer identify.{key}",
                )
            return [int(fixed[0])]
        if structure == "poly" and key != "nb":
            return [0]
        rng = DEFAULT_NOISE_RANGE if key in ("nc", "nd") else DEFAULT_PEM_RANGE
    lo, hi = int(rng[0]), int(rng[1])
    if lo > hi:
        raise ConfigError(f"identify.grid.{key} = [{lo}, {hi}] is empty (min > max)")
    return list(range(lo, hi + 1))


def _candidates(cfg: IdentifyConfig, grid: GridConfig) -> list[dict]:
    keys = GRID_ORDERS[cfg.structure]
    absent = [k for k in ("na", "nc", "nd", "nf") if k not in keys and getattr(grid, k)]
    if absent:
        raise ConfigError(
            f"identify.grid.{absent[0]}: structure {cfg.structure} has no {absent[0]}",
            hint=f"search the orders {', '.join(keys)} (and nk)",
        )
    ranges = [_values(k, grid, cfg, cfg.structure) for k in keys]
    if grid.nk is not None:
        nks = list(range(int(grid.nk[0]), int(grid.nk[1]) + 1))
        if not nks:
            raise ConfigError(f"identify.grid.nk = {list(grid.nk)} is empty (min > max)")
    else:
        nks = [cfg.nk if cfg.nk is not None else 1]
    out = [
        {**dict(zip(keys, combo, strict=True)), "nk": nk}
        for nk in nks
        for combo in itertools.product(*ranges)
    ]
    if len(out) > MAX_CANDIDATES:
        raise ConfigError(
            f"the PEM order grid has {len(out)} candidates (at most {MAX_CANDIDATES})",
            hint="narrow the ranges of identify.grid",
        )
    return out


def _split(records: Sequence[IOData], frac: float) -> tuple[list[IOData], list[int]]:
    heads, cuts = [], []
    for k, rec in enumerate(records):
        n = rec.n_samples
        cut = n - int(round(frac * n))
        if cut < 2 or cut >= n:
            raise EstimationError(
                f"record {k + 1} ({n} samples) is too short to hold out {frac:.0%} for validation",
                hint="use a longer record or another criterion",
            )
        heads.append(rec.select(0, cut))
        cuts.append(cut)
    return heads, cuts


def _val_fit(model: Model, records: Sequence[IOData], cuts: list[int]) -> float:
    """One-step prediction fit (percent, mean over outputs) on the records' tails."""
    from sysdiag.model.simulate import residuals

    ys, es = [], []
    with np.errstate(all="ignore"):
        for rec, cut in zip(records, cuts, strict=True):
            e = residuals(model, rec, initial_state="zero")
            ys.append(rec.y[cut:])
            es.append(e[cut:])
    y, e = np.vstack(ys), np.vstack(es)
    fit = float(np.mean(nrmse_fit(y, y - e)))
    return fit if np.isfinite(fit) else float("-inf")


def select_pem_order(records: list[IOData], cfg: IdentifyConfig) -> tuple[Model, list[dict]]:
    """Search the orders of an OE, ARMAX, BJ or poly model and refit the choice on all data.

    Parameters
    ----------
    records : list of IOData
        Estimation data.
    cfg : IdentifyConfig
        ``structure`` in ``oe, armax, bj, poly``; ``grid`` gives inclusive ranges of the
        structure's orders (OE ``nb, nf``; ARMAX ``na, nb, nc``; BJ ``nb, nc, nd, nf``) and
        ``nk``. A range left out is fixed at the configured order when given, otherwise
        ``DEFAULT_PEM_RANGE`` (``nc``, ``nd``: ``DEFAULT_NOISE_RANGE``); ``nk`` is fixed at
        ``identify.nk`` (default 1). ``criterion`` None means ``bic``.

    Returns
    -------
    model : Model
        The chosen model refitted on all the data, with ``info["order_selection"]``.
    rows : list of dict
        One per candidate: its orders, ``n_params, loss, aic, aicc, bic, fpe, val_fit`` (None
        unless the criterion is ``validation``), ``note`` (why a candidate has no scores) and
        ``selected``.

    Raises
    ------
    ConfigError
        Empty ranges, an order the structure does not have, more than ``MAX_CANDIDATES``.
    EstimationError
        No candidate could be estimated.
    """
    from sysdiag.identify.pem.estimator import fit_pem

    grid = cfg.grid or GridConfig()
    key = grid.criterion or DEFAULT_PEM_CRITERION
    validation = key == "validation"
    cands = _candidates(cfg, grid)
    est, cuts = _split(records, grid.validation_fraction) if validation else (records, [])
    rows, ok = [], []
    for orders in cands:
        update = {k: None for k in ("na", "nc", "nd", "nf")}
        update.update(orders)
        update["grid"] = None
        c = cfg.model_copy(update=update)
        row = {**orders, "n_params": None, "note": ""}
        row.update(dict.fromkeys(("loss", *CRITERIA, "val_fit")))
        try:
            with np.errstate(all="ignore"):
                model = fit_pem(est, c)
        except (SysdiagError, np.linalg.LinAlgError, ValueError) as exc:
            text = str(exc).strip().splitlines()
            row["note"] = text[0] if text else type(exc).__name__
            rows.append(row)
            continue
        row["n_params"] = int(model.fit["n_params"])
        if not model.info.get("converged", True):
            row["note"] = f"not converged ({model.info.get('stop_reason')})"
            rows.append(row)
            continue
        row.update({k: float(model.fit[k]) for k in ("loss", *CRITERIA)})
        if validation:
            row["val_fit"] = _val_fit(model, records, cuts)
        rows.append(row)
        ok.append((len(rows) - 1, c))
    if not ok:
        raise EstimationError(
            f"no candidate of the {cfg.structure.upper()} order grid could be estimated "
            f"({rows[0]['note'] if rows else 'empty grid'})",
            hint="lower the orders of identify.grid or use a richer excitation",
        )

    def score(k: int) -> float:
        return -rows[k]["val_fit"] if validation else rows[k][key]

    best, best_cfg = min(ok, key=lambda kc: (score(kc[0]), rows[kc[0]]["n_params"]))
    for k, r in enumerate(rows):
        r["selected"] = k == best
    model = fit_pem(records, best_cfg)
    chosen = {k: v for k, v in rows[best].items() if k in ("na", "nb", "nc", "nd", "nf", "nk")}
    model.info["order_selection"] = {
        "criterion": key,
        "n_candidates": len(rows),
        "n_failed": len(rows) - len(ok),
        "chosen": chosen,
    }
    return model, rows
