"""Fleet-level statistics: chance alarms for the fleet size, fleet-wide rates, ranking.

Each record's verdict keeps its own false-alarm rate ``alpha`` (diagnose's
``false_alarm_rate``). Over ``n`` healthy records the number of false alarms is then
binomial ``(n, alpha)``: ``n alpha`` are expected by chance, and more than
:func:`chance_alarm_bound` happen with probability at most ``level``. A fleet-wide rate is
offered on top of that, from each record's p-value (:func:`record_p_value`):

* ``sidak``: a record alarms fleet-wide when its p-value is below ``1 - (1 - alpha)^(1/n)``,
  so that the whole fleet raises a false alarm with probability ``alpha`` (family-wise);
* ``bh``: Benjamini-Hochberg at ``alpha``, so that at most a fraction ``alpha`` of the
  fleet-wide alarms are false on average (false discovery rate).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from sysdiag.stats.multiple import alpha_split

#: Fleet-wide corrections: none (each record at its own rate), Sidak, Benjamini-Hochberg.
CORRECTIONS = ("none", "sidak", "bh")
#: Probability with which chance exceeds the reported bound on false alarms.
CHANCE_LEVEL = 0.01


def record_p_value(detectors: Mapping[str, Mapping], alpha_per_detector: float) -> float:
    """One record's p-value from its voting detectors (Sidak over the detectors).

    The verdict alarms when any of ``m`` voting detectors has ``p < alpha_per_detector``; with
    the split ``alpha_per_detector = 1 - (1 - alpha)^(1/m)`` that is
    ``1 - (1 - min p)^m < alpha``, so this value is the record's p-value at the verdict's
    level. A detector that alarmed without a p-value (its null is known only at the threshold)
    counts as ``alpha_per_detector``.

    Parameters
    ----------
    detectors : mapping
        The diagnosis artifact's ``detectors`` of one dataset (``p_value``, ``alarm``,
        ``votes``).
    alpha_per_detector : float
        The rate each voting detector was given.

    Returns
    -------
    float
        In [0, 1]; 1 when no detector votes.
    """
    ps = []
    for d in detectors.values():
        if not d.get("votes", True):
            continue
        p = d.get("p_value")
        if p is None:
            p = alpha_per_detector if d.get("alarm") else 1.0
        ps.append(min(max(float(p), 0.0), 1.0))
    if not ps:
        return 1.0
    # 1 - (1 - p)^m without losing a tiny p to rounding
    return float(-math.expm1(len(ps) * math.log1p(-min(ps)))) if min(ps) < 1 else 1.0


def expected_chance_alarms(n: int, alpha: float) -> float:
    """Alarms expected by chance among ``n`` healthy records at rate ``alpha``: ``n alpha``."""
    return float(n) * float(alpha)


def chance_alarm_bound(n: int, alpha: float, level: float = CHANCE_LEVEL) -> int:
    """The number of false alarms among ``n`` healthy records that chance exceeds with
    probability at most ``level``: the smallest ``k`` with ``P(X > k) <= level`` for
    ``X ~ Binomial(n, alpha)``."""
    from scipy.stats import binom

    if n <= 0:
        return 0
    return int(binom.isf(level, int(n), float(alpha)))


def benjamini_hochberg(p_values: Sequence[float], alpha: float) -> list[bool]:
    """Benjamini-Hochberg step-up: which hypotheses are rejected at false discovery rate
    ``alpha``.

    Parameters
    ----------
    p_values : sequence of float
    alpha : float

    Returns
    -------
    list of bool
        In the order of ``p_values``.
    """
    n = len(p_values)
    order = sorted(range(n), key=lambda i: p_values[i])
    k_max = 0
    for rank, i in enumerate(order, 1):
        if p_values[i] <= alpha * rank / n:
            k_max = rank
    rejected = [False] * n
    for i in order[:k_max]:
        rejected[i] = True
    return rejected


def fleet_alarms(p_values: Sequence[float], alpha: float, correction: str) -> list[bool]:
    """Fleet-wide alarms of records with ``p_values`` (``correction`` one of
    :data:`CORRECTIONS`; ``none`` is each record at ``alpha``)."""
    if correction == "none":
        return [p < alpha for p in p_values]
    if correction == "sidak":
        per = alpha_split(alpha, len(p_values), "sidak")
        return [p < per for p in p_values]
    if correction == "bh":
        return benjamini_hochberg(p_values, alpha)
    raise ValueError(f"unknown correction {correction!r}; expected one of {CORRECTIONS}")


def change_size(row: Mapping) -> tuple[float, float]:
    """Ranking key of a record: the size of its change, largest first.

    The primary fault's ``|change_percent|``, then how far its statistic is over the
    threshold (for faults without a relative size, e.g. a new mode).
    """
    size = row.get("change_percent")
    ratio = row.get("statistic_ratio")
    return (
        abs(size) if size is not None and math.isfinite(size) else -1.0,
        ratio if ratio is not None and math.isfinite(ratio) else 0.0,
    )


def rank_by_change(rows: Sequence[Mapping]) -> list[Mapping]:
    """The faulty rows, largest change first (ties by unit and record, for a stable order)."""
    faulty = [r for r in rows if r.get("verdict") == "fault"]
    return sorted(faulty, key=lambda r: (*(-v for v in change_size(r)), r["unit"], r["record"]))


def fleet_statistics(rows: Sequence[Mapping], correction: str = "none") -> dict:
    """The fleet summary's statistics block.

    Parameters
    ----------
    rows : sequence of mapping
        The fleet table's rows (``verdict``, ``p_value``, ``false_alarm_rate``, ``unit``,
        ``record``, ``change_percent`` ...); error rows are counted but not tested.
    correction : str
        One of :data:`CORRECTIONS`.

    Returns
    -------
    dict
        ``records``, ``units``, ``faults``, ``errors``, ``false_alarm_rate``,
        ``expected_chance_alarms``, ``chance_alarm_bound`` (at :data:`CHANCE_LEVEL`),
        ``correction``, ``fleet_alarms`` (one per row, in order: the row's alarm under the
        correction, None for an error row) and ``fleet_faults``.
    """
    tested = [i for i, r in enumerate(rows) if r.get("verdict") in ("healthy", "fault")]
    rates = [float(rows[i].get("false_alarm_rate") or 0.0) for i in tested]
    alpha = sum(rates) / len(rates) if rates else 0.0
    ps = [rows[i].get("p_value") for i in tested]
    ps = [1.0 if p is None else float(p) for p in ps]
    if correction == "none":
        flags = [rows[i]["verdict"] == "fault" for i in tested]
    else:
        flags = fleet_alarms(ps, alpha, correction)
    alarms: list[bool | None] = [None] * len(rows)
    for i, flag in zip(tested, flags, strict=True):
        alarms[i] = bool(flag)
    return {
        "records": len(rows),
        "units": len({r["unit"] for r in rows}),
        "faults": sum(r.get("verdict") == "fault" for r in rows),
        "errors": sum(r.get("verdict") == "error" for r in rows),
        "false_alarm_rate": alpha,
        "expected_chance_alarms": sum(rates),
        "chance_alarm_bound": chance_alarm_bound(len(tested), alpha) if tested else 0,
        "chance_level": CHANCE_LEVEL,
        "correction": correction,
        "fleet_alarms": alarms,
        "fleet_faults": sum(bool(a) for a in alarms),
    }
