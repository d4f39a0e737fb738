"""What a ``shape`` run simulates: the model's channel as a :class:`Plant`, the command, and
how long the simulation runs.

* :func:`model_plant`: the model's channel pair as ``num / den`` normalised by ``den[0]``, with
  its modes (the complex pole pairs of :func:`sysdiag.modal.analysis.channel_modal`, numbered
  from 1 by frequency);
* the command is a doublet, a 3211 or a step (:func:`command_signal`; the default doublet
  half-width and 3211 clock put the command's spectral peak on the lowest mode,
  ``DOUBLET_PEAK / fn``), or a recorded command held at its last value (:func:`held_command`);
* the simulation runs for ``shape.duration`` or, by default, until the slowest pole of the model
  and of every shaper has decayed (:func:`simulation_tail`, ``TAIL_TIME_CONSTANTS`` time
  constants); a run over ``MAX_SAMPLES`` samples is refused.
"""

from __future__ import annotations

import numpy as np

from sysdiag.errors import InputDataError
from sysdiag.model.poles import slowest_time_constant
from sysdiag.shaping.config import ShapeConfig
from sysdiag.shaping.design import Shaper, TargetMode
from sysdiag.shaping.evaluate import Plant

#: Simulated tail: this many time constants of the slowest pole of the model and shapers.
TAIL_TIME_CONSTANTS = 10.0
#: A doublet of half-width w has its spectral peak at DOUBLET_PEAK / w: the default width
#: puts it on the lowest mode; the 3211's clock uses the same rule.
DOUBLET_PEAK = 0.371
MAX_SAMPLES = 2_000_000
COMMAND_TYPES = ("doublet", "3211", "step")


def model_plant(model, i: int = 0, j: int = 0) -> Plant:
    """Channel pair ``(i, j)`` of a model with its modes (1-based indices by frequency).

    Parameters
    ----------
    model : Model
    i, j : int, optional
        Output and input index (the first pair by default).

    Returns
    -------
    Plant
    """
    from sysdiag.modal.analysis import channel_modal

    num, den = model.transfer(i, j)
    num, den = np.asarray(num, float), np.asarray(den, float)
    modes = [
        TargetMode(m["freq_hz"], m["damping_ratio"], k + 1)
        for k, m in enumerate(channel_modal(model, i, j).modes)
    ]
    return Plant(num / den[0], den / den[0], float(model.ts), modes)


def shaper_slow_time(sh: Shaper) -> float:
    """The time a shaper takes to settle: an FIR shaper's duration, an IIR filter's slowest
    time constant (``ts`` when it has no pole inside the unit circle)."""
    if sh.is_fir:
        return sh.duration_s
    return slowest_time_constant(np.concatenate([np.roots(s[3:]) for s in sh.sos]), sh.ts)


def simulation_tail(plant: Plant, shapers: list[Shaper]) -> float:
    """Seconds simulated after the command: ``TAIL_TIME_CONSTANTS`` times the slowest time of
    the plant plus that of the slowest shaper."""
    slow = plant.slow_time() + max(shaper_slow_time(s) for s in shapers)
    return TAIL_TIME_CONSTANTS * slow


def check_length(duration: float, ts: float) -> None:
    """Refuse a simulation of more than ``MAX_SAMPLES`` samples.

    Raises
    ------
    InputDataError
        With a hint to set ``shape.duration`` (a mode without damping never decays).
    """
    if duration / ts > MAX_SAMPLES:
        raise InputDataError(
            f"shape: {duration:.6g} s at ts = {ts:g} s is over {MAX_SAMPLES} samples",
            hint="set shape.duration; a mode with almost no damping never decays",
        )


def command_signal(sc: ShapeConfig, kind: str, plant: Plant, tail: float) -> tuple:
    """The configured doublet / 3211 / step at the plant's sample time, with its spec.

    Parameters
    ----------
    sc : ShapeConfig
        Its ``command`` (amplitude, start, width or clock period) and ``duration``.
    kind : {"doublet", "3211", "step"}
    plant : Plant
    tail : float
        Seconds simulated after the command (:func:`simulation_tail`) unless
        ``shape.duration`` is set.

    Returns
    -------
    (ndarray, dict)
        The samples and the signal spec given to :func:`sysdiag.signals.generate.generate`.
    """
    from sysdiag.signals.generate import generate

    spec = sc.command
    ts = plant.ts
    f0 = plant.modes[0].freq_hz if plant.modes else 0.1 / ts
    rule = max(ts, round(DOUBLET_PEAK / f0 / ts) * ts)
    sig = {"type": kind, "amplitude": spec.amplitude, "start": spec.start}
    active = 0.0
    if kind == "doublet":
        sig["width"] = spec.width if spec.width is not None else rule
        active = 2 * sig["width"]
    elif kind == "3211":
        sig["clock_period"] = spec.clock_period if spec.clock_period is not None else rule
        active = 7 * sig["clock_period"]
    duration = sc.duration or spec.start + active + tail
    check_length(duration, ts)
    sig["duration"] = duration
    return generate(sig, ts), sig


def held_command(u: np.ndarray, ts: float, duration: float | None, tail: float) -> np.ndarray:
    """A recorded command held at its last value to ``duration`` s, or for ``tail`` s more.

    Raises
    ------
    InputDataError
        The held command is over ``MAX_SAMPLES`` samples (:func:`check_length`).
    """
    u = np.asarray(u, dtype=float)
    extra = duration - u.size * ts if duration else tail
    n_extra = max(0, int(round(extra / ts)))
    check_length((u.size + n_extra) * ts, ts)
    return np.concatenate([u, np.full(n_extra, u[-1])])
