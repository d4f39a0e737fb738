"""Scoring for the automatic mode: the scheme's split, the free-run score and the labels.

Two schemes (``identify.auto.scheme``):

``penalised`` (the default)
    Every candidate is fitted on all the data and simulated over every record from rest; its
    score is the free-run NRMSE times ``exp(d ln(N) / (2 N))`` (``N`` scored samples, ``d``
    parameters per output): BIC, ``N ln(V) + d ln(N)``, on the NRMSE's scale, the criterion
    the PEM order search uses too. On the shared real recordings this was the only scheme tried
    whose choice was within 5 % of the best model of a manual sweep on the robot arm: its
    input is a sine sweep, so any held-out part holds frequencies its estimation part never
    saw (the offline experiment of issue 14, benchmarks/README.md, "Real-data sweep"); BIC's
    penalty rather than FPE's also chose within 5 % on the dryer, and no worse elsewhere.
``holdout``
    The last ``auto.holdout`` of a single record (the last record of several) is held out,
    every candidate is fitted on the rest and scored by its free-run NRMSE on the held-out
    part; the winner is refitted on all the data.
"""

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
#: A candidate with more parameters per output than this share of the scored samples is not
#: scored (its fit to the data it is scored on then says little about new data).
MAX_PARAM_SHARE = 0.25
#: Validation schemes, the default first.
SCHEMES = ("penalised", "holdout")
#: Order keys in the order a label prints them.
LABEL_KEYS = ("na", "nb", "nc", "nd", "nf", "nk", "order")


@dataclass(frozen=True)
class Split:
    """Estimation records and scored ``(record, first scored sample)`` pairs.

    ``first`` None: the record is simulated from rest and scored after the model's transient.
    ``penalised``: the scored records are the estimation records themselves (the candidates'
    fits are the final models, and the score carries the size penalty).
    """

    est: list[IOData]
    val: list[tuple[IOData, int | None]]
    description: str
    scheme: str = "holdout"

    @property
    def penalised(self) -> bool:
        """True when the candidates are fitted on all the data and scored with a penalty."""
        return self.scheme == "penalised"


def make_split(records: list[IOData], holdout: float, scheme: str = "holdout") -> Split:
    """The records a candidate is fitted on and scored on, by ``scheme`` (see the module).

    ``penalised``: all records, each scored from its first sample. ``holdout``: the last
    record held out when there are several, else the last `holdout` of the one.

    Raises
    ------
    EstimationError
        ``penalised``: fewer than ``2 MIN_ESTIMATION_SAMPLES`` samples in all. ``holdout``: a
        single record too short to keep ``MIN_ESTIMATION_SAMPLES`` for estimation and hold out
        at least as many.
    """
    if scheme not in SCHEMES:
        raise ValueError(f"unknown scheme {scheme!r}")
    if scheme == "penalised":
        n = sum(r.n_samples for r in records)
        if n < 2 * MIN_ESTIMATION_SAMPLES:
            raise EstimationError(
                f"automatic mode: {n} samples are too few to choose a model "
                f"(at least {2 * MIN_ESTIMATION_SAMPLES})",
                hint="use a longer record, or name a structure and orders (--structure ...)",
            )
        return Split(
            list(records),
            [(r, 0) for r in records],
            "penalised: fitted on all the data, scored by the free-run NRMSE over "
            f"{'every record' if len(records) > 1 else 'the record'} times the BIC factor",
            scheme,
        )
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


def score_model(
    model: Model, split: Split, n_params: int | None = None
) -> tuple[list[float], list[float], float]:
    """Free-run RMS and fit (percent) per output on the scored part, and the score.

    A record is simulated from its start and scored from ``first`` (a split record: from the
    cut, so that the held-out part starts from the true state); a held-out record is simulated
    from rest and scored after the model's transient (at most ``MAX_TRANSIENT_SHARE`` of it).
    With the ``penalised`` scheme the score is each output's NRMSE times
    ``exp(d ln(N) / (2 N))``, ``d = n_params / ny`` (``inf`` when ``d`` exceeds
    ``MAX_PARAM_SHARE N``).

    Parameters
    ----------
    model : Model
        The candidate.
    split : Split
        From :func:`make_split`.
    n_params : int, optional
        The candidate's parameter count over all outputs (default: the model's ``n_params``
        or parameter vector size); used by the penalty only.

    Returns
    -------
    rms : list of float
        ``sqrt(mean((y - y_sim)^2))`` per output.
    fit : list of float
        ``100 (1 - NRMSE)`` per output.
    score : float
        Mean (penalised) NRMSE over outputs (``inf`` when the simulation is not finite).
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
    score = float(np.mean(nrmse * _penalty(model, split, e.shape, n_params)))
    if not np.isfinite(score):
        score = float("inf")
    return rms.tolist(), (100.0 * (1.0 - nrmse)).tolist(), score


def _penalty(model: Model, split: Split, shape: tuple[int, int], n_params: int | None) -> float:
    """The BIC factor ``exp(d ln(N) / (2 N))`` of the penalised scheme (1 otherwise)."""
    if not split.penalised:
        return 1.0
    if n_params is None:
        n_params = int(model.fit.get("n_params") or model.parameter_vector().size)
    n, ny = shape
    d = n_params / ny
    if d > MAX_PARAM_SHARE * n:
        return float("inf")
    return float(np.exp(d * np.log(n) / (2 * n)))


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
