"""The data objects of a diagnosis: detector results, isolated faults, per-dataset and overall.

They hold numbers only; the report strings, tables and plots are drawn from them. ``to_dict``
gives the JSON-ready form of the diagnosis artifact (the arrays kept for plotting in
``series`` are not part of it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any


def _num(x):
    """A float (None for None or a non-finite value), for the artifact."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


#: Interval widths (percent points) below which the report shows 2 and 3 decimals.
TWO_DECIMALS_BELOW, THREE_DECIMALS_BELOW = 0.2, 0.02


def _decimals(ci) -> int:
    """Decimals that keep an interval's bounds apart in the report."""
    if not ci or ci[0] is None or ci[1] is None:
        return 1
    width = abs(ci[1] - ci[0])
    return 3 if width < THREE_DECIMALS_BELOW else 2 if width < TWO_DECIMALS_BELOW else 1


@dataclass
class DetectorResult:
    """One detector's outcome on one dataset.

    Attributes
    ----------
    name : str
        ``variance``, ``mean``, ``whiteness``, ``cusum``, ``glr``, ``parameters``,
        ``physical`` or ``online``.
    statistic, threshold : float
        The test statistic and the threshold it is compared with (alarm when above).
    alarm : bool
        ``statistic > threshold``.
    alpha : float
        False-alarm rate the threshold is set for (this detector's share of the overall rate).
    p_value : float or None
        Probability under the healthy hypothesis of a statistic at least this large (None
        where the null distribution is only known in the tail).
    votes : bool
        Whether the detector takes part in the verdict (an advisory one is reported only).
    method : str
        How the threshold was set: the theoretical distribution, the Monte Carlo null, or
        the calibration.
    alarm_time, change_time : float or None
        Time-resolved detectors: the first time the statistic crossed the threshold and the
        estimated time of the change, in seconds from the record's start.
    details : dict
        Detector specific (estimates, degrees of freedom, per-output values ...).
    """

    name: str
    statistic: float
    threshold: float
    alarm: bool
    alpha: float
    p_value: float | None = None
    votes: bool = True
    method: str = ""
    alarm_time: float | None = None
    change_time: float | None = None
    details: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {
            "statistic": _num(self.statistic),
            "threshold": _num(self.threshold),
            "alarm": bool(self.alarm),
            "alpha": _num(self.alpha),
            "p_value": _num(self.p_value),
            "votes": bool(self.votes),
            "method": self.method,
            "alarm_time": _num(self.alarm_time),
            "change_time": _num(self.change_time),
            "details": self.details,
        }


@dataclass
class Fault:
    """An isolated and sized fault.

    Attributes
    ----------
    kind : str
        ``stiffness``, ``mass``, ``damping``, ``sensor_or_actuator_gain``, ``actuator_gain``,
        ``sensor_gain``, ``sensor_bias``, ``sensor_drift``, ``mode_shift``, ``new_mode``,
        ``noise_level`` or ``unexplained``.
    change_percent : float or None
        Relative size in percent (a bias: percent of the output's RMS).
    ci95 : list of float or None
        95 % interval of ``change_percent``.
    detector : str
        The detector whose alarm the fault explains.
    statistic, threshold : float
        That detector's statistic and threshold.
    confidence : float or None
        Relative likelihood of this class among the candidate signatures (0..1).
    value, value_ci95, unit : optional
        The size in physical units where it has one (a bias in output units, a drift per
        second, a mode's frequency in Hz).
    note : str
        What the class means (e.g. that one sensor cannot tell a sensor from an actuator
        gain).
    since : float or None
        Time from which the fault is present, when it appeared inside the record.
    """

    kind: str
    change_percent: float | None
    ci95: list[float] | None
    detector: str
    statistic: float
    threshold: float
    confidence: float | None = None
    value: float | None = None
    value_ci95: list[float] | None = None
    unit: str = ""
    note: str = ""
    since: float | None = None
    details: dict = field(default_factory=dict)

    def label(self) -> str:
        """``"stiffness -1.0 % (95 %: -1.1 to -0.9 %)"``-style description."""
        name = self.kind.replace("_", " ")
        dec = _decimals(self.ci95)
        if self.kind == "sensor_bias" and self.change_percent is not None:
            text = f"{name} {self.change_percent:+.{dec}f} % of the output RMS"
        elif self.change_percent is not None:
            text = f"{name} {self.change_percent:+.{dec}f} %"
        elif self.value is not None:
            text = f"{name} {self.value:.4g} {self.unit}".rstrip()
        else:
            text = name
        if self.ci95 is not None:
            text += f" (95 %: {self.ci95[0]:+.{dec}f} to {self.ci95[1]:+.{dec}f} %)"
        elif self.value_ci95 is not None:
            text += f" (95 %: {self.value_ci95[0]:.4g} to {self.value_ci95[1]:.4g} {self.unit})"
        if self.since is not None:
            text += f" from t = {self.since:.2f} s"
        return text

    def to_dict(self) -> dict:
        """JSON-ready form (the artifact's ``faults`` entries)."""
        return {
            "kind": self.kind,
            "change_percent": _num(self.change_percent),
            "ci95": None if self.ci95 is None else [_num(v) for v in self.ci95],
            "detector": self.detector,
            "statistic": _num(self.statistic),
            "threshold": _num(self.threshold),
            "confidence": _num(self.confidence),
            "value": _num(self.value),
            "value_ci95": None if self.value_ci95 is None else [_num(v) for v in self.value_ci95],
            "unit": self.unit,
            "note": self.note,
            "since": _num(self.since),
            "label": self.label(),
            "details": self.details,
        }


@dataclass
class DatasetDiagnosis:
    """The diagnosis of one dataset against the baseline.

    Attributes
    ----------
    source : str
        The dataset's name (its path for files).
    verdict : str
        ``"healthy"`` or ``"fault"``.
    detectors : dict of str to DetectorResult
        Every detector that ran, in run order.
    faults : list of Fault
        Isolated faults (empty when healthy).
    alpha_per_detector : float
        The false-alarm rate each voting detector was given.
    n_samples : int
        Samples of the record.
    info : dict
        Physical and modal parameters before and after, notes, the refit segment ...
    series : dict
        Arrays for the plots (residuals, CUSUM and GLR statistics, the online trajectory);
        not written to the artifact.
    """

    source: str
    verdict: str
    detectors: dict[str, DetectorResult]
    faults: list[Fault]
    alpha_per_detector: float
    n_samples: int
    info: dict = field(default_factory=dict)
    series: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def alarm_time(self) -> float | None:
        """Earliest alarm of the time-resolved voting detectors (None without one)."""
        times = [
            d.alarm_time
            for d in self.detectors.values()
            if d.alarm and d.votes and d.alarm_time is not None
        ]
        return min(times) if times else None

    def alarms(self) -> list[str]:
        """Names of the voting detectors that raised an alarm."""
        return [n for n, d in self.detectors.items() if d.alarm and d.votes]

    def to_dict(self) -> dict:
        """JSON-ready form (one entry of the artifact's ``datasets``)."""
        return {
            "dataset": self.source,
            "verdict": self.verdict,
            "faults": [f.to_dict() for f in self.faults],
            "alarms": self.alarms(),
            "alarm_time": _num(self.alarm_time),
            "alpha_per_detector": _num(self.alpha_per_detector),
            "n_samples": int(self.n_samples),
            "detectors": {n: d.to_dict() for n, d in self.detectors.items()},
            "info": self.info,
        }


@dataclass
class Diagnosis:
    """Several datasets diagnosed against one baseline; ``verdict`` is fault if any has one."""

    datasets: list[DatasetDiagnosis]
    false_alarm_rate: float
    baseline: dict = field(default_factory=dict)

    @property
    def verdict(self) -> str:
        """``"fault"`` when any dataset has a fault, else ``"healthy"``."""
        return "fault" if any(d.verdict == "fault" for d in self.datasets) else "healthy"

    def to_dict(self) -> dict:
        """The diagnosis artifact's content (without the envelope).

        ``faults`` lists every dataset's faults with a ``dataset`` key (one entry per dataset
        and fault); ``datasets`` has the full per-dataset results.
        """
        faults = []
        for d in self.datasets:
            for f in d.faults:
                faults.append({"dataset": d.source, **f.to_dict()})
        return {
            "verdict": self.verdict,
            "false_alarm_rate": _num(self.false_alarm_rate),
            "faults": faults,
            "datasets": [d.to_dict() for d in self.datasets],
            "baseline": self.baseline,
        }
