"""Sensor sensitivity and unit scaling of imported channels into SI units.

A scale is given per channel as ``NAME:SPEC`` (``--scale``) or ``NAME: SPEC`` under
``acquire.import.scale``. ``SPEC`` is one of:

* a unit of :data:`~sysdiag.acquire.units.CONVERSIONS` (``mm``, ``um``, ``in``, ``g``, ``kN``,
  ``lbf``, ``deg``, ``psi`` ...): the column holds values in that unit; they are converted to the
  SI unit (m, m/s^2, N, rad, Pa ...).
* a sensitivity ``NUMBER VOLTS/UNIT`` (``100mV/g``, ``10.2mV/N``, ``1V/(m/s^2)``): the sensor's
  output per physical unit. The column holds its voltage, in volts unless the channel's unit
  says otherwise (an ``_mV`` suffix, a file attribute); it is divided by the sensitivity and
  converted to SI.
* a gain ``NUMBER UNIT/VOLTS`` (``2.5N/V``, ``20mm/V``): physical units per volt, as a
  conditioning amplifier or load-cell calibration states it.
* a plain factor (``2.5``, ``-1``, ``1e-3``): multiplies the column; its unit stays.

After a unit, sensitivity or gain the channel's unit is the SI one and its quantity follows
from it; the dataset records the scale (:attr:`Scaled.record`).
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import dataclass

from sysdiag.acquire.units import CONVERSIONS, normalize_unit

_NUMBER = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(.*?)\s*$")
_EXAMPLES = "100mV/g, 2.5N/V, mm, g, 2.5"
_SOME_UNITS = "mm, um, in, m/s^2, g, N, kN, lbf, V, mV, deg, Pa, psi"


@dataclass(frozen=True)
class ScaleSpec:
    """A parsed scale.

    Attributes
    ----------
    text : str
        The spec as written.
    kind : {"unit", "sensitivity", "gain", "factor"}
    number : float or None
        The sensitivity, gain or factor as written (``100`` of ``100mV/g``).
    unit : str or None
        The column's unit (kind ``"unit"``), or the physical unit of a sensitivity or gain.
    volts : str or None
        The voltage unit of a sensitivity or gain (``"mV"``).
    """

    text: str
    kind: str
    number: float | None = None
    unit: str | None = None
    volts: str | None = None


@dataclass(frozen=True)
class Scaled:
    """A scale resolved for one channel.

    Attributes
    ----------
    factor : float
        Multiplies the column as stored in the file.
    unit : str
        The channel's unit after scaling.
    quantity : str or None
        Its quantity, ``None`` for a plain factor (unchanged).
    record : dict
        Provenance for the dataset: ``spec``, ``kind``, ``from_unit``, ``unit``, ``factor`` and,
        for a sensitivity or gain, ``sensitivity``/``gain`` with its ``..._unit``.
    """

    factor: float
    unit: str
    quantity: str | None
    record: dict


def _known_unit(text: str, what: str) -> str:
    unit = normalize_unit(text.strip().removeprefix("(").removesuffix(")"))
    if unit in CONVERSIONS:
        return unit
    close = difflib.get_close_matches(unit, list(CONVERSIONS), n=1, cutoff=0.6)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    raise ValueError(
        f"unknown {what} '{text.strip()}'{hint} (known: {_SOME_UNITS} ...: "
        "sysdiag.acquire.units.CONVERSIONS)"
    )


def _is_voltage(text: str) -> bool:
    entry = CONVERSIONS.get(normalize_unit(text.strip()))
    return entry is not None and entry[2] == "voltage"


def parse_scale(spec: str | float | int) -> ScaleSpec:
    """Parse a scale spec (see the module docstring).

    Parameters
    ----------
    spec : str or number
        ``"100mV/g"``, ``"2.5N/V"``, ``"mm"``, ``"g"``, ``2.5`` ...

    Returns
    -------
    ScaleSpec

    Raises
    ------
    ValueError
        With a one-line reason: empty, unknown unit, zero or non-finite number, a number with
        a unit that is neither a sensitivity nor a gain.

    Examples
    --------
    >>> parse_scale("100mV/g")
    ScaleSpec(text='100mV/g', kind='sensitivity', number=100.0, unit='g', volts='mV')
    >>> parse_scale("mm").kind, parse_scale(2.5).number
    ('unit', 2.5)
    """
    if isinstance(spec, bool):
        raise ValueError(f"not a scale (e.g. {_EXAMPLES})")
    text = str(spec).strip()
    if not text:
        raise ValueError(f"empty scale (e.g. {_EXAMPLES})")
    m = _NUMBER.fullmatch(text)
    if m is None:
        if "/" in text and _is_voltage(text.split("/", 1)[0]):
            raise ValueError("a sensitivity needs a number (e.g. 100mV/g)")
        return ScaleSpec(text, "unit", unit=_known_unit(text, "unit"))
    number = float(m.group(1))
    if not math.isfinite(number) or number == 0:
        raise ValueError("the number must be finite and non-zero")
    rest = m.group(2)
    if not rest:
        return ScaleSpec(text, "factor", number=number)
    if rest.startswith("*"):
        rest = rest[1:].strip()
    if "/" in rest:
        head, tail = rest.split("/", 1)
        if _is_voltage(head):
            unit = _known_unit(tail, "unit of the sensitivity")
            return ScaleSpec(text, "sensitivity", number, unit, normalize_unit(head.strip()))
        head, tail = rest.rsplit("/", 1)
        if _is_voltage(tail):
            unit = _known_unit(head, "unit of the gain")
            return ScaleSpec(text, "gain", number, unit, normalize_unit(tail.strip()))
    raise ValueError(
        "a number with a unit is a sensitivity VOLTS/UNIT (100mV/g) or a gain UNIT/VOLTS (2.5N/V)"
    )


def apply_scale(spec: ScaleSpec, unit: str) -> Scaled:
    """The factor and SI unit of ``spec`` for a channel recorded in ``unit``.

    Parameters
    ----------
    spec : ScaleSpec
        From :func:`parse_scale`.
    unit : str
        The channel's unit before scaling (``""`` if unknown). A sensitivity or gain reads
        the column in this voltage unit, in volts if it is empty; a unit spec replaces it;
        a plain factor keeps it.

    Returns
    -------
    Scaled

    Raises
    ------
    ValueError
        A sensitivity or gain for a channel whose unit is not a voltage.

    Examples
    --------
    >>> s = apply_scale(parse_scale("100mV/g"), "")
    >>> round(s.factor, 12), s.unit, s.quantity
    (98.0665, 'm/s^2', 'acceleration')
    """
    record: dict = {"spec": spec.text, "kind": spec.kind}
    if spec.kind == "factor":
        record |= {"from_unit": unit, "unit": unit, "factor": spec.number}
        return Scaled(float(spec.number), unit, None, record)
    si_unit, to_si, quantity = CONVERSIONS[spec.unit]
    if spec.kind == "unit":
        record |= {"from_unit": spec.unit, "unit": si_unit, "factor": to_si}
        return Scaled(to_si, si_unit, quantity, record)
    raw = normalize_unit(unit) if unit else "V"
    if not _is_voltage(raw):
        raise ValueError(
            f"a {spec.kind} in {spec.volts}/{spec.unit} reads a voltage, but the channel is in "
            f"'{unit}'"
        )
    raw_to_volts, volts = CONVERSIONS[raw][1], CONVERSIONS[spec.volts][1]
    if spec.kind == "sensitivity":
        # physical (SI) = raw volts / (number * volts-per-unit / SI-per-unit)
        factor = raw_to_volts * to_si / (spec.number * volts)
        record |= {"sensitivity": spec.number, "sensitivity_unit": f"{spec.volts}/{spec.unit}"}
    else:
        factor = raw_to_volts / volts * spec.number * to_si
        record |= {"gain": spec.number, "gain_unit": f"{spec.unit}/{spec.volts}"}
    record |= {"from_unit": raw, "unit": si_unit, "factor": factor}
    return Scaled(factor, si_unit, quantity, record)
