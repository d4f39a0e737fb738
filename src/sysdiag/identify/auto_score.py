"""Held-out scoring for the automatic mode: the split, the free-run score and the labels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import EstimationError
from sysdiag.model.simulate import simulate, transient_length
from sysdiag.model.types import Model

#: Fewest samples the estimation part of a split record keeps.
MIN_ESTIMATION_SAMPLES = 50
#: A held-out record's transient (simulated from rest) is dropped, at most this share of it.
MAX_TRANSIENT_SHARE = 0.5
#: Order keys in the order a label prints them.
LABEL_KEYS = ("na", "nb", "nc", "nd", "nf", "nk", "order")


@dataclass(frozen=True)
class Split:
    """Estimation records and held-out ``(record, first scored sample)`` pairs.

    ``first`` None: the record is simulated from rest and scored after the model's transient.
    """

    est: list[IOData]
    val: list[tuple[IOData, int | None]]
    description: str


def make_split(records: list[IOData], holdout: float) -> Split:
    """The last record held out when there are several, else the last `holdout` of the one.

    Raises
    ------
    EstimationError
        A single record too short to keep ``MIN_ESTIMATION_SAMPLES`` for estimation and hold
        out at least as many.
    """
    if len(records) > 1:
        n = records[-1].n_samples
        return Split(
            list(records[:-1]),
            [(records[-1], None)],
            f"record {len(records)} of {len(records)} ({n} samples) held out",
        )
    rec = records[0]
    n = rec.n_samples
    cut = n - int(round(holdout * n))
    if cut < MIN_ESTIMATION_SAMPLES or n - cut < MIN_ESTIMATION_SAMPLES:
        raise EstimationError(
            f"automatic mode: the record ({n} samples) is too short to hold out "
            f"{holdout:.0%} of it for the choice",
            hint="use a longer record, or name a structure and orders (--structure ...)",
        )
    return Split(
        [rec.select(0, cut)],
        [(rec, cut)],
        f"last {holdout:.0%} of the record held out (samples {cut}-{n - 1})",
    )


def score_model(model: Model, split: Split) -> tuple[list[float], list[float], float]:
    """Free-run RMS and fit (percent) per output on the held-out part, and the score.

    A split record is simulated from its start and scored from the cut (the held-out part then
    starts from the true state); a held-out record is simulated from rest and scored after the
    model's transient (at most ``MAX_TRANSIENT_SHARE`` of it).

    Returns
    -------
    rms : list of float
        ``sqrt(mean((y - y_sim)^2))`` per output.
    fit : list of float
        ``100 (1 - NRMSE)`` per output.
    score : float
        Mean NRMSE over outputs (``inf`` when the simulation is not finite).
    """
    errs, ys = [], []
    with np.errstate(all="ignore"):
        for rec, first in split.val:
            n = rec.n_samples
            y_sim = simulate(model, rec.u)
            if first is None:
                first = min(
                    transient_length(model, n, predictor=False), int(MAX_TRANSIENT_SHARE * n)
                )
            errs.append(rec.y[first:] - y_sim[first:])
            ys.append(rec.y[first:])
        e, y = np.vstack(errs), np.vstack(ys)
        if not np.all(np.isfinite(e)):
            return [float("nan")] * e.shape[1], [float("nan")] * e.shape[1], float("inf")
        rms = np.sqrt(np.mean(e * e, axis=0))
        spread = np.linalg.norm(y - y.mean(axis=0), axis=0)
        nrmse = np.linalg.norm(e, axis=0) / np.where(spread > 0, spread, np.nan)
    score = float(np.mean(nrmse))
    if not np.isfinite(score):
        score = float("inf")
    return rms.tolist(), (100.0 * (1.0 - nrmse)).tolist(), score


def pole_radius(model: Model) -> float:
    """Largest pole magnitude of the deterministic part (roots of ``A F_j``, eigenvalues of A)."""
    if model.ss is not None:
        a = model.ss.A
        return float(np.max(np.abs(np.linalg.eigvals(a)))) if a.size else 0.0
    radius = 0.0
    for block in model.poly:
        for f in block.F:
            den = np.trim_zeros(np.convolve(block.A, f), "b")
            if den.size > 1:
                if not np.all(np.isfinite(den)):
                    return float("inf")
                radius = max(radius, float(np.max(np.abs(np.roots(den)))))
    return radius


def model_label(structure: str, orders: dict | None) -> str:
    """``"OE nb=2 nf=2 nk=1"``: the family and its orders as a person reads them."""
    name = "MOESP" if structure == "moesp" else structure.upper()
    if not orders:
        return name
    parts = []
    for key in LABEL_KEYS:
        v = orders.get(key)
        if v is None:
            continue
        text = ",".join(str(x) for x in v) if isinstance(v, list | tuple) else str(v)
        parts.append(f"{'n' if key == 'order' else key}={text}")
    return " ".join([name, *parts])
