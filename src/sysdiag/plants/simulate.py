"""Simulated plants for ``sysdiag acquire``: configuration, discretisation and simulation.

Sample convention
-----------------
The input is held by a zero-order hold on ``[k ts, (k+1) ts)`` and the output is sampled at
``k ts``: ``x[k+1] = Ad x[k] + Bd u[k]``, ``y[k] = C x[k] + D u[k]``, from a zero initial state.
Continuous plants are discretised exactly (matrix exponential, ``scipy.signal.cont2discrete``
with ``method="zoh"``). The SDOF plant is realised in physical coordinates ``x = [displacement,
velocity]`` so that parameter-step faults keep the physical state continuous.

Polynomial layout
-----------------
``PolynomialPlant`` describes, for each output ``i`` and input ``j``::

    A_i(q) y_i(t) = sum_j B_ij(q) / F_ij(q) q^-nk_ij u_j(t) + C_i(q) / D_i(q) e_i(t)

with all polynomials in ``q^-1`` given as coefficient lists starting at the ``q^0`` term (``A``,
``C``, ``D``, ``F`` monic). One output: put ``A, B, C, D, F, nk`` at the top level. Several inputs:
``B`` is a list of lists (one per input), ``F`` a list of lists or one list shared by every
input, ``nk`` a list or one int shared by every input. Several outputs: give ``outputs``, a list
of ``PolynomialOutput`` blocks with those same fields (all with the same number of inputs), and
none of them at the top level. The innovations ``e_i`` are independent between outputs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Literal, NamedTuple

import numpy as np
from pydantic import Field, TypeAdapter, model_validator

from sysdiag.config.base import StrictModel
from sysdiag.errors import ConfigError, InputDataError
from sysdiag.plants.faults import (
    PARAMETER_KINDS,
    apply_actuator_faults,
    apply_sensor_faults,
    parameter_fault_records,
    parameter_schedule,
    parse_faults,
)
from sysdiag.plants.noise import (
    NoiseConfig,
    add_input_delay,
    assemble_tf_grid,
    generate_noise,
    simulate_discrete_ss,
)

#: Tolerance on ``delay / ts`` being an integer, and relative tolerance on matching sample times.
TS_TOL = 1e-9
SDOF_OUTPUT_UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2"}

Coeffs = list[float]


class SdofPlant(StrictModel):
    """Mass-spring-damper ``m x'' + c x' + k x = F`` driven by a force in N."""

    type: Literal["sdof"]
    m: float = Field(gt=0, description="Mass in kg.")
    k: float = Field(gt=0, description="Stiffness in N/m.")
    c: float = Field(ge=0, description="Viscous damping in N s/m.")
    output: Literal["displacement", "velocity", "acceleration"] = "displacement"


class TransferFunctionPlant(StrictModel):
    """Transfer function(s) in ``s`` (continuous) or ``z`` (when ``ts`` is given).

    ``num`` and ``den`` are coefficient lists in descending powers; for MIMO nested lists
    ``[ny][nu][coeffs]``. A flat ``den`` is shared by every element. ``delay`` (seconds, applied
    to every input) must be an integer number of samples.
    """

    type: Literal["tf"]
    num: Coeffs | list[list[Coeffs]]
    den: Coeffs | list[list[Coeffs]]
    ts: float | None = Field(None, gt=0)
    delay: float = Field(0.0, ge=0)

    @model_validator(mode="after")
    def _check(self) -> TransferFunctionPlant:
        self.elements()
        return self

    def elements(self) -> list[list[tuple[np.ndarray, np.ndarray]]]:
        """``[ny][nu]`` list of ``(num, den)`` arrays, leading zeros of ``num`` stripped."""
        num = [[self.num]] if _is_flat(self.num) else self.num
        if not num or not num[0] or any(len(row) != len(num[0]) for row in num):
            raise ValueError("tf 'num' must be a list of coefficients or a [ny][nu] nested list")
        den = [[self.den] * len(num[0]) for _ in num] if _is_flat(self.den) else self.den
        if len(den) != len(num) or any(len(r) != len(num[0]) for r in den):
            raise ValueError("tf 'den' must be one list or a nested list shaped like 'num'")
        out = []
        for i, (nrow, drow) in enumerate(zip(num, den, strict=True)):
            row = []
            for j, (n_, d_) in enumerate(zip(nrow, drow, strict=True)):
                n_ = np.trim_zeros(np.asarray(n_, float), "f")
                d_ = np.asarray(d_, float)
                if d_.size == 0 or d_[0] == 0.0:
                    raise ValueError(f"tf element [{i}][{j}]: den must start non-zero")
                if n_.size > d_.size:
                    raise ValueError(f"tf element [{i}][{j}] is improper (num degree > den)")
                row.append((n_ if n_.size else np.zeros(1), d_))
            out.append(row)
        return out


class StateSpacePlant(StrictModel):
    """``x' = A x + B u`` (or ``x[k+1] = ...`` when ``ts`` is given), ``y = C x + D u``."""

    type: Literal["ss"]
    A: list[list[float]]
    B: list[list[float]]
    C: list[list[float]]
    D: list[list[float]] | None = None
    ts: float | None = Field(None, gt=0)

    @model_validator(mode="after")
    def _check(self) -> StateSpacePlant:
        self.matrices()
        return self

    def matrices(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The matrices as 2-D float arrays (``D`` zeros when not given)."""
        try:
            a, b, c = (np.array(m, dtype=float, ndmin=2) for m in (self.A, self.B, self.C))
            d = np.zeros((c.shape[0], b.shape[1])) if self.D is None else np.array(self.D, float)
        except ValueError as exc:
            raise ValueError("ss matrices must be rectangular lists of rows") from exc
        n = a.shape[0]
        if a.ndim != 2 or n == 0 or a.shape != (n, n):
            raise ValueError("ss 'A' must be a non-empty square matrix")
        if b.shape[0] != n or c.ndim != 2 or c.shape[1] != n or b.shape[1] == 0:
            raise ValueError(f"ss 'B' must have {n} rows and 'C' {n} columns")
        if d.ndim != 2 or d.shape != (c.shape[0], b.shape[1]):
            raise ValueError(f"ss 'D' must be {c.shape[0]} x {b.shape[1]}")
        return a, b, c, d


class _PolyBlock(NamedTuple):
    A: np.ndarray
    B: list[np.ndarray]
    C: np.ndarray
    D: np.ndarray
    F: list[np.ndarray]
    nk: list[int]


def _is_flat(v) -> bool:
    return all(not isinstance(x, list) for x in v)


def _poly_block(A, B, C, D, F, nk, where: str) -> _PolyBlock:
    bs = [B] if _is_flat(B) else B
    nu = len(bs)
    fs = [[1.0]] * nu if F is None else ([F] * nu if _is_flat(F) else F)
    nks = [nk] * nu if isinstance(nk, int) else nk
    if nu == 0 or len(fs) != nu or len(nks) != nu:
        raise ValueError(f"{where}: B, F and nk must describe the same number of inputs")
    for name, p in [("A", A), ("C", C), ("D", D)] + [("F", f) for f in fs]:
        if len(p) == 0 or p[0] != 1.0:
            raise ValueError(f"{where}: polynomial {name} must be monic (start with 1)")
    if any(len(b) == 0 for b in bs) or any(k < 0 for k in nks):
        raise ValueError(f"{where}: B lists must be non-empty and nk >= 0")
    arr = [np.asarray(x, float) for x in (A, C, D)]
    return _PolyBlock(
        arr[0], [np.asarray(b, float) for b in bs], arr[1], arr[2],
        [np.asarray(f, float) for f in fs], list(nks),
    )  # fmt: skip


class PolynomialOutput(StrictModel):
    """One output of a polynomial model (see the module docstring for the layout)."""

    A: Coeffs = [1.0]
    B: Coeffs | list[Coeffs]
    C: Coeffs = [1.0]
    D: Coeffs = [1.0]
    F: Coeffs | list[Coeffs] | None = None
    nk: int | list[int] = 1

    @model_validator(mode="after")
    def _check(self) -> PolynomialOutput:
        self.block()
        return self

    def block(self, where: str = "polynomial output") -> _PolyBlock:
        """Normalised arrays: B, F and nk as per-input lists."""
        return _poly_block(self.A, self.B, self.C, self.D, self.F, self.nk, where)


class PolynomialPlant(StrictModel):
    """Discrete general polynomial (ARX/ARMAX/OE/BJ) model, sample time ``ts`` required.

    ``nk`` defaults to 1 (no direct feedthrough), as in MATLAB's ``idpoly``.
    """

    type: Literal["polynomial"]
    ts: float = Field(gt=0)
    A: Coeffs = [1.0]
    B: Coeffs | list[Coeffs] | None = None
    C: Coeffs = [1.0]
    D: Coeffs = [1.0]
    F: Coeffs | list[Coeffs] | None = None
    nk: int | list[int] = 1
    outputs: list[PolynomialOutput] | None = Field(None, min_length=1)

    @model_validator(mode="after")
    def _check(self) -> PolynomialPlant:
        if self.outputs is not None:
            clash = {"A", "B", "C", "D", "F", "nk"} & self.model_fields_set
            if clash:
                raise ValueError(f"give 'outputs' or top-level {sorted(clash)}, not both")
        elif self.B is None:
            raise ValueError("polynomial plant needs 'B' (one output) or 'outputs'")
        if len({len(b.B) for b in self.blocks()}) != 1:
            raise ValueError("every polynomial output must have the same number of inputs")
        return self

    def blocks(self) -> list[_PolyBlock]:
        """One normalised block per output."""
        if self.outputs is not None:
            return [o.block(f"outputs[{i}]") for i, o in enumerate(self.outputs)]
        return [_poly_block(self.A, self.B, self.C, self.D, self.F, self.nk, "polynomial")]


PlantConfig = Annotated[
    SdofPlant | TransferFunctionPlant | StateSpacePlant | PolynomialPlant,
    Field(discriminator="type"),
]
_PLANT_ADAPTER: TypeAdapter = TypeAdapter(PlantConfig)


def parse_plant(plant) -> SdofPlant | TransferFunctionPlant | StateSpacePlant | PolynomialPlant:
    """Validate a plant given as a model or a plain dict."""
    return _PLANT_ADAPTER.validate_python(plant)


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
    if not math.isclose(plant_ts, ts, rel_tol=TS_TOL, abs_tol=0.0):
        raise ConfigError(
            f"the plant is discrete with ts = {plant_ts} s but ts = {ts} s was requested",
            hint="simulate a discrete plant at its own sample time",
        )


def _delay_samples(plant: TransferFunctionPlant, ts: float) -> int:
    ratio = plant.delay / ts
    nd = round(ratio)
    if abs(ratio - nd) > TS_TOL:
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
        grid = []
        for blk in plant.blocks():
            row = []
            for b, f, nk in zip(blk.B, blk.F, blk.nk, strict=True):
                num, den = np.concatenate([np.zeros(nk), b]), np.convolve(blk.A, f)
                size = max(num.size, den.size)  # q^-1 -> z: multiply both by z^(size-1)
                row.append((np.pad(num, (0, size - num.size)), np.pad(den, (0, size - den.size))))
            grid.append(row)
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


def _simulate_polynomial(plant: PolynomialPlant, u: np.ndarray) -> np.ndarray:
    from scipy import signal

    blocks = plant.blocks()
    y = np.zeros((u.shape[0], len(blocks)))
    for i, blk in enumerate(blocks):
        for j, (b, f, nk) in enumerate(zip(blk.B, blk.F, blk.nk, strict=True)):
            num = np.concatenate([np.zeros(nk), b])
            y[:, i] += signal.lfilter(num, np.convolve(blk.A, f), u[:, j])
    return y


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
        return _simulate_polynomial(plant, u)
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
