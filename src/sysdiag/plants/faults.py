"""Fault configurations and their effect on simulated signals.

Faults come in three groups, applied by :func:`sysdiag.plants.simulate.simulate` in this order:

1. actuator faults (``actuator_gain``, ``actuator_saturation``) transform the commanded input
   ``u`` into the input actually applied to the plant;
2. parameter steps (``mass``, ``stiffness``, ``damping``; SDOF plant only) switch the physical
   model at a given time, keeping the physical state continuous;
3. sensor faults (``sensor_bias``, ``sensor_gain``, ``sensor_drift``, ``sensor_stuck``) transform
   the sensor reading ``y_clean + noise`` into the measured output ``y``.

Every fault becomes active at the first sample ``k`` with ``k * ts >= at`` (see
:func:`fault_start_sample`) and stays active to the end of the record. Faults of one group are
applied in list order.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import lazy_loader
from pydantic import Field, TypeAdapter, model_validator

from sysdiag.config.base import StrictModel
from sysdiag.errors import ConfigError

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

#: Relative tolerance used when turning a switch-on time into a sample index, so that e.g.
#: ``at = 1.0`` with ``ts = 0.002`` gives sample 500 and not 501 because of rounding.
AT_SAMPLE_TOL = 1e-9

PARAMETER_KINDS = ("mass", "stiffness", "damping")
ACTUATOR_KINDS = ("actuator_gain", "actuator_saturation")
SENSOR_KINDS = ("sensor_bias", "sensor_gain", "sensor_drift", "sensor_stuck")


class _FaultBase(StrictModel):
    at: float = Field(0.0, ge=0.0, description="Switch-on time in seconds.")


class _ChannelFault(_FaultBase):
    channel: int | None = Field(
        None, ge=0, description="Zero-based input/output index; None = all channels."
    )


class ParameterFault(_FaultBase):
    """A relative step of one SDOF parameter: ``p -> p * (1 + change)`` from time ``at``.

    Several steps of the same parameter compound multiplicatively.
    """

    kind: Literal["mass", "stiffness", "damping"]
    change: float = Field(gt=-1.0, description="Relative change, e.g. -0.01 for -1 %.")


class ActuatorGainFault(_ChannelFault):
    """The applied input is ``(1 + change) * u`` from time ``at``."""

    kind: Literal["actuator_gain"]
    change: float = Field(ge=-1.0, description="Relative gain change, e.g. -0.05 for -5 %.")


class ActuatorSaturationFault(_ChannelFault):
    """The applied input is ``clip(u, -limit, limit)`` from time ``at``."""

    kind: Literal["actuator_saturation"]
    limit: float = Field(gt=0.0)


class SensorBiasFault(_ChannelFault):
    """A constant offset added to the reading from time ``at``.

    Give either ``value`` (absolute, output units) or ``value_rms_fraction`` (a fraction of the
    RMS of the clean output channel over the whole record).
    """

    kind: Literal["sensor_bias"]
    value: float | None = None
    value_rms_fraction: float | None = None

    @model_validator(mode="after")
    def _exactly_one_value(self) -> SensorBiasFault:
        if (self.value is None) == (self.value_rms_fraction is None):
            raise ValueError("sensor_bias needs exactly one of 'value' or 'value_rms_fraction'")
        return self


class SensorGainFault(_ChannelFault):
    """The reading becomes ``(1 + change) * reading`` from time ``at``."""

    kind: Literal["sensor_gain"]
    change: float = Field(ge=-1.0)


class SensorDriftFault(_ChannelFault):
    """A ramp ``rate * (t - at)`` added to the reading for ``t >= at`` (``t = k * ts``)."""

    kind: Literal["sensor_drift"]
    rate: float = Field(description="Drift rate in output units per second.")


class SensorStuckFault(_ChannelFault):
    """The reading freezes at its value at the switch-on sample."""

    kind: Literal["sensor_stuck"]


FaultConfig = Annotated[
    ParameterFault
    | ActuatorGainFault
    | ActuatorSaturationFault
    | SensorBiasFault
    | SensorGainFault
    | SensorDriftFault
    | SensorStuckFault,
    Field(discriminator="kind"),
]
FaultsConfig = list[FaultConfig]

_FAULTS_ADAPTER: TypeAdapter[list[FaultConfig]] = TypeAdapter(FaultsConfig)


def parse_faults(faults) -> list:
    """Validate a list of fault models or plain dicts.

    Parameters
    ----------
    faults : list of dict or fault model, or None
        Fault specifications.

    Returns
    -------
    list
        Validated fault models (empty when `faults` is None).
    """
    if faults is None:
        return []
    return list(_FAULTS_ADAPTER.validate_python(list(faults)))


def fault_start_sample(at: float, ts: float) -> int:
    """First sample index ``k`` with ``k * ts >= at`` (up to a relative tolerance of 1e-9).

    Parameters
    ----------
    at : float
        Switch-on time in seconds.
    ts : float
        Sample time in seconds.

    Returns
    -------
    int
        ``ceil(at / ts - 1e-9)``, never negative.
    """
    return max(0, math.ceil(at / ts - AT_SAMPLE_TOL))


def _channels(fault, n: int, what: str) -> list[int]:
    if fault.channel is None:
        return list(range(n))
    if fault.channel >= n:
        raise ConfigError(
            f"fault '{fault.kind}': channel {fault.channel} does not exist, the plant has "
            f"{n} {what}",
            hint=f"use a channel between 0 and {n - 1}, or omit it for all {what}",
        )
    return [fault.channel]


def _active(faults: list, kinds: tuple[str, ...], n_channels: int, what: str, ts: float):
    """``(fault, channels, start_sample)`` of each fault of `kinds`, in list order."""
    for fault in faults:
        if fault.kind in kinds:
            yield fault, _channels(fault, n_channels, what), fault_start_sample(fault.at, ts)


def _record(fault, channels: list[int], k0: int, n_samples: int) -> dict:
    return {
        "kind": fault.kind,
        "channels": channels,
        "start_sample": k0,
        "active_samples": max(0, n_samples - k0),
    }


def apply_actuator_faults(u: np.ndarray, faults: list, ts: float) -> tuple[np.ndarray, list]:
    """Apply the actuator faults of `faults` (other kinds are ignored) in list order.

    Parameters
    ----------
    u : ndarray, shape (N, nu)
        Commanded input.
    faults : list
        Validated fault models.
    ts : float
        Sample time in seconds.

    Returns
    -------
    u_applied : ndarray, shape (N, nu)
        A new array with the input actually applied to the plant.
    records : list of dict
        One record per actuator fault (kind, channels, start_sample, active_samples).
    """
    out = np.array(u, dtype=float, copy=True)
    n, nu = out.shape
    records = []
    for fault, chans, k0 in _active(faults, ACTUATOR_KINDS, nu, "inputs", ts):
        seg = out[k0:, chans]
        if fault.kind == "actuator_gain":
            out[k0:, chans] = (1.0 + fault.change) * seg
        else:
            out[k0:, chans] = np.clip(seg, -fault.limit, fault.limit)
        records.append(_record(fault, chans, k0, n))
    return out, records


def apply_sensor_faults(
    reading: np.ndarray, y_clean: np.ndarray, faults: list, ts: float
) -> tuple[np.ndarray, list]:
    """Apply the sensor faults of `faults` (other kinds are ignored) in list order.

    Parameters
    ----------
    reading : ndarray, shape (N, ny)
        Healthy sensor reading (clean output plus measurement noise).
    y_clean : ndarray, shape (N, ny)
        Clean output; its RMS over the whole record scales ``value_rms_fraction`` biases.
    faults : list
        Validated fault models.
    ts : float
        Sample time in seconds.

    Returns
    -------
    y : ndarray, shape (N, ny)
        A new array with the measured output.
    records : list of dict
        One record per sensor fault; bias records also carry the applied ``value`` per channel.
    """
    out = np.array(reading, dtype=float, copy=True)
    n, ny = out.shape
    records = []
    t = np.arange(n) * ts
    for fault, chans, k0 in _active(faults, SENSOR_KINDS, ny, "outputs", ts):
        rec = _record(fault, chans, k0, n)
        if fault.kind == "sensor_bias":
            if fault.value is not None:
                values = np.full(len(chans), fault.value)
            else:
                rms = np.sqrt(np.mean(y_clean[:, chans] ** 2, axis=0))
                values = fault.value_rms_fraction * rms
            out[k0:, chans] += values
            rec["value"] = [float(v) for v in values]
        elif fault.kind == "sensor_gain":
            out[k0:, chans] *= 1.0 + fault.change
        elif fault.kind == "sensor_drift":
            out[k0:, chans] += fault.rate * (t[k0:, None] - fault.at)
        elif k0 < n:  # sensor_stuck
            out[k0:, chans] = out[k0, chans]
        records.append(rec)
    return out, records


def parameter_schedule(faults: list, ts: float, n_samples: int) -> list[tuple[int, dict]]:
    """Piecewise-constant SDOF parameter factors implied by the parameter faults.

    Parameters
    ----------
    faults : list
        Validated fault models (non-parameter kinds are ignored).
    ts : float
        Sample time in seconds.
    n_samples : int
        Record length; steps at or after it are dropped.

    Returns
    -------
    list of (int, dict)
        ``(start_sample, {"mass": f_m, "stiffness": f_k, "damping": f_c})`` segments in
        increasing order of start sample, the first starting at 0, where each factor multiplies
        the nominal parameter on that segment.
    """
    steps: dict[int, list] = {}
    for fault in faults:
        if fault.kind in PARAMETER_KINDS:
            k0 = fault_start_sample(fault.at, ts)
            if k0 < n_samples:
                steps.setdefault(k0, []).append(fault)
    factors = dict.fromkeys(PARAMETER_KINDS, 1.0)
    schedule = [(0, dict(factors))]
    for k0 in sorted(steps):
        for fault in steps[k0]:
            factors[fault.kind] *= 1.0 + fault.change
        if k0 == 0:
            schedule[0] = (0, dict(factors))
        else:
            schedule.append((k0, dict(factors)))
    return schedule


def parameter_fault_records(faults: list, ts: float, n_samples: int) -> list[dict]:
    """Info records (kind, channels=[], start_sample, active_samples) of the parameter faults.

    Parameters
    ----------
    faults : list
        Validated fault models.
    ts : float
        Sample time in seconds.
    n_samples : int
        Record length.

    Returns
    -------
    list of dict
        One record per parameter fault.
    """
    return [
        _record(f, [], fault_start_sample(f.at, ts), n_samples)
        for f in faults
        if f.kind in PARAMETER_KINDS
    ]
