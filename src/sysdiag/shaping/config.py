"""The ``shape:`` config section.

``shape:`` lists the command shapers to design from a model's modes, the command they shape and
how the result is judged (see :mod:`sysdiag.shaping.design` and :mod:`sysdiag.shaping.evaluate`).

Example::

    shape:
      command: {type: doublet, width: 2.0, amplitude: 0.2, start: 2.0}
      shapers:
        - {type: lowpass, order: 3, cutoff_hz: 0.1}
        - {type: bandstop, order: 3, band_hz: [0.2, 0.4]}
        - {type: zvd, modes: [1]}
        - {type: ei, freq_hz: [0.34], vtol: 0.05}
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, model_validator

from sysdiag.config.base import StrictModel

__all__ = [
    "FILTER_TYPES",
    "IMPULSE_TYPES",
    "SHAPER_TYPES",
    "CommandSpec",
    "RobustnessSpec",
    "ShapeConfig",
    "ShaperSpec",
]

Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Fraction = Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)]

#: Impulse shapers (Singer and Seering) and filters (scipy.signal designs).
IMPULSE_TYPES = ("zv", "zvd", "zvdd", "ei")
FILTER_TYPES = ("lowpass", "bandstop", "notch")
SHAPER_TYPES = FILTER_TYPES + IMPULSE_TYPES


class ShaperSpec(StrictModel):
    """One shaper.

    ``lowpass`` needs ``cutoff_hz``, ``bandstop`` needs ``band_hz`` (both Butterworth of
    ``order``; a band-stop of order n has 2n poles, as ``scipy.signal.butter``). ``notch`` and
    the impulse shapers target model modes: ``modes`` (1-based, in increasing frequency) or
    ``freq_hz`` (each matched to the nearest model mode within ``shape.mode_tol``); with
    ``damping_ratio`` next to ``freq_hz`` the modes are taken as given, without the model.
    Neither: every mode of the model. Several modes: the shapers are convolved.
    """

    type: Literal[SHAPER_TYPES]  # type: ignore[valid-type]
    label: str | None = Field(None, min_length=1)
    order: Annotated[int, Field(ge=1, le=12)] = 3
    cutoff_hz: Positive | None = None
    band_hz: tuple[Positive, Positive] | None = None
    modes: list[Annotated[int, Field(ge=1)]] | None = Field(None, min_length=1)
    freq_hz: list[Positive] | None = Field(None, min_length=1)
    damping_ratio: list[Annotated[float, Field(ge=0, lt=1)]] | None = None
    vtol: Fraction = 0.05
    q: Positive = 2.0

    @model_validator(mode="after")
    def _check(self) -> ShaperSpec:
        if self.type == "lowpass" and self.cutoff_hz is None:
            raise ValueError("a lowpass shaper needs cutoff_hz")
        if self.type == "bandstop":
            if self.band_hz is None:
                raise ValueError("a bandstop shaper needs band_hz: [low, high]")
            if self.band_hz[0] >= self.band_hz[1]:
                raise ValueError("band_hz must be [low, high] with low < high")
        if self.modes is not None and self.freq_hz is not None:
            raise ValueError("give modes or freq_hz, not both")
        if self.damping_ratio is not None:
            if self.freq_hz is None or len(self.damping_ratio) != len(self.freq_hz):
                raise ValueError("damping_ratio needs freq_hz with one value per frequency")
        return self

    @property
    def name(self) -> str:
        """The label, or the type when no label is given."""
        return self.label or self.type


class CommandSpec(StrictModel):
    """The command to shape: a doublet, a 3211 multistep or a step of ``amplitude`` at ``start``.

    ``width`` (doublet) and ``clock_period`` (3211) default to half the period of the model's
    lowest mode (rounded to samples), the command that excites it most.
    """

    type: Literal["doublet", "3211", "step"] = "doublet"
    amplitude: Annotated[float, Field(allow_inf_nan=False)] = 1.0
    start: NonNegative = 1.0
    width: Positive | None = None
    clock_period: Positive | None = None


class RobustnessSpec(StrictModel):
    """The robustness curve: the mode's true frequency scaled by ``1 + e``, ``|e| <= span``."""

    span: Fraction = 0.5
    points: Annotated[int, Field(ge=3, le=2001)] = 101
    band: Fraction = 0.2


class ShapeConfig(StrictModel):
    """Options of ``sysdiag shape``.

    Attributes
    ----------
    command : CommandSpec
        The command (``--command`` picks its type or a dataset file).
    shapers : list of ShaperSpec
        Default: ZV, ZVD, ZVDD and EI for every mode of the model.
    primary : str, optional
        Label of the shaper whose command is written to the dataset (default: the first).
    duration : float, optional
        Simulated length in seconds; default: the command, the longest shaper and ten time
        constants of the slowest pole.
    report_modes : int
        Frequencies at which the response spectrum is compared: the model's modes, then the
        largest other peaks of the unshaped response's spectrum, up to this many.
    mode_tol : float
        Relative distance within which a ``freq_hz`` matches a model mode.
    move_tol, settle_tol : float
        A command has finished moving once it stays within ``move_tol`` of its largest
        excursion from its final value; a response has settled once it stays within
        ``settle_tol`` of the unshaped response's largest excursion.
    peak_prominence_db : float
        Smallest prominence of a spectrum peak counted by ``report_modes``.
    robustness : RobustnessSpec
        The frequency-error span of the robustness curve.
    """

    command: CommandSpec = CommandSpec()
    shapers: list[ShaperSpec] = Field(
        default_factory=lambda: [ShaperSpec(type=t) for t in IMPULSE_TYPES]
    )
    primary: str | None = None
    duration: Positive | None = None
    report_modes: Annotated[int, Field(ge=1, le=20)] = 2
    mode_tol: Fraction = 0.1
    move_tol: Fraction = 0.02
    settle_tol: Fraction = 0.02
    peak_prominence_db: Positive = 3.0
    robustness: RobustnessSpec = RobustnessSpec()

    @model_validator(mode="after")
    def _check(self) -> ShapeConfig:
        if not self.shapers:
            raise ValueError("shapers: give at least one shaper")
        names = [s.name for s in self.shapers]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"shaper labels must be unique (repeated: {', '.join(dup)})")
        if self.primary is not None and self.primary not in names:
            raise ValueError(f"primary '{self.primary}' is not a shaper label ({', '.join(names)})")
        return self
