"""ARX order and delay selection: a grid of models scored by information criteria or validation.

For each delay candidate the triangular factor of the regressor of the largest orders is formed
once (one compiled Gram pass and a Cholesky factor, or the streamed QR when that is
ill-conditioned: :func:`sysdiag.identify.arx.arx_factor`) and every smaller ``(na, nb)`` is
solved from that factor (:func:`sysdiag.identify.arx.arx_qr_grid`). All
candidates use the same estimation rows (the maximal lag of the whole grid is dropped from each
record), so their losses and criteria are comparable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError
from sysdiag.identify.arx import DEFAULT_NK, arx_qr_grid, fit_arx, fit_arx_block
from sysdiag.identify.config import GridConfig, IdentifyConfig
from sysdiag.identify.criteria import nrmse_fit
from sysdiag.identify.regressors import (
    arx_regressor,
    as_records,
    max_lag,
    output_records,
    per_input,
)
from sysdiag.model.types import Model

#: Orders searched when neither the grid nor the config gives them.
DEFAULT_NA_RANGE = (1, 5)
DEFAULT_NB_RANGE = (1, 5)
#: ``identify --grid`` without an ``identify.grid`` section: ARX/IV ranges (the PEM structures
#: use :data:`sysdiag.identify.pem_order.DEFAULT_PEM_RANGE` for their orders).
CLI_ARX_GRID = {"na": (1, 6), "nb": (1, 6), "nk": (1, 3)}
#: Criterion of the ARX/IV search when ``identify.grid.criterion`` is not given.
DEFAULT_CRITERION = "aicc"
#: estimate_delay: largest delay looked at, ARX order of its model, extra B lags beyond
#: ``max_delay`` and the |coefficient| / standard-error ratio that counts as significant.
DEFAULT_MAX_DELAY = 20
DELAY_NA = 6
DELAY_EXTRA_LAGS = 6
DELAY_T_RATIO = 5.0

CRITERIA = ("aic", "aicc", "bic", "fpe")


def criteria_from_sse(sse: Sequence[float], n: int, d: int) -> dict:
    """The criteria of :func:`~sysdiag.identify.criteria.information_criteria` from the
    per-output residual sums of squares (same formulas: they depend on the residuals only
    through ``n`` and the SSE).

    Parameters
    ----------
    sse : sequence of float
        Residual sum of squares per output.
    n : int
        Number of residual rows.
    d : int
        Number of parameters (all outputs).

    Returns
    -------
    dict
        ``loss, aic, aicc, bic, fpe``.
    """
    v = float(np.sum(sse)) / max(n, 1)
    log_v = math.log(v) if v > 0 else -math.inf
    aicc_corr = 2.0 * d * (d + 1) / (n - d - 1) if n - d - 1 > 0 else math.inf
    return {
        "loss": v,
        "aic": n * log_v + 2.0 * d,
        "aicc": n * log_v + 2.0 * d + aicc_corr,
        "bic": n * log_v + d * math.log(max(n, 1)),
        "fpe": v * (1 + d / n) / (1 - d / n) if n > d else math.inf,
    }


def default_grid(structure: str) -> GridConfig:
    """The grid ``identify --grid`` searches when the config has no ``identify.grid``.

    ARX and IV: ``CLI_ARX_GRID``; the PEM structures: their own orders over
    ``DEFAULT_PEM_RANGE`` with the configured delay (see :func:`select_order`).
    """
    return GridConfig(**CLI_ARX_GRID) if structure in ("arx", "iv") else GridConfig()


def _values(rng, fixed, default: tuple[int, int], name: str) -> list[int]:
    if rng is None:
        if fixed is None:
            rng = default
        elif isinstance(fixed, int):
            return [int(fixed)]
        elif len(set(fixed)) == 1:
            return [int(fixed[0])]
        else:
            raise ConfigError(
                f"order selection uses one {name} for every input, got identify.{name} = {fixed}",
                hint=f"give identify.grid.{name} or an integer identify.{name}",
            )
    lo, hi = int(rng[0]), int(rng[1])
    if lo > hi:
        raise ConfigError(f"identify.grid.{name} = [{lo}, {hi}] is empty (min > max)")
    return list(range(lo, hi + 1))


def _split(records: Sequence[IOData], frac: float, n_start: int):
    """Estimation heads and validation tails (tails keep ``n_start`` samples of history)."""
    est, val = [], []
    for k, rec in enumerate(records):
        n = rec.n_samples
        cut = n - int(round(frac * n))
        if cut <= n_start + 1 or cut >= n:
            raise EstimationError(
                f"record {k + 1} ({n} samples) is too short to hold out "
                f"{frac:.0%} for validation after the first {n_start} samples",
                hint="use a longer record or another criterion",
            )
        est.append(rec.select(0, cut))
        val.append(rec.select(cut - n_start))
    return est, val


def _val_fit(cand: dict, na_max: int, nb_max: int, nk: Sequence[int], phi: np.ndarray) -> float:
    """One-step prediction fit (percent) of a candidate on the validation regressor."""
    nu = len(nk)
    cols = np.concatenate(
        [np.arange(cand["na"])] + [na_max + j * nb_max + np.arange(cand["nb"]) for j in range(nu)]
    ).astype(int)
    y_hat = phi[:, cols] @ cand["theta"]
    return float(nrmse_fit(phi[:, -1], y_hat)[0])


def _row(na, nb, nk, d, crit, val_fit) -> dict:
    nk_out = nk[0] if len(set(nk)) == 1 else list(nk)
    return {"na": na, "nb": nb, "nk": nk_out, "n_params": d, **crit, "val_fit": val_fit}


def select_order(datas: IOData | list[IOData], cfg: IdentifyConfig) -> tuple[Model, list[dict]]:
    """Search ARX orders and delays, score them and refit the chosen model on all the data.

    Parameters
    ----------
    datas : IOData or list of IOData
        Estimation data (several records: multi-experiment).
    cfg : IdentifyConfig
        Structure ``oe``, ``armax``, ``bj`` or ``poly``: the PEM order search of
        :func:`sysdiag.identify.pem_order.select_pem_order`. ARX and IV:
        ``grid`` gives inclusive ranges ``na``, ``nb`` (one value for every input), ``nk``
        (same delay for every input) and ``criterion`` (``aic``, ``aicc``, ``bic``, ``fpe`` or
        ``validation``: one-step prediction fit on the last ``validation_fraction`` of every
        record, the models being estimated on the rest; None: ``aicc``). A range left out is
        fixed at ``cfg.na`` / ``cfg.nb`` / ``cfg.nk`` when given, otherwise ``na``, ``nb``
        span 1..5 and ``nk`` is 1. ``ridge`` applies to every candidate.

    Returns
    -------
    model : Model
        The chosen ARX model (``fit_arx`` on all the data, or ``fit_iv`` when
        ``cfg.structure == "iv"``), with ``info["order_selection"]`` (``criterion``,
        ``first_sample``, ``n_candidates``, ``chosen``).
    rows : list of dict
        One per candidate: ``na, nb, nk, n_params, loss, aic, aicc, bic, fpe, val_fit``
        (``val_fit``: mean percent over outputs, None unless the criterion is
        ``validation``) and ``selected``. Criteria refer to the common estimation rows; a
        rank-deficient candidate has None scores.

    Raises
    ------
    ConfigError
        Empty ranges, per-input orders that differ, a structure without an order search
        (subspace, recursive, auto).
    EstimationError
        Too few samples for the largest candidate, or no usable candidate.
    """
    if cfg.structure in ("oe", "armax", "bj", "poly"):
        from sysdiag.identify.pem_order import select_pem_order

        return select_pem_order(as_records(datas), cfg)
    if cfg.structure not in ("arx", "iv"):
        hint = (
            "the automatic mode chooses structure and orders itself; give --structure with --grid"
            if cfg.structure == "auto"
            else "subspace models choose their order from the singular values (identify.order)"
        )
        raise ConfigError(
            "order selection (identify.grid) supports structures arx, iv, oe, armax, bj and "
            f"poly, not {cfg.structure}",
            hint=hint,
        )
    records = as_records(datas)
    nu, ny = records[0].u.shape[1], records[0].y.shape[1]
    grid = cfg.grid or GridConfig()
    na_vals = _values(grid.na, cfg.na, DEFAULT_NA_RANGE, "na")
    nb_vals = _values(grid.nb, cfg.nb, DEFAULT_NB_RANGE, "nb")
    if grid.nk is not None:
        nk_cands = [[k] * nu for k in _values(grid.nk, None, (0, 0), "nk")]
    else:
        nk_cands = [per_input(cfg.nk, nu, DEFAULT_NK, "nk")]
    na_max, nb_max = max(na_vals), max(nb_vals)
    n_start = max(max_lag(na_max, [nb_max] * nu, nk) for nk in nk_cands)
    key = grid.criterion or DEFAULT_CRITERION
    validation = key == "validation"
    est = records
    if validation:
        est, val = _split(records, grid.validation_fraction, n_start)
    rows, fits = [], []
    for nk in nk_cands:
        per_out, val_phi = [], []
        for i in range(ny):
            recs = output_records(est, i)
            per_out.append(
                arx_qr_grid(recs, na_vals, nb_vals, nk, n_start=n_start, ridge=cfg.ridge)
            )
            if validation:
                v = output_records(val, i)
                val_phi.append(arx_regressor(v, na_max, [nb_max] * nu, nk, n_start=n_start))
        for c, cand in enumerate(per_out[0]):
            d = cand["n_params"] * ny
            if not all(out[c]["full_rank"] for out in per_out):
                empty = dict.fromkeys(("loss", *CRITERIA))
                rows.append(_row(cand["na"], cand["nb"], nk, d, empty, None))
                continue
            crit = criteria_from_sse([out[c]["sse"] for out in per_out], cand["n_rows"], d)
            vf = None
            if validation:
                pairs = zip(per_out, val_phi, strict=True)
                per_fit = [_val_fit(o[c], na_max, nb_max, nk, p) for o, p in pairs]
                vf = float(np.mean(per_fit))
            rows.append(_row(cand["na"], cand["nb"], nk, d, crit, vf))
            fits.append((len(rows) - 1, nk))
    if not fits:
        raise EstimationError(
            "every candidate ARX model of the order grid has a rank-deficient regressor",
            hint="the input is not persistently exciting; use a richer excitation",
        )

    def score(k: int) -> float:
        r = rows[k]
        return -r["val_fit"] if validation else r[key]

    best = min((idx for idx, _ in fits), key=lambda k: (score(k), rows[k]["n_params"]))
    for k, r in enumerate(rows):
        r["selected"] = k == best
    chosen = rows[best]
    nk_best = next(nk for idx, nk in fits if idx == best)
    update = {"na": chosen["na"], "nb": chosen["nb"], "nk": list(nk_best), "grid": None}
    final_cfg = cfg.model_copy(update=update)
    if cfg.structure == "iv":
        from sysdiag.identify.iv import fit_iv

        model = fit_iv(records, final_cfg)
    else:
        model = fit_arx(records, final_cfg)
    model.info["order_selection"] = {
        "criterion": key,
        "first_sample": n_start,
        "n_candidates": len(rows),
        "chosen": {"na": chosen["na"], "nb": chosen["nb"], "nk": chosen["nk"]},
    }
    return model, rows


def estimate_delay(
    data: IOData | list[IOData],
    max_delay: int = DEFAULT_MAX_DELAY,
    *,
    input: int = 0,
    output: int = 0,
    na: int = DELAY_NA,
    threshold: float = DELAY_T_RATIO,
) -> int:
    """Input delay (samples) from the first significant impulse-response coefficient.

    An ARX model with ``na`` output lags and, for every input, the coefficients of lags
    ``0 .. max_delay + DELAY_EXTRA_LAGS`` is fitted; the delay is the first lag whose
    coefficient of input `input` exceeds `threshold` standard errors (the coefficients before
    the delay are zero in truth, the first after it is ``b_1``).

    Parameters
    ----------
    data : IOData or list of IOData
        Estimation data.
    max_delay : int, optional
        Largest delay considered (default 20).
    input, output : int, optional
        Channel indices (default 0).
    na : int, optional
        Output lags of the ARX model (default 6; raise it for slow, lightly damped plants).
    threshold : float, optional
        Significance ratio ``|b_k| / se(b_k)`` (default 5).

    Returns
    -------
    int
        The estimated delay ``nk``.

    Raises
    ------
    EstimationError
        No coefficient up to `max_delay` is significant, or too few samples.
    ConfigError
        Channel indices out of range.
    """
    records = as_records(data)
    nu, ny = records[0].u.shape[1], records[0].y.shape[1]
    if not (0 <= input < nu and 0 <= output < ny and max_delay >= 0):
        raise ConfigError(
            f"estimate_delay: input {input} / output {output} / max_delay {max_delay} out of "
            f"range ({nu} inputs, {ny} outputs)"
        )
    nb = max_delay + 1 + DELAY_EXTRA_LAGS
    names = [records[0].outputs[output].name, *(c.name for c in records[0].inputs)]
    fit = fit_arx_block(output_records(records, output), na, [nb] * nu, [0] * nu, names=names)
    sl = slice(na + input * nb, na + input * nb + max_delay + 1)
    se = np.sqrt(np.clip(np.diag(fit.covariance)[sl], 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.abs(fit.theta[sl]) / se
    hits = np.flatnonzero(ratio > threshold)
    if hits.size == 0:
        raise EstimationError(
            f"no impulse-response coefficient of input '{names[1 + input]}' up to lag "
            f"{max_delay} is significant (largest |b|/se = {np.nanmax(ratio):.2g})",
            hint="raise max_delay, use more data or a stronger excitation",
        )
    return int(hits[0])
