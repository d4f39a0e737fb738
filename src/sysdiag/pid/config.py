"""The ``pid:`` config section: the plant (when no model is given), tuning and actuator.

The plant is any plant of :mod:`sysdiag.plants.config` (``sdof``, ``tf``, ``ss``,
``polynomial``) or a
``gimbal``: the servo-driven nozzle of the ICCMS 2012 paper (:mod:`sysdiag.pid.plant`)::

    pid:
      ts: 0.002
      plant:
        type: gimbal
        inertia: 0.02          # kg m^2, gimbal and nozzle about the gimbal axis
        friction: 0.2          # N m s/rad, bearing viscous friction
        servo_tau: 0.01        # s, first-order lag of the servo torque
        rate_limit: 40.0       # N m/s, servo slew rate
        flex: {m: 2.0, k: 6000.0, c: 5.0}   # the nozzle's flexible mode
      output_limits: [-1.0, 1.0]
      method: optimize
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from sysdiag.config.base import StrictModel
from sysdiag.plants.config import (
    PolynomialPlant,
    SdofPlant,
    StateSpacePlant,
    TransferFunctionPlant,
)

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]

TUNING_METHODS = ("optimize", "simc", "imc", "zn", "manual")
#: Rules that need a stable (or integrating) plant.
RULE_METHODS = ("simc", "imc", "zn")


class FlexMode(StrictModel):
    """The nozzle's spring-mass-damper: ``wn = sqrt(k / m)``, ``zeta = c / (2 sqrt(k m))``."""

    m: Positive
    k: Positive
    c: NonNegative


class GimbalPlant(StrictModel):
    """A nozzle on a single-axis gimbal driven by a torque servo.

    Torque command -> rate limit -> first-order lag ``servo_gain / (servo_tau s + 1)`` -> gimbal
    ``1 / (s (inertia s + friction))`` -> the nozzle's flexible mode (base-excited
    spring-mass-damper ``(c s + k) / (m s^2 + c s + k)``) -> measured nozzle angle (rad).
    """

    type: Literal["gimbal"]
    inertia: Positive
    friction: NonNegative = 0.0
    servo_gain: Positive = 1.0
    servo_tau: Positive
    rate_limit: Positive | None = None
    flex: FlexMode | None = None


PidPlant = Annotated[
    GimbalPlant | SdofPlant | TransferFunctionPlant | StateSpacePlant | PolynomialPlant,
    Field(discriminator="type"),
]


class Gains(StrictModel):
    """Parallel-form gains ``u = kp e + ki int(e) + kd de/dt`` (method ``manual``)."""

    kp: NonNegative
    ki: NonNegative = 0.0
    kd: NonNegative = 0.0


class SimcOptions(StrictModel):
    """SIMC/IMC closed-loop time constant ``tau_c`` (s); None: the smallest ``tau_c >= theta``
    on a ladder of ``ladder`` ratios whose loop meets ``pid.ms_max`` (Skogestad's tight
    ``tau_c = theta`` when that already does)."""

    tau_c: Positive | None = None
    ladder: Annotated[float, Field(gt=1, le=4)] = 1.25


class OptimizeOptions(StrictModel):
    """The IAE optimisation (:mod:`sysdiag.pid.optimize`): objective (the IAE of the
    ``pid.disturbance`` load step, of the ``pid.setpoint`` step, or their sum), whether the
    setpoint weight b is then tuned for the setpoint response, the starting grid, restarts."""

    objective: Literal["disturbance", "setpoint", "both"] = "disturbance"
    tune_setpoint_weight: bool = True
    grid: Annotated[int, Field(ge=4, le=200)] = 24
    starts: Annotated[int, Field(ge=1, le=10)] = 3
    max_iter: Annotated[int, Field(ge=10, le=20000)] = 600


class PidConfig(StrictModel):
    """Options of ``sysdiag pid``.

    Attributes
    ----------
    plant : plant description, optional
        Used when no model file is given.
    ts : float, optional
        Controller sample time (s); needed for a continuous plant, a model brings its own.
    method : str
        ``optimize`` (minimum IAE subject to ``Ms <= ms_max`` and ``overshoot <=
        max_overshoot``), ``simc``, ``imc``, ``zn`` (Ziegler-Nichols ultimate gain) or ``manual``.
    compare : list of str
        Further methods tuned on the same plant for the comparison table.
    ms_max, min_phase_margin, max_overshoot : float
        Robustness (Ms, phase margin in degrees) and overshoot (percent) limits of the
        optimiser; ``ms_max`` also picks SIMC's and IMC's ``tau_c``.
    derivative_filter : float
        N: the derivative is filtered by ``Tf = Td / N``.
    setpoint_weight, derivative_setpoint_weight : float
        b and c of ``u = kp (b r - y) + ki int(r - y) + kd d(c r - y)/dt``.
    output_limits : [low, high], optional
        Actuator saturation; ``rate_limit`` its slew rate (units/s; a gimbal's servo rate limit
        is used when this is not given).
    anti_windup : str
        ``back_calculation`` (tracking time ``tracking_time``, default ``sqrt(Ti Td)`` or
        ``Ti``), ``clamping`` (conditional integration) or ``none``.
    setpoint, disturbance : float
        Step sizes of the verification runs (the load disturbance enters at the plant input).
    duration : float, optional
        Simulated length (s); default from the fitted low-order model.
    shaped_setpoint : bool
        Also run the setpoint shaped by ``shape.shapers`` designed for the closed loop's modes.
    """

    plant: PidPlant | None = None
    ts: Positive | None = None
    method: Literal[TUNING_METHODS] = "optimize"  # type: ignore[valid-type]
    compare: list[Literal[TUNING_METHODS]] = ["simc", "zn"]  # type: ignore[valid-type]
    gains: Gains | None = None
    ms_max: Annotated[float, Field(gt=1, le=10)] = 1.6
    min_phase_margin: Annotated[float, Field(ge=0, lt=90)] | None = 45.0
    max_overshoot: NonNegative | None = 10.0
    derivative_filter: Annotated[float, Field(ge=1, le=1000)] = 10.0
    setpoint_weight: Annotated[float, Field(ge=0, le=1)] = 1.0
    derivative_setpoint_weight: Annotated[float, Field(ge=0, le=1)] = 0.0
    output_limits: tuple[Finite, Finite] | None = None
    rate_limit: Positive | None = None
    anti_windup: Literal["back_calculation", "clamping", "none"] = "back_calculation"
    tracking_time: Positive | None = None
    setpoint: Finite = 1.0
    disturbance: Finite = 0.1
    duration: Positive | None = None
    settle_tol: Annotated[float, Field(gt=0, lt=1)] = 0.02
    simc: SimcOptions = SimcOptions()
    optimize: OptimizeOptions = OptimizeOptions()
    shaped_setpoint: bool = False

    @model_validator(mode="after")
    def _check(self) -> PidConfig:
        if self.output_limits is not None and self.output_limits[0] >= self.output_limits[1]:
            raise ValueError("output_limits must be [low, high] with low < high")
        if "manual" in (self.method, *self.compare) and self.gains is None:
            raise ValueError("method 'manual' needs gains: {kp, ki, kd}")
        if self.setpoint == 0:
            raise ValueError("setpoint must be non-zero (the step size of the verification run)")
        return self
