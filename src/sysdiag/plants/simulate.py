"""Simulated plants for ``sysdiag acquire``: discretisation and simulation.

The plant configurations (and the polynomial layout) are in :mod:`sysdiag.plants.config`.

Sample convention
-----------------
The input is held by a zero-order hold on ``[k ts, (k+1) ts)`` and the output is sampled at
``k ts``: ``x[k+1] = Ad x[k] + Bd u[k]``, ``y[k] = C x[k] + D u[k]``, from a zero initial state.
Continuous plants are discretised exactly (matrix exponential, ``scipy.signal.cont2discrete``
with ``method="zoh"``). The SDOF plant is realised in physical coordinates ``x = [displacement,
velocity]`` so that parameter-step faults keep the physical state continuous.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sysdiag.data import same_ts
from sysdiag.errors import ConfigError, InputDataError
from sysdiag.model.predictor import simulate_block
from sysdiag.model.statespace import add_input_delay, assemble_tf_grid, simulate_discrete_ss
from sysdiag.plants.config import (
    PolynomialPlant,
    SdofPlant,
    StateSpacePlant,
    TransferFunctionPlant,
    parse_plant,
)
from sysdiag.plants.faults import (
    PARAMETER_KINDS,
    apply_actuator_faults,
    apply_sensor_faults,
    parameter_fault_records,
    parameter_schedule,
    parse_faults,
)
from sysdiag.plants.noise import NoiseConfig, generate_noise

#: Largest distance of ``delay / ts`` from a whole number of samples.
DELAY_SAMPLES_TOL = 1e-9


@dataclass(frozen=True)
class DiscreteSS:
    """Discrete state space ``x[k+1] = A x + B u``, ``y = C x + D u`` with sample time ``ts``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    ts: float

    def to_control(self):
        """The equivalent ``control.StateSpace`` (discrete, ``dt = ts``)."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, self.ts)


def _io_sizes(plant) -> tuple[int, int]:
    plant = parse_plant(plant)
    if isinstance(plant, SdofPlant):
        return 1, 1
    if isinstance(plant, TransferFunctionPlant):
        el = plant.elements()
        return len(el[0]), len(el)
    if isinstance(plant, StateSpacePlant):
        _, b, c, _ = plant.matrices()
        return b.shape[1], c.shape[0]
    blocks = plant.blocks()
    return len(blocks[0].B), len(blocks)


def plant_n_inputs(plant) -> int:
    """Number of inputs of a plant (model or dict)."""
    return _io_sizes(plant)[0]


def plant_n_outputs(plant) -> int:
    """Number of outputs of a plant (model or dict)."""
    return _io_sizes(plant)[1]


def default_output_quantity(plant) -> str | None:
    """The measured quantity of an SDOF plant ("displacement", ...); None for other plants."""
    plant = parse_plant(plant)
    return plant.output if isinstance(plant, SdofPlant) else None


def sdof_matrices(m: float, c: float, k: float, output: str):
    """Continuous SDOF state space in physical coordinates ``[x, v]``, input force.

    Returns
    -------
    tuple of ndarray
        ``(A, B, C, D)``; acceleration output has ``D = 1/m``.
    """
    a = np.array([[0.0, 1.0], [-k / m, -c / m]])
    b = np.array([[0.0], [1.0 / m]])
    cm = {"displacement": [[1.0, 0.0]], "velocity": [[0.0, 1.0]], "acceleration": a[1:]}[output]
    d = np.array([[1.0 / m if output == "acceleration" else 0.0]])
    return a, b, np.array(cm, float), d


def _zoh(a, b, c, d, ts) -> DiscreteSS:
    from scipy import signal

    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), ts, method="zoh")
    return DiscreteSS(ad, bd, cd, dd, ts)


def _check_ts(plant_ts: float, ts: float) -> None:
    if not same_ts(plant_ts, ts):
        raise ConfigError(
            f"the plant is discrete with ts = {plant_ts} s but ts = {ts} s was requested",
            hint="simulate a discrete plant at its own sample time",
        )


def _delay_samples(plant: TransferFunctionPlant, ts: float) -> int:
    ratio = plant.delay / ts
    nd = round(ratio)
    if abs(ratio - nd) > DELAY_SAMPLES_TOL:
        raise ConfigError(
            f"tf delay {plant.delay} s is not an integer number of samples of ts = {ts} s",
            hint="choose a delay that is a multiple of the sample time",
        )
    return nd


def _discretize_undelayed(plant, ts: float) -> DiscreteSS:
    if isinstance(plant, SdofPlant):
        return _zoh(*sdof_matrices(plant.m, plant.c, plant.k, plant.output), ts)
    if isinstance(plant, PolynomialPlant):
        _check_ts(plant.ts, ts)
        grid = [[blk.transfer_z(j) for j in range(len(blk.B))] for blk in plant.blocks()]
        return DiscreteSS(*assemble_tf_grid(grid), ts)
    if isinstance(plant, TransferFunctionPlant):
        mats, plant_ts = assemble_tf_grid(plant.elements()), plant.ts
    else:
        mats, plant_ts = plant.matrices(), plant.ts
    if plant_ts is None:
        return _zoh(*mats, ts)
    _check_ts(plant_ts, ts)
    return DiscreteSS(*mats, ts)


def discretize(plant, ts: float) -> DiscreteSS:
    """Discrete state space of a plant at sample time `ts` (deterministic part only).

    Parameters
    ----------
    plant : PlantConfig or dict
        Plant configuration. Continuous plants are sampled by an exact zero-order hold;
        discrete plants are returned as they are and their ``ts`` must equal `ts`. A tf delay
        becomes a shift register of ``delay / ts`` samples on every input.
    ts : float
        Sample time in seconds.

    Returns
    -------
    DiscreteSS
        The SDOF plant is in physical coordinates ``[displacement, velocity]``.

    Raises
    ------
    ConfigError
        Non-positive `ts`, a mismatching discrete ``ts``, or a delay that is not a whole
        number of samples.
    """
    plant = parse_plant(plant)
    _check_positive_ts(ts)
    sys = _discretize_undelayed(plant, ts)
    if isinstance(plant, TransferFunctionPlant):
        mats = add_input_delay(sys.A, sys.B, sys.C, sys.D, _delay_samples(plant, ts))
        sys = DiscreteSS(*mats, ts)
    return sys


def _check_positive_ts(ts: float) -> None:
    try:
        ok = math.isfinite(float(ts)) and float(ts) > 0
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(f"sample time ts = {ts!r} must be a positive number of seconds")


def simulate_clean(plant, u: np.ndarray, ts: float, schedule=None) -> np.ndarray:
    """Noise-free response from rest of a plant to the applied input `u`.

    Parameters
    ----------
    plant : PlantConfig or dict
        Plant configuration.
    u : ndarray, shape (N, nu)
        Applied input.
    ts : float
        Sample time in seconds.
    schedule : list of (int, dict), optional
        SDOF only: ``(start_sample, {"mass": f, "stiffness": f, "damping": f})`` segments (from
        :func:`sysdiag.plants.faults.parameter_schedule`); each segment uses the nominal parameters
        times the factors, and the physical state ``[x, v]`` carries over between segments.

    Returns
    -------
    ndarray, shape (N, ny)
        Output; polynomial plants are filtered with ``scipy.signal.lfilter``, the others
        propagated in discrete state space (:func:`simulate_discrete_ss`).
    """
    plant = parse_plant(plant)
    _check_positive_ts(ts)
    if isinstance(plant, PolynomialPlant):
        _check_ts(plant.ts, ts)
        return np.column_stack([simulate_block(blk, u) for blk in plant.blocks()])
    if isinstance(plant, SdofPlant):
        schedule = schedule or [(0, {})]
        y, x = np.empty((u.shape[0], 1)), np.zeros(2)
        for idx, (k0, fac) in enumerate(schedule):
            k1 = schedule[idx + 1][0] if idx + 1 < len(schedule) else u.shape[0]
            m, k = plant.m * fac.get("mass", 1.0), plant.k * fac.get("stiffness", 1.0)
            c = plant.c * fac.get("damping", 1.0)
            sys = _zoh(*sdof_matrices(m, c, k, plant.output), ts)
            # run each segment to the end of the record, so that the samples before a switch
            # are bit-for-bit those of the unswitched model
            y_seg, x = simulate_discrete_ss(sys.A, sys.B, sys.C, sys.D, u[k0:], x, state_at=k1 - k0)
            y[k0:k1] = y_seg[: k1 - k0]
        return y
    if schedule is not None and len(schedule) > 1:
        raise ConfigError("parameter-step faults need an 'sdof' plant")
    sys = _discretize_undelayed(plant, ts)
    if isinstance(plant, TransferFunctionPlant):
        nd = _delay_samples(plant, ts)
        u = np.concatenate([np.zeros((min(nd, u.shape[0]), u.shape[1])), u])[: u.shape[0]]
    return simulate_discrete_ss(sys.A, sys.B, sys.C, sys.D, u)[0]


@dataclass
class SimulationResult:
    """A simulated record; arrays are ``(N, channels)`` and ``t = k * ts``."""

    t: np.ndarray
    y: np.ndarray
    y_clean: np.ndarray
    noise: np.ndarray
    u_applied: np.ndarray
    info: dict = field(default_factory=dict)


def simulate(
    plant,
    u: np.ndarray,
    ts: float,
    noise: NoiseConfig | dict | None = None,
    faults: list | None = None,
    seed: int = 0,
) -> SimulationResult:
    """Simulate a plant from rest, with optional measurement noise and faults.

    Parameters
    ----------
    plant : PlantConfig or dict
        Plant configuration (see :mod:`sysdiag.plants.simulate`).
    u : ndarray, shape (N, nu), or (N,) for a single input
        Commanded input, held constant over each sample interval.
    ts : float
        Sample time in seconds (must equal a discrete plant's own ``ts``).
    noise : NoiseConfig or dict, optional
        Additive output noise (see :mod:`sysdiag.plants.noise`).
    faults : list of fault models or dicts, optional
        Faults; parameter steps need an SDOF plant.
    seed : int, optional
        Noise seed used when ``noise.seed`` is not given.

    Returns
    -------
    SimulationResult
        ``u_applied = actuator_faults(u)``; ``y_clean`` is the noise-free plant output (with
        parameter steps) driven by ``u_applied``; ``y = sensor_faults(y_clean + noise)``.
        ``info`` holds ``n_samples``, ``ts``, ``noise`` (see
        :func:`sysdiag.plants.noise.generate_noise`) and ``faults``: one record per fault
        (parameter,
        then actuator, then sensor faults) with kind, channels, start_sample, active_samples.

    Raises
    ------
    ConfigError
        Inconsistent plant, sample time, noise or fault settings.
    InputDataError
        `u` of the wrong shape or not finite, or ``snr_db`` with a constant clean output.
    """
    plant = parse_plant(plant)
    _check_positive_ts(ts)
    if isinstance(noise, dict):
        noise = NoiseConfig.model_validate(noise)
    faults = parse_faults(faults)
    nu = plant_n_inputs(plant)
    u = np.asarray(u, dtype=float)
    if u.ndim == 1 and nu == 1:
        u = u[:, None]
    if u.ndim != 2 or u.shape[1] != nu or u.shape[0] == 0:
        raise InputDataError(f"input has shape {u.shape}; the plant needs (N >= 1, {nu})")
    if not np.all(np.isfinite(u)):
        raise InputDataError("the input contains NaN or infinite values")
    if not isinstance(plant, SdofPlant) and any(f.kind in PARAMETER_KINDS for f in faults):
        raise ConfigError(
            "mass/stiffness/damping faults need an 'sdof' plant",
            hint="use actuator or sensor faults for other plant types",
        )
    n = u.shape[0]
    u_applied, act_records = apply_actuator_faults(u, faults, ts)
    schedule = parameter_schedule(faults, ts, n) if isinstance(plant, SdofPlant) else None
    y_clean = simulate_clean(plant, u_applied, ts, schedule)
    model_filters = None
    if isinstance(plant, PolynomialPlant):
        model_filters = [(b.C, np.convolve(b.A, b.D)) for b in plant.blocks()]
    noise_seq, noise_info = generate_noise(noise, y_clean, seed, model_filters)
    y, sensor_records = apply_sensor_faults(y_clean + noise_seq, y_clean, faults, ts)
    records = parameter_fault_records(faults, ts, n) + act_records + sensor_records
    info = {"n_samples": n, "ts": float(ts), "noise": noise_info, "faults": records}
    return SimulationResult(np.arange(n) * ts, y, y_clean, noise_seq, u_applied, info)
