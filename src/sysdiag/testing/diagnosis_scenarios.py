"""Monte Carlo scenarios of the diagnosis: false-alarm, detection, isolation and coverage rates.

The nozzle of configs/nozzle.yaml (the ICCMS 2012 paper's spring-mass-damper, ``m = 2`` kg,
``k = 6000`` N/m, ``c = 5`` N s/m, a random force of 10 N std, an accelerometer at 30 dB SNR,
500 Hz) and the twin rotor of configs/trms.yaml (the Proc IMechE 2002 paper's fourth-order
model, eq. 11, PRBS at 0.2 V, ARMAX noise at 20 dB, 300 samples; and its 30 s 3211 and doublet
validation records, designed inputs with long constant stretches, with a new start, amplitude
and clock or width each run). Every run draws a new input
and noise realisation; by default it also identifies a new baseline (OE ``nb=3, nf=2, nk=0``
for the nozzle, ARMAX(4,4,1,1) for the twin rotor) on its own healthy record, so that the rates
are those of the method and not of one lucky or unlucky baseline (``fixed_baseline=True``
keeps one baseline for all runs: the rates are then conditional on it).

Test and benchmark support, not public API: used by ``tests/unit/test_diagnosis*.py`` and
``benchmarks/diagnose_scenarios.py`` only. Nothing in the package imports it (the import-linter
layers put :mod:`sysdiag.testing` beside :mod:`sysdiag.pipeline`, above every core package),
and its names and defaults may change with the tests.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import numpy as np

from sysdiag.data import Channel, IOData
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.diagnose import diagnose
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.registry import fit
from sysdiag.model.types import Model

NOZZLE_PLANT = {"type": "sdof", "m": 2.0, "k": 6000.0, "c": 5.0, "output": "acceleration"}
NOZZLE_TS, NOZZLE_FORCE_STD, NOZZLE_SNR_DB = 0.002, 10.0, 30.0
NOZZLE_IDENTIFY = IdentifyConfig(structure="oe", nb=3, nf=2, nk=0)
NOZZLE_CHANNELS = ([Channel("force", "N", "force", "input")],
                   [Channel("accel", "m/s^2", "acceleration", "output")])  # fmt: skip
#: Scenario -> (faults, fault class expected, true change in percent).
NOZZLE_SCENARIOS = {
    "healthy": (None, None, None),
    "stiffness -1 %": ([{"kind": "stiffness", "change": -0.01, "at": 0}], "stiffness", -1.0),
    "mass +1 %": ([{"kind": "mass", "change": 0.01, "at": 0}], "mass", 1.0),
    "damping +20 %": ([{"kind": "damping", "change": 0.2, "at": 0}], "damping", 20.0),
    "sensor gain -2 %": ([{"kind": "sensor_gain", "change": -0.02}],
                         "sensor_or_actuator_gain", -2.0),
    "sensor bias 5 % RMS": ([{"kind": "sensor_bias", "value_rms_fraction": 0.05}],
                            "sensor_bias", 5.0),
}  # fmt: skip
ONLINE_FAULT = [{"kind": "stiffness", "change": -0.02, "at": 10.0}]
ONLINE_CHANGE_TIME, ONLINE_DURATION, ONLINE_WINDOW = 10.0, 30.0, 1.5

TRMS_TS, TRMS_DURATION = 0.2, 60.0
TRMS_PLANT = {"type": "polynomial", "ts": 0.2, "A": [1.0, -3.0077, 3.5001, -1.8096, 0.3407],
              "B": [0.0097, -0.0086, 0.006, 0.0284], "C": [1.0, 0.5], "nk": 1}  # fmt: skip
TRMS_NOISE = {"snr_db": 20.0, "use_model": True}
TRMS_PRBS = {"type": "prbs", "bandwidth": 5.0, "amplitude": 0.2}
#: Without mean removal: the simulated records start at rest at zero level, which a baseline of
#: the absolute signals knows exactly; with the default mean removal the 300-sample baseline's
#: level error starts every record with a small transient (CUSUM false alarms 5 in 200 runs
#: instead of 1 measured).
TRMS_IDENTIFY = IdentifyConfig(structure="armax", na=4, nb=4, nc=1, nk=1,
                               preprocess={"remove_mean": False})  # fmt: skip
TRMS_CHANNELS = ([Channel("main_rotor", "V", "voltage", "input")],
                 [Channel("pitch", "rad", "angle", "output")])  # fmt: skip
TRMS_FAULT = [{"kind": "actuator_gain", "change": -0.05, "at": 0}]
#: The twin rotor's designed validation inputs (configs/trms.yaml: a 3211 of 1 s clock and a
#: doublet of 2 s half-width, 0.2 V from t = 2 s, 30 s records); each run draws its start,
#: amplitude and clock or width uniformly from these ranges.
TRMS_DESIGNED_DURATION = 30.0
TRMS_DESIGN_START, TRMS_DESIGN_AMPLITUDE = (1.0, 5.0), (0.15, 0.25)
TRMS_3211_CLOCK, TRMS_DOUBLET_WIDTH = (0.8, 1.2), (1.5, 2.5)
#: Scenario name -> designed input of the healthy twin-rotor records.
TRMS_DESIGNED = {"healthy 3211": "3211", "healthy doublet": "doublet"}
#: Seed offsets: baselines, diagnosed records, noise (distinct streams).
BASELINE_SEED, RECORD_SEED, NOISE_SEED = 100_000, 200_000, 1_000_000


def nozzle_record(seed: int, faults=None, duration: float = 20.0) -> IOData:
    """A nozzle record with a new white force and noise realisation."""
    from sysdiag.plants.simulate import simulate

    n = int(round(duration / NOZZLE_TS))
    u = np.random.default_rng(seed).standard_normal(n)
    u *= NOZZLE_FORCE_STD / np.std(u)
    sim = simulate(NOZZLE_PLANT, u, NOZZLE_TS, noise={"snr_db": NOZZLE_SNR_DB}, faults=faults,
                   seed=seed + NOISE_SEED)  # fmt: skip
    return IOData(u, sim.y, NOZZLE_TS, *NOZZLE_CHANNELS)


def trms_record(seed: int, faults=None) -> IOData:
    """A twin-rotor PRBS record (300 samples) with a new register state and noise."""
    from sysdiag.plants.simulate import simulate
    from sysdiag.signals.generate import generate

    u = generate(TRMS_PRBS, TRMS_TS, TRMS_DURATION, seed)
    sim = simulate(TRMS_PLANT, u, TRMS_TS, noise=TRMS_NOISE, faults=faults,
                   seed=seed + NOISE_SEED)  # fmt: skip
    return IOData(u, sim.y, TRMS_TS, *TRMS_CHANNELS)


def trms_designed_record(seed: int, faults=None, design: str = "3211") -> IOData:
    """A 30 s twin-rotor record with a 3211 or doublet input of new timing and amplitude
    (``TRMS_DESIGN_*``) and new noise."""
    from sysdiag.plants.simulate import simulate
    from sysdiag.signals.generate import generate

    rng = np.random.default_rng(seed)
    start, amplitude = rng.uniform(*TRMS_DESIGN_START), rng.uniform(*TRMS_DESIGN_AMPLITUDE)
    if design == "3211":
        sig = {"type": "3211", "clock_period": rng.uniform(*TRMS_3211_CLOCK)}
    else:
        sig = {"type": "doublet", "width": rng.uniform(*TRMS_DOUBLET_WIDTH)}
    sig.update(amplitude=amplitude, start=start)
    u = generate(sig, TRMS_TS, TRMS_DESIGNED_DURATION, seed)
    sim = simulate(TRMS_PLANT, u, TRMS_TS, noise=TRMS_NOISE, faults=faults,
                   seed=seed + NOISE_SEED)  # fmt: skip
    return IOData(u, sim.y, TRMS_TS, *TRMS_CHANNELS)


def baseline(system: str, seed: int) -> Model:
    """A baseline identified on one healthy record of ``system`` ("nozzle" or "trms")."""
    if system == "nozzle":
        return fit(nozzle_record(seed), NOZZLE_IDENTIFY).model
    return fit(trms_record(seed), TRMS_IDENTIFY).model


@dataclass
class Rates:
    """Counts of a scenario's runs."""

    name: str
    runs: int = 0
    detected: int = 0
    isolated: int = 0
    covered: int = 0
    alarms: dict = field(default_factory=dict)
    misses: list = field(default_factory=list)

    def rate(self, what: str) -> float:
        """``detected``, ``isolated`` or ``covered`` as a fraction of the runs."""
        return getattr(self, what) / max(self.runs, 1)


def _count(rates: Rates, dd, kind, true) -> None:
    rates.runs += 1
    rates.detected += dd.verdict == "fault"
    for a in dd.alarms():
        rates.alarms[a] = rates.alarms.get(a, 0) + 1
    if kind is None:
        return
    kinds = [f.kind for f in dd.faults]
    if kinds == [kind]:
        rates.isolated += 1
        ci = dd.faults[0].ci95
        rates.covered += bool(ci is not None and ci[0] <= true <= ci[1])
    elif len(rates.misses) < 5:
        rates.misses.append([f.label() for f in dd.faults])


def run_scenario(system: str, name: str, runs: int, cfg: DiagnoseConfig | None = None,
                 seed: int = 0, fixed_baseline: bool = False) -> Rates:  # fmt: skip
    """Rates of one scenario.

    Parameters
    ----------
    system : {"nozzle", "trms"}
    name : str
        A key of ``NOZZLE_SCENARIOS``, or ``"healthy"`` / ``"actuator gain -5 %"`` (trms, PRBS
        records) or a key of ``TRMS_DESIGNED`` (healthy 3211 or doublet records, the baseline
        still from its own PRBS record).
    runs : int
    cfg : DiagnoseConfig, optional
    seed : int
        First run's seed (run ``r`` uses ``seed + r`` for each stream).
    fixed_baseline : bool
        One baseline for every run instead of a new one per run.
    """
    cfg = cfg or DiagnoseConfig()
    if system == "nozzle":
        faults, kind, true = NOZZLE_SCENARIOS[name]
        make = nozzle_record
    elif name in TRMS_DESIGNED:
        faults, kind, true = None, None, None
        make = partial(trms_designed_record, design=TRMS_DESIGNED[name])
    else:
        faults, kind, true = (TRMS_FAULT, "sensor_or_actuator_gain", -5.0) if name != "healthy" \
            else (None, None, None)  # fmt: skip
        make = trms_record
    rates = Rates(name)
    fixed = baseline(system, BASELINE_SEED + seed) if fixed_baseline else None
    for r in range(runs):
        base = fixed or baseline(system, BASELINE_SEED + seed + r)
        data = make(RECORD_SEED + seed + r, faults)
        _count(rates, diagnose(base, [(name, data)], cfg).datasets[0], kind, true)
    return rates


@dataclass
class OnlineRates:
    """Alarm times of the online scenario (stiffness -2 % at 10 s of 30 s)."""

    runs: int = 0
    in_window: int = 0
    early: int = 0
    delays: list = field(default_factory=list)
    online_delays: list = field(default_factory=list)
    sizes: list = field(default_factory=list)


def run_online(runs: int, cfg: DiagnoseConfig | None = None, seed: int = 0) -> OnlineRates:
    """The online scenario with the online detector on (tracking off: it only draws)."""
    cfg = cfg or DiagnoseConfig(online={"enabled": True, "track": False})
    out = OnlineRates()
    for r in range(runs):
        base = baseline("nozzle", BASELINE_SEED + seed + r)
        data = nozzle_record(RECORD_SEED + seed + r, ONLINE_FAULT, ONLINE_DURATION)
        dd = diagnose(base, [("online", data)], cfg).datasets[0]
        out.runs += 1
        t = dd.alarm_time
        if t is not None and t < ONLINE_CHANGE_TIME:
            out.early += 1
        elif t is not None and t <= ONLINE_CHANGE_TIME + ONLINE_WINDOW:
            out.in_window += 1
        out.delays.append(None if t is None else t - ONLINE_CHANGE_TIME)
        on = dd.detectors.get("online")
        if on is not None and on.alarm_time is not None:
            out.online_delays.append(on.alarm_time - ONLINE_CHANGE_TIME)
        out.sizes.append([f.change_percent for f in dd.faults if f.kind == "stiffness"])
    return out
