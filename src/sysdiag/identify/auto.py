"""Automatic structure and order choice (``identify.structure: auto``).

The rule, in the order it runs:

1. **Scheme** (``auto.scheme``, see :mod:`~sysdiag.identify.auto_score`). ``penalised`` (the
   default): every candidate is estimated on all the data. ``holdout``: one record's last
   ``auto.holdout`` fraction (default 30 %) is held out and every candidate is estimated on
   the rest; several records: the last one is held out and the others estimate.
2. **Delay.** ``identify.nk`` when given (``--nk`` or ``--estimate-delay``), otherwise
   :func:`~sysdiag.identify.order.estimate_delay` per input on the estimation part (1 when no
   impulse-response coefficient is significant). The ARX grid also tries the delays one below
   and one above it (and 1, so that ARX(2,2,1) is always a candidate); when the grid's best
   ARX model has another delay, the PEM families are tried at that one first and at the
   impulse response's second (``info["auto"]["delay"]["pem_nk"]``).
3. **Candidates** (``auto.candidates`` narrows the families), cheapest first: the ARX grid
   (``na, nb`` in ``1 .. 2 max_order``, all solved from one QR per delay), MOESP with the order
   of the largest singular-value gap, then OE, ARMAX and BJ by PEM (their own IV/ARX start) at
   four orders of ``n, n + 1, n - 1, n + 2, n - 2`` around the MOESP order ``n`` (capped at
   ``auto.max_order``; MOESP is also refitted at that order when its singular values point
   higher): every OE candidate first, then ARMAX, then BJ (the slowest, and on the shared
   real recordings the family that won least often), so that a spent budget skips BJ first.
4. **Score.** The free-run NRMSE ``||y - y_sim|| / ||y - mean(y)||`` averaged over outputs.
   ``penalised``: every record simulated from rest and scored from its first sample, each
   output's NRMSE times ``exp(d ln(N) / (2 N))`` (BIC's penalty on the NRMSE's scale, ``N``
   scored samples, ``d`` the parameters per output). ``holdout``: the held-out part,
   simulated from the record's start so that it starts from the true state (a held-out
   record: from rest, its transient dropped).
5. **Choice.** Among the candidates whose score is within ``auto.tolerance`` (default 5 %,
   relative) of the best one, the one with the fewest parameters (then the lower score). A
   candidate that fails (singular Jacobian, too few samples), has a pole outside the unit circle
   or simulates to non-finite values stays in the table with a note and cannot win; a PEM search
   that stopped without converging is scored as it stopped, with a note.
6. **Refit** of the winner on all the data (its orders fixed); if that refit fails or does not
   converge the next candidate by the same rule is refitted instead. ``penalised``: a PEM
   winner is already fitted on all the data and is kept as it is (if it did not converge, the
   next candidate is taken); ARX and MOESP winners are refitted (cheap, and the refit gives
   them their covariance).

The search stops starting candidates when ``auto.budget_s`` seconds have passed (a PEM search in
progress is stopped too); those candidates are listed as skipped. The refit comes on top.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError, SysdiagError
from sysdiag.identify.arx import arx_qr_grid, block_from_theta, fit_arx
from sysdiag.identify.auto_score import (
    Split,
    make_split,
    model_label,
    pole_radius,
    score_model,
)
from sysdiag.identify.config import AUTO_CANDIDATES, IdentifyConfig
from sysdiag.identify.regressors import max_lag, output_records, per_input
from sysdiag.model.types import Model

#: ARX candidates listed one by one in the table (the rest are summarised in one row).
ARX_LISTED = 3
#: Delay used when the impulse response shows no significant coefficient.
FALLBACK_DELAY = 1
#: Orders tried per PEM family, around the MOESP order ``n``: ``n, n + 1, n - 1, n + 2, n - 2``
#: within ``1 .. max_order``, the first this many.
PEM_ORDERS = 4
#: PEM order when neither MOESP nor the ARX grid gives one.
DEFAULT_ORDER = 2
#: Pole radius above which a candidate counts as unstable.
STABLE_RADIUS = 1.0
RULES = {
    "penalised": (
        "free-run NRMSE over the estimation data times the BIC factor exp(d ln(N) / (2 N)); "
        "the candidate with the fewest parameters within {tol:.0%} of the best"
    ),
    "holdout": (
        "free-run NRMSE on the held-out data; the candidate with the fewest parameters within "
        "{tol:.0%} of the best, refitted on all the data"
    ),
}
#: What the score of each scheme is called in the reason.
SCORE_NAMES = {"penalised": "penalised free-run NRMSE", "holdout": "held-out NRMSE"}
#: Families whose candidate fit on all the data (scheme ``penalised``) is the final model.
KEPT_FAMILIES = ("oe", "armax", "bj")

ProgressFn = Callable[[int, int | None], None]


class _OutOfTime(Exception):
    """Raised from a progress callback when the time budget is spent."""


def fit_auto(
    records: list[IOData],
    cfg: IdentifyConfig,
    progress: ProgressFn | None = None,
    threads: int | None = None,
) -> Model:
    """Choose the structure and orders by the scheme's free-run score; the choice on all the data.

    Parameters
    ----------
    records : list of IOData
        Preprocessed estimation records (scheme ``holdout`` with several: the last one is
        held out).
    cfg : IdentifyConfig
        ``auto`` (candidates, scheme, holdout, budget_s, tolerance, max_order), ``nk`` (fixed
        delay), ``order`` (fixed subspace order), and the estimator options shared by the
        candidates (``max_iter``, ``tol``, ``init``, ``ridge``, ``block_rows``).
    progress : callable, optional
        ``progress(done, total)`` over the candidates.
    threads : int, optional
        BLAS threads of the search (None: 1, the fastest for its tall, thin factorisations).

    Returns
    -------
    Model
        The winner fitted on all the data, its own structure (``arx``, ``oe``, ``armax``,
        ``bj`` or ``ss``), with ``info["auto"]``: ``scheme``, ``rule``, ``holdout`` (what was
        fitted and scored), ``delay``, ``budget_s``, ``elapsed_s``, ``candidates`` (rows:
        ``structure``, ``label``, ``orders``, ``n_params``, ``heldout_rms`` and
        ``heldout_fit`` per output (the RMS and fit % of the scored part: the estimation data
        itself under ``penalised``), ``score`` (the scheme's, with its penalty), ``time_s``,
        ``status`` (``ok``, ``failed``, ``excluded``, ``skipped``, ``summary``), ``note``,
        ``selected``),
        ``chosen`` (the winner's label) and ``reason``.

    Raises
    ------
    EstimationError
        No candidate could be estimated and refitted.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=max(1, int(threads or 1)), user_api="blas"):
        return _search(records, cfg, progress, threads)


def _search(records: list[IOData], cfg: IdentifyConfig, progress, threads) -> Model:
    auto = cfg.auto
    families = list(auto.candidates or AUTO_CANDIDATES)
    if not families:
        raise ConfigError("identify.auto.candidates is empty", hint="name at least one family")
    t0 = time.perf_counter()
    est = _Estimate(threads)
    split = make_split(records, auto.holdout, auto.scheme)
    nu = records[0].u.shape[1]
    delay, delay_source = _delays(split.est, cfg, nu)
    rows: list[dict] = []
    deadline = t0 + auto.budget_s

    def over() -> bool:
        return time.perf_counter() > deadline

    def tick(*_args) -> None:
        if over():
            raise _OutOfTime

    best_arx_na = None
    pem_delay = delay
    if "arx" in families:
        arx_rows, best_arx_na, best_arx_nk = _arx_candidates(split, cfg, delay)
        rows += arx_rows
        if best_arx_nk is not None and cfg.nk is None:
            # The grid's choice of the delay (it tries the estimate and its neighbours) can
            # differ from the impulse response's: the PEM families are tried at both (robot
            # arm: the impulse response says 1, the ARX grid 0, and OE
            # at nk = 0 is the sweep's best model).
            pem_delay = best_arx_nk
    # MOESP also gives the PEM candidates their order, so it runs (but cannot win) when only
    # PEM families are candidates.
    pem = [f for f in families if f in ("oe", "armax", "bj")]
    n0 = cfg.order
    if "moesp" in families or (pem and n0 is None):
        probe = [_run("moesp", {"order": cfg.order}, split, cfg, est, tick, over)]
        n0 = probe[0]["orders"].get("order") or n0
        if n0 is not None and n0 > auto.max_order and cfg.order is None:
            # The singular values' gap can sit far above a useful order on short records.
            probe.append(_run("moesp", {"order": auto.max_order}, split, cfg, est, tick, over))
            probe[-1]["note"] = probe[-1]["note"] or "order capped at identify.auto.max_order"
        for row in probe:
            if "moesp" not in families and row["status"] == "ok":
                _mark(row, "excluded", "not a candidate: order probe for PEM only")
        rows += probe
    if n0 is None:
        n0 = best_arx_na or DEFAULT_ORDER
    n0 = max(1, min(n0, auto.max_order))
    delays = [pem_delay] if pem_delay == delay else [pem_delay, delay]
    plan = _pem_plan(families, n0, delays, auto.max_order)
    for k, (fam, orders) in enumerate(plan):
        if progress is not None:
            progress(k, len(plan))
        rows.append(_run(fam, orders, split, cfg, est, tick, over))
    model, winner, reason = _choose_and_refit(
        rows, records, est, auto.tolerance, cfg.bootstrap, split.scheme
    )
    for r in rows:
        r.pop("_cfg", None)
        r.pop("_model", None)
        r["selected"] = r is winner
    model.info["auto"] = {
        "scheme": split.scheme,
        "rule": RULES[split.scheme].format(tol=auto.tolerance),
        "holdout": split.description,
        "delay": {
            "nk": delay[0] if len(delay) == 1 else delay,
            "source": delay_source,
            "pem_nk": pem_delay[0] if len(pem_delay) == 1 else pem_delay,
        },
        "budget_s": auto.budget_s,
        "elapsed_s": round(time.perf_counter() - t0, 3),
        "candidates": rows,
        "chosen": winner["label"],
        "reason": reason,
    }
    return model


# -- delays and candidate plans ------------------------------------------------------------------


def _delays(est: list[IOData], cfg: IdentifyConfig, nu: int) -> tuple[list[int], str]:
    if cfg.nk is not None:
        return per_input(cfg.nk, nu, FALLBACK_DELAY, "nk"), "identify.nk"
    from sysdiag.identify.order import estimate_delay

    out, source = [], "impulse response (estimate_delay)"
    for j in range(nu):
        try:
            out.append(estimate_delay(est, input=j))
        except EstimationError:
            out.append(FALLBACK_DELAY)
            source = f"impulse response; no significant coefficient: nk = {FALLBACK_DELAY}"
    return out, source


def _pem_plan(families: list[str], n0: int, delays: list[list[int]], max_order: int) -> list:
    """``(family, orders)`` of the PEM candidates: family by family (OE, ARMAX, BJ), each over
    the orders around `n0` and, at each order, the delay vectors in `delays`' order."""
    orders = [n for n in (n0, n0 + 1, n0 - 1, n0 + 2, n0 - 2) if 1 <= n <= max_order]
    orders = orders[:PEM_ORDERS]
    plan = []
    for fam in ("oe", "armax", "bj"):
        if fam not in families:
            continue
        for n in orders:
            plan += [(fam, _pem_orders(fam, n, nk)) for nk in delays]
    return plan


def _pem_orders(fam: str, n: int, nk: list[int]) -> dict:
    # A delay of 0 means a biproper transfer: one more numerator coefficient.
    nb = [n + 1 if k == 0 else n for k in nk]
    nb_v = nb[0] if len(set(nb)) == 1 else nb
    nk_v = nk[0] if len(set(nk)) == 1 else list(nk)
    nf_v = n if len(nk) == 1 else [n] * len(nk)
    return {
        "oe": {"nb": nb_v, "nf": nf_v, "nk": nk_v},
        "armax": {"na": n, "nb": nb_v, "nc": n, "nk": nk_v},
        "bj": {"nb": nb_v, "nc": n, "nd": n, "nf": nf_v, "nk": nk_v},
    }[fam]


def _candidate_cfg(cfg: IdentifyConfig, fam: str, orders: dict) -> IdentifyConfig:
    base = {k: None for k in ("na", "nb", "nc", "nd", "nf", "order")}
    base.update(orders)
    # Candidates need no covariance (a subspace one costs a bootstrap): only the refit gets it.
    return cfg.model_copy(update={"structure": fam, "grid": None, "bootstrap": 0, **base})


# -- estimating one candidate ---------------------------------------------------------------------


class _Estimate:
    """The estimator of a candidate family, with the BLAS threads of the search."""

    def __init__(self, threads: int | None):
        self.threads = threads

    def __call__(self, fam: str, records: list[IOData], c: IdentifyConfig, tick=None) -> Model:
        if fam == "arx":
            return fit_arx(records, c)
        if fam == "moesp":
            from sysdiag.identify.subspace.estimators import fit_subspace

            return fit_subspace(records, c, progress=tick)
        from sysdiag.identify.pem.estimator import fit_pem

        return fit_pem(records, c, progress=tick, threads=self.threads)


def _run(fam: str, orders: dict, split: Split, cfg: IdentifyConfig, est, tick, over) -> dict:
    c = _candidate_cfg(cfg, fam, orders)
    row = {"structure": fam, "orders": dict(orders), "label": model_label(fam, orders), "_cfg": c}
    if over():
        return _mark(row, "skipped", "time budget spent before it started", 0.0)
    t = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            model = est(fam, split.est, c, tick)
    except _OutOfTime:
        return _mark(row, "skipped", "stopped: time budget spent", time.perf_counter() - t)
    except (SysdiagError, np.linalg.LinAlgError, ValueError, FloatingPointError) as exc:
        return _mark(row, "failed", _first_line(exc), time.perf_counter() - t)
    if fam == "moesp":
        row["orders"] = {"order": int(model.ss.A.shape[0])}
        row["label"] = model_label(fam, row["orders"])
        row["_cfg"] = c.model_copy(update={"order": row["orders"]["order"]})
    _assess(row, model, split)
    if split.penalised and fam in KEPT_FAMILIES and row["status"] == "ok":
        row["_model"] = model
    row["time_s"] = time.perf_counter() - t
    return row


def _assess(row: dict, model: Model, split: Split) -> None:
    """Fill the scores of a fitted candidate, or exclude it with a note."""
    row["n_params"] = int(model.fit.get("n_params") or model.parameter_vector().size)
    radius = pole_radius(model)
    if not radius < STABLE_RADIUS:
        _mark(row, "excluded", f"unstable model (largest pole radius {radius:.4g})")
        return
    rms, fit, score = score_model(model, split, row["n_params"])
    if not math.isfinite(score):
        _mark(row, "excluded", "simulation is not finite, or too many parameters")
        return
    # A search that stopped early (stalled, max_iter) is scored as it stopped: its error is
    # what counts here; only the model kept (the refit of a winner) has to converge.
    note = (
        ""
        if model.info.get("converged", True)
        else (f"not converged on the estimation data ({model.info.get('stop_reason')})")
    )
    row.update(heldout_rms=rms, heldout_fit=fit, score=score, status="ok", note=note)


def _mark(row: dict, status: str, note: str, seconds: float | None = None) -> dict:
    row.update(status=status, note=note, score=None, heldout_rms=None, heldout_fit=None)
    row.setdefault("n_params", None)
    if seconds is not None:
        row["time_s"] = seconds
    return row


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


# -- the ARX grid ---------------------------------------------------------------------------------


def _arx_candidates(split: Split, cfg: IdentifyConfig, delay: list[int]):
    """Every ARX of the grid scored by the split; the best few as rows, plus a summary."""
    t = time.perf_counter()
    max_o = 2 * cfg.auto.max_order
    na_vals = nb_vals = list(range(1, max_o + 1))
    nu, ny = split.est[0].u.shape[1], split.est[0].y.shape[1]
    shifts = {tuple(max(d + o, 0) for d in delay) for o in (-1, 0, 1)}
    nk_sets = sorted(shifts | {(FALLBACK_DELAY,) * nu})
    n_start = max(max_lag(max_o, [max_o] * nu, list(nk)) for nk in nk_sets)
    scored, n_fit, n_bad = [], 0, 0
    for nk in nk_sets:
        try:
            per_out = [
                arx_qr_grid(output_records(split.est, i), na_vals, nb_vals, list(nk),
                            n_start=n_start, ridge=cfg.ridge)
                for i in range(ny)
            ]  # fmt: skip
        except SysdiagError:
            continue
        for c, cand in enumerate(per_out[0]):
            n_fit += 1
            if not all(out[c]["full_rank"] for out in per_out):
                n_bad += 1
                continue
            blocks = [block_from_theta(out[c]["theta"], out[c]["na"], [out[c]["nb"]] * nu, nk)
                      for out in per_out]  # fmt: skip
            model = _arx_model(split.est[0], blocks)
            if not pole_radius(model) < STABLE_RADIUS:
                n_bad += 1
                continue
            rms, fit, score = score_model(model, split, cand["n_params"] * ny)
            if not math.isfinite(score):
                n_bad += 1
                continue
            orders = {"na": cand["na"], "nb": cand["nb"], "nk": nk[0] if nu == 1 else list(nk)}
            scored.append((score, cand["n_params"] * ny, orders, rms, fit))
    elapsed = time.perf_counter() - t
    scored.sort(key=lambda s: (s[0], s[1]))
    listed = scored[:ARX_LISTED]
    # ARX(2,2,1), the old default, stays in the table as the reference the choice must beat.
    ref = [
        s for s in scored if (s[2]["na"], s[2]["nb"], s[2]["nk"]) in ((2, 2, 1), (2, 2, [1] * nu))
    ]
    rows = [_arx_row(cfg, *s) for s in listed]
    rows += [_arx_row(cfg, *s, note="reference") for s in ref[:1] if s not in listed]
    nk_text = ", ".join(str(nk[0] if nu == 1 else list(nk)) for nk in nk_sets)
    summary = _mark({"structure": "arx", "orders": None}, "summary", "", elapsed)
    summary["label"] = f"ARX grid na, nb 1-{max_o}, nk {nk_text}"
    summary["note"] = (
        f"{n_fit} fitted, {n_bad} rank-deficient or unstable, best {len(listed)} listed"
    )
    rows.append(summary)
    best_na = scored[0][2]["na"] if scored else None
    best_nk = None
    if scored:
        nk_best = scored[0][2]["nk"]
        best_nk = list(nk_best) if isinstance(nk_best, list) else [nk_best] * nu
    return rows, best_na, best_nk


def _arx_row(cfg, score, d, orders, rms, fit, note: str = "") -> dict:
    return {
        "structure": "arx", "orders": orders, "label": model_label("arx", orders),
        "n_params": d, "heldout_rms": rms, "heldout_fit": fit, "score": score, "time_s": None,
        "status": "ok", "note": note, "_cfg": _candidate_cfg(cfg, "arx", orders),
    }  # fmt: skip


def _arx_model(first: IOData, blocks) -> Model:
    return Model(
        structure="arx", ts=float(first.ts), inputs=list(first.inputs),
        outputs=list(first.outputs), poly=list(blocks),
    )  # fmt: skip


# -- choice and refit -----------------------------------------------------------------------------


def _ranked(rows: list[dict], tol: float) -> list[tuple[dict, dict]]:
    """Eligible candidates in the order of the rule (the winner first), each with the best of
    the candidates left when it was ranked (its tolerance band's reference)."""
    ok = [r for r in rows if r["status"] == "ok"]
    out = []
    while ok:
        best = min(ok, key=lambda r: r["score"])
        near = [r for r in ok if r["score"] <= best["score"] * (1 + tol)]
        pick = min(near, key=lambda r: (r["n_params"], r["score"]))
        out.append((pick, best))
        ok.remove(pick)
    return out


def _choose_and_refit(rows, records, est, tol, bootstrap: int, scheme: str):
    ranked = _ranked(rows, tol)
    if not ranked:
        notes = "; ".join(f"{r['label']}: {r['note']}" for r in rows if r["note"])
        raise EstimationError(
            f"automatic mode: no candidate model could be estimated ({notes})",
            hint="name a structure and orders (--structure ...), or widen identify.auto",
        )
    name = SCORE_NAMES[scheme]
    for k, (row, ref) in enumerate(ranked):
        model = row.get("_model")
        if model is None:
            try:
                with np.errstate(all="ignore"):
                    refit_cfg = row["_cfg"].model_copy(update={"bootstrap": bootstrap})
                    model = est(row["structure"], records, refit_cfg)
            except (SysdiagError, np.linalg.LinAlgError, ValueError) as exc:
                row["note"] = f"refit on all the data failed: {_first_line(exc)}"
                continue
        if not model.info.get("converged", True):
            what = "fit" if row.get("_model") is not None else "refit"
            row["note"] = f"{what} on all the data did not converge: not chosen"
            continue
        left = " of the candidates left" if k else ""
        if row is ref:
            reason = f"best {name}{left} ({row['score']:.4g})"
        else:
            reason = (
                f"fewest parameters ({row['n_params']}) within {tol:.0%} of the best {name}"
                f"{left} ({ref['label']}: {ref['score']:.4g}; this one {row['score']:.4g})"
            )
        return model, row, reason
    raise EstimationError(
        "automatic mode: no candidate could be refitted on all the data",
        hint="name a structure and orders (--structure ...)",
    )
