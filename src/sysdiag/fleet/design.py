"""A simulated fleet: units with their own m, k, c and a few injected faults of known size.

:func:`design_fleet` draws, from one seed, each unit's mass, stiffness and damping around the
config's plant (relative spread ``spread``, clipped at three spreads), the seeds of its
records, and which units get a fault: kinds taken in turn from :data:`FAULT_MENU`, sizes
uniform in the menu's range, on a test day drawn among the unit's new records (the fault is
present from that day on). The truth each unit's diagnosis is checked against is in its
:class:`UnitDesign`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Injected faults: kind, the fault's size field, range of the size (relative change, or
#: fraction of the output RMS for a bias). Sizes are several times what diagnose resolves on a
#: 20 s record at 30 dB, so that a missed fault would be a defect, not bad luck.
FAULT_MENU = (
    ("stiffness", "change", (-0.05, -0.02)),
    ("mass", "change", (0.02, 0.05)),
    ("damping", "change", (0.3, 0.6)),
    ("sensor_bias", "value_rms_fraction", (0.04, 0.08)),
    ("sensor_gain", "change", (-0.06, -0.03)),
)
#: The kinds a diagnosis may name for an injected fault: one sensor cannot tell a sensor gain
#: from an actuator gain.
ACCEPTED_KINDS = {
    "stiffness": ("stiffness",),
    "mass": ("mass",),
    "damping": ("damping",),
    "sensor_bias": ("sensor_bias",),
    "sensor_gain": ("sensor_gain", "sensor_or_actuator_gain"),
    "actuator_gain": ("actuator_gain", "sensor_or_actuator_gain"),
}
#: Confidence level of the size intervals that a fleet diagnosis reports.
INTERVAL_LEVEL = 0.95
#: Spreads are clipped at this many standard deviations (no negative mass).
CLIP_SIGMAS = 3.0


@dataclass(frozen=True)
class UnitDesign:
    """One simulated unit.

    Attributes
    ----------
    unit : str
        Its id (``n001`` ...).
    m, k, c : float
        Its plant.
    baseline_seed : int
        Seed of the healthy baseline record.
    record_seeds : tuple of int
        Seeds of the new records (test days), in order.
    fault : dict or None
        The injected fault as the config's ``acquire.faults`` entry.
    fault_day : int or None
        Index of the first new record with the fault (the later ones have it too).
    truth_percent : float or None
        The fault's size as diagnose reports it (percent change, or percent of the output RMS).
    """

    unit: str
    m: float
    k: float
    c: float
    baseline_seed: int
    record_seeds: tuple[int, ...]
    fault: dict | None = None
    fault_day: int | None = None
    truth_percent: float | None = None

    @property
    def fault_kind(self) -> str:
        """The injected fault's kind ('' for a healthy unit)."""
        return self.fault["kind"] if self.fault else ""

    def faults_on(self, day: int) -> list[dict]:
        """The ``acquire.faults`` list of new record ``day``."""
        if self.fault is None or day < (self.fault_day or 0):
            return []
        return [self.fault]


def design_fleet(
    n_units: int,
    n_faults: int,
    m: float,
    k: float,
    c: float,
    days: int = 1,
    spread: float = 0.05,
    seed: int = 1,
) -> list[UnitDesign]:
    """Draw a fleet of ``n_units`` SDOF units, ``n_faults`` of them with an injected fault.

    Parameters
    ----------
    n_units : int
        Units, at least 1.
    n_faults : int
        Faulty units, ``0 <= n_faults <= n_units``.
    m, k, c : float
        The nominal plant.
    days : int
        New records (test days) per unit.
    spread : float
        Relative standard deviation of each unit's m, k and c about the nominal.
    seed : int
        Seed of every draw.

    Returns
    -------
    list of UnitDesign

    Raises
    ------
    ValueError
        Counts out of range.
    """
    if n_units < 1 or not 0 <= n_faults <= n_units or days < 1:
        raise ValueError("need n_units >= 1, 0 <= n_faults <= n_units and days >= 1")
    rng = np.random.default_rng(seed)
    width = len(str(n_units))
    factors = 1.0 + spread * np.clip(rng.standard_normal((n_units, 3)), -CLIP_SIGMAS, CLIP_SIGMAS)
    seeds = rng.choice(2**31 - 1, size=(n_units, 1 + days), replace=False) + 1
    faulty = sorted(rng.choice(n_units, size=n_faults, replace=False).tolist())
    faults: dict[int, tuple[dict, int, float]] = {}
    for j, i in enumerate(faulty):
        kind, key, (low, high) = FAULT_MENU[j % len(FAULT_MENU)]
        size = float(np.round(rng.uniform(low, high), 4))
        fault = {"kind": kind, key: size}
        faults[i] = (fault, int(rng.integers(0, days)), 100.0 * size)
    units = []
    for i in range(n_units):
        fm, fk, fc = factors[i]
        fault, day, truth = faults.get(i, (None, None, None))
        units.append(
            UnitDesign(
                unit=f"n{i + 1:0{width}d}",
                m=float(np.round(m * fm, 6)),
                k=float(np.round(k * fk, 3)),
                c=float(np.round(c * fc, 5)),
                baseline_seed=int(seeds[i, 0]),
                record_seeds=tuple(int(s) for s in seeds[i, 1:]),
                fault=fault,
                fault_day=day,
                truth_percent=truth,
            )
        )
    return units


def score_fleet(rows: list[dict], truth: dict[str, dict], level: float = 0.01) -> dict:
    """Check a fleet diagnosis against a simulated fleet's truth.

    Parameters
    ----------
    rows : list of dict
        The fleet table's rows (``unit``, ``record``, ``verdict``, ``fault_kind``,
        ``ci_low``, ``ci_high``, ``false_alarm_rate``).
    truth : dict
        Unit -> truth row (``fault_kind``, ``accepted_kinds``, ``truth_percent``,
        ``fault_records``: the records with the fault, as the manifest names them), as
        :func:`sysdiag.pipeline.fleet.read_truth` reads it.
    level : float
        Chance level of the bound on false alarms.

    Returns
    -------
    dict
        ``faulty_records`` (records with an injected fault), ``found`` (diagnosed faulty),
        ``right_kind``, ``covered`` (the interval holds the truth), ``coverage``
        (``covered / faulty_records``), ``healthy_records``, ``false_alarms``,
        ``false_alarm_bound`` (binomial at ``level``), ``errors``, ``missed`` and ``wrong``
        (unit/record lists), ``interval_misses`` (intervals of rightly named faults that miss
        the truth) and ``interval_miss_bound`` (the misses that chance exceeds with probability
        ``level`` when the intervals cover with probability :data:`INTERVAL_LEVEL`), ``ok``
        (every fault found with the right kind, interval misses and false alarms within their
        binomial bounds, no error).

    Notes
    -----
    The intervals are checked as the false alarms are, against a binomial bound, not by
    ``coverage >= 0.95``: intervals that cover with probability exactly 0.95 give 18 or fewer
    of 20 in 26 % of fleets (``1 - P(19) - P(20)``), so a fixed 95 % line would fail a
    calibrated estimator one run in four. ``coverage`` is reported beside the bound.
    """
    from sysdiag.fleet.stats import chance_alarm_bound

    faulty = healthy = found = right = covered = false_alarms = errors = 0
    missed, wrong = [], []
    rates = []
    for row in rows:
        t = truth.get(row["unit"], {})
        if row["verdict"] == "error":
            errors += 1
            continue
        rates.append(row.get("false_alarm_rate") or 0.0)
        if row["record"] in t.get("fault_records", ()):
            faulty += 1
            if row["verdict"] != "fault":
                missed.append(f"{row['unit']} {row['record']}")
                continue
            found += 1
            if row["fault_kind"] not in t["accepted_kinds"]:
                wrong.append(f"{row['unit']} {row['record']}: {row['fault_kind']}")
                continue
            right += 1
            low, high, value = row.get("ci_low"), row.get("ci_high"), t["truth_percent"]
            if low is not None and high is not None and low <= value <= high:
                covered += 1
        else:
            healthy += 1
            false_alarms += row["verdict"] == "fault"
    alpha = sum(rates) / len(rates) if rates else 0.0
    bound = chance_alarm_bound(healthy, alpha, level) if healthy else 0
    coverage = covered / faulty if faulty else 1.0
    misses = right - covered
    miss_bound = chance_alarm_bound(right, 1.0 - INTERVAL_LEVEL, level) if right else 0
    return {
        "faulty_records": faulty,
        "found": found,
        "right_kind": right,
        "covered": covered,
        "coverage": coverage,
        "healthy_records": healthy,
        "false_alarms": false_alarms,
        "false_alarm_bound": bound,
        "errors": errors,
        "missed": missed,
        "wrong": wrong,
        "interval_misses": misses,
        "interval_miss_bound": miss_bound,
        "ok": right == faulty and misses <= miss_bound and false_alarms <= bound and not errors,
    }
