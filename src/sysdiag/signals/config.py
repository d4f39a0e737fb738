"""Config models of the excitation signals, one per type, told apart by ``type``.

The fields common to every type and the meaning of ``amplitude`` per type are described in
:mod:`sysdiag.signals.generate`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Annotated, Literal

from pydantic import Field, TypeAdapter, ValidationError, model_validator

from sysdiag.config.base import StrictModel
from sysdiag.errors import ConfigError

SIGNAL_TYPES = (
    "prbs",
    "random_binary",
    "gaussian",
    "multisine",
    "chirp",
    "step",
    "doublet",
    "3211",
    "trapezoid",
)
#: Largest register length chosen automatically for a PRBS (period 2**20 - 1 clocks).
PRBS_AUTO_MAX_ORDER = 20

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Count = Annotated[int, Field(ge=1)]


class _SignalBase(StrictModel):
    """Fields shared by every signal type."""

    amplitude: Finite = 1.0
    offset: Finite = 0.0
    duration: Positive | None = None
    seed: int | None = None
    start: NonNegative = 0.0
    min_value: Finite | None = None
    max_value: Finite | None = None
    rate_limit: Positive | None = None

    @model_validator(mode="after")
    def _check_limits(self):
        if self.min_value is not None and self.max_value is not None:
            if self.min_value > self.max_value:
                raise ValueError("min_value must not exceed max_value")
        return self


class _ClockedMixin(StrictModel):
    clock_period: Positive | None = None
    bandwidth: Positive | None = None

    @model_validator(mode="after")
    def _check_clock(self):
        if self.clock_period is not None and self.bandwidth is not None:
            raise ValueError("give clock_period or bandwidth, not both")
        return self


class PrbsSignal(_SignalBase, _ClockedMixin):
    """Maximum-length binary sequence (``scipy.signal.max_len_seq``), levels offset +/- amplitude.

    ``order`` is the shift-register length n (period ``2**n - 1`` clocks); when None the
    smallest n in 2..20 whose period covers the duration is used, periods repeating beyond
    order 20. The clock period is ``clock_period``, or ``1 / bandwidth`` (clock frequency =
    ``bandwidth``; the PRBS power spectrum has its first null there and is -3 dB at about
    0.44 ``bandwidth``), rounded to k >= 1 samples; default one sample. ``periods`` asks for
    exactly that many periods (needs ``order``; the duration is then derived). A given seed
    picks the initial register state (a circular shift); without one the state is all ones.
    """

    type: Literal["prbs"] = "prbs"
    order: Annotated[int, Field(ge=2, le=32)] | None = None
    periods: Count | None = None

    @model_validator(mode="after")
    def _check_periods(self):
        if self.periods is not None:
            if self.order is None:
                raise ValueError("periods needs order")
            if self.duration is not None:
                raise ValueError("give duration or periods, not both")
        return self


class RandomBinarySignal(_SignalBase, _ClockedMixin):
    """Seeded random binary signal, levels offset +/- amplitude, clocked as :class:`PrbsSignal`."""

    type: Literal["random_binary"] = "random_binary"


class GaussianNoiseSignal(_SignalBase):
    """Band-limited Gaussian noise with standard deviation ``amplitude`` (about ``offset``).

    White Gaussian noise of the active length is filtered in the frequency domain: DFT bins
    outside ``band`` (Hz, inclusive; None = up to Nyquist) are zeroed, so the signal is
    circular over its span and has no power outside the band. It is then scaled so its sample
    standard deviation equals ``amplitude`` exactly.
    """

    type: Literal["gaussian"] = "gaussian"
    amplitude: Positive = 1.0
    band: tuple[NonNegative, Positive] | None = None

    @model_validator(mode="after")
    def _check_band(self):
        if self.band is not None and self.band[0] >= self.band[1]:
            raise ValueError("band must be (f_low, f_high) with f_low < f_high")
        return self


class MultisineSignal(_SignalBase):
    """Periodic sum of equal-amplitude cosines on the DFT grid of one period, peak = amplitude.

    One period is ``period`` (rounded to N samples; the duration is then derived as
    ``start + periods * period``) or, when None, the active duration divided into ``periods``
    (N = active samples // periods; a remainder continues the periodic signal). Tones sit on
    bins k / (N ts) with ``f_min <= f <= f_max``, DC and Nyquist excluded: all of them, or
    ``n_tones`` of them at the widest common bin spacing that fits, from the first bin (so
    ``f_min = spacing / (N ts)`` gives harmonics 1..n_tones of a base tone). Phases: Schroeder
    ``-pi k (k - 1) / K``; uniform random (seeded); or "optimized", ``iterations`` passes of
    the Van der Ouderaa clipping iteration from Schroeder, keeping the lowest crest factor.
    Schroeder gives a crest factor of about 1.65-1.77 for 20-100 tones from the first bin,
    nearer 1.9 for a band far from DC; "optimized" brings them to about 1.45-1.7 (the
    narrower the band relative to its centre, the higher).
    """

    type: Literal["multisine"] = "multisine"
    amplitude: Positive = 1.0
    f_min: NonNegative
    f_max: Positive
    n_tones: Count | None = None
    period: Positive | None = None
    periods: Count = 1
    phases: Literal["schroeder", "random", "optimized"] = "schroeder"
    iterations: Count = 300

    @model_validator(mode="after")
    def _check_band(self):
        if self.f_min > self.f_max:
            raise ValueError("f_min must not exceed f_max")
        if self.period is not None and self.duration is not None:
            raise ValueError("give duration or period, not both (duration = periods * period)")
        return self


class ChirpSignal(_SignalBase):
    """Swept sine ``amplitude * sin(phase)`` from ``f0`` at start to ``f1`` at the last sample.

    Uses ``scipy.signal.chirp`` (phase -90 deg, so it starts at ``offset``); "logarithmic"
    needs f0, f1 > 0.
    """

    type: Literal["chirp"] = "chirp"
    f0: NonNegative
    f1: NonNegative
    method: Literal["linear", "logarithmic"] = "linear"

    @model_validator(mode="after")
    def _check_log(self):
        if self.method == "logarithmic" and (self.f0 <= 0 or self.f1 <= 0):
            raise ValueError("a logarithmic chirp needs f0 > 0 and f1 > 0")
        return self


class StepSignal(_SignalBase):
    """Step from ``offset`` to ``offset + amplitude`` at ``step_time`` (alias of ``start``)."""

    type: Literal["step"] = "step"
    step_time: NonNegative | None = None

    @model_validator(mode="after")
    def _check_time(self):
        if self.step_time is not None and "start" in self.model_fields_set:
            if self.start != self.step_time:
                raise ValueError("give step_time or start, not both")
        return self


class DoubletSignal(_SignalBase):
    """``+amplitude`` for ``width`` then ``-amplitude`` for ``width`` from ``start``."""

    type: Literal["doublet"] = "doublet"
    width: Positive


class Multistep3211Signal(_SignalBase):
    """3-2-1-1 multistep: +A, -A, +A, -A for 3, 2, 1, 1 ``clock_period`` from ``start``."""

    type: Literal["3211"] = "3211"
    clock_period: Positive


class TrapezoidSignal(_SignalBase):
    """Trapezoidal (servo) pulse, repeated every ``period`` if given.

    The sampled continuous pulse: linear ramp from offset to offset + amplitude over ``rise``,
    at offset + amplitude for ``hold``, linear ramp back over ``fall``, then offset.
    """

    type: Literal["trapezoid"] = "trapezoid"
    rise: NonNegative
    hold: NonNegative
    fall: NonNegative
    period: Positive | None = None

    @model_validator(mode="after")
    def _check_times(self):
        total = self.rise + self.hold + self.fall
        if total <= 0:
            raise ValueError("rise + hold + fall must be > 0")
        if self.period is not None and self.period < total:
            raise ValueError("period must be at least rise + hold + fall")
        return self


SignalConfig = Annotated[
    PrbsSignal
    | RandomBinarySignal
    | GaussianNoiseSignal
    | MultisineSignal
    | ChirpSignal
    | StepSignal
    | DoubletSignal
    | Multistep3211Signal
    | TrapezoidSignal,
    Field(discriminator="type"),
]

_ADAPTER: TypeAdapter = TypeAdapter(SignalConfig)


def parse_signal(data: Mapping) -> SignalConfig:
    """Validate a mapping (e.g. a YAML section) into a signal config.

    Parameters
    ----------
    data : Mapping
        Must hold ``type`` (one of ``SIGNAL_TYPES``) and that type's fields.

    Returns
    -------
    SignalConfig
        The validated model.

    Raises
    ------
    ConfigError
        Naming the first offending field; the pydantic error is chained.
    """
    try:
        return _ADAPTER.validate_python(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(["signal", *(str(p) for p in err["loc"])])
        raise ConfigError(
            f"{where}: {err['msg']}", hint=f"signal types: {', '.join(SIGNAL_TYPES)}"
        ) from exc
