"""Units and quantities of recorded channels read from their column names.

A DAQ, LabVIEW or a spreadsheet names a column with its unit: ``force_N``, ``disp_m``,
``vel_m_s``, ``accel_m_s2``, ``u_V``, ``pitch_rad``, ``temp_degC`` (the form sysdiag itself writes,
:func:`sysdiag.data.column_name`). :data:`UNIT_SUFFIXES` is the documented table of suffixes
understood on import; the longest matching suffix wins (``_m_s2`` before ``_m_s`` before ``_m``).
A unit given on the command line (``--input NAME:QUANTITY:UNIT``) or in the config
(``acquire.import.units``) takes precedence over the file's attributes (TDMS ``unit_string``, LVM
``Y_Unit_Label``, HDF5 ``unit``/``units``, a MAT ``units`` struct or cell), and those over the
suffix. :data:`CONVERSIONS` is the one table of units and their factors to SI, used by the
sensor scaling of :mod:`sysdiag.acquire.scaling`; :func:`normalize_unit` maps the spellings
found in files (``Volts``, ``m/s2``, ``µm``) to the table's.
"""

from __future__ import annotations

import math

#: Column-name suffix -> (unit, quantity).
UNIT_SUFFIXES: dict[str, tuple[str, str]] = {
    "N": ("N", "force"),
    "kN": ("kN", "force"),
    "lbf": ("lbf", "force"),
    "m": ("m", "displacement"),
    "mm": ("mm", "displacement"),
    "um": ("um", "displacement"),
    "m_s": ("m/s", "velocity"),
    "mm_s": ("mm/s", "velocity"),
    "m_s2": ("m/s^2", "acceleration"),
    "g": ("g", "acceleration"),
    "V": ("V", "voltage"),
    "mV": ("mV", "voltage"),
    "A": ("A", "current"),
    "mA": ("mA", "current"),
    "Nm": ("N m", "torque"),
    "N_m": ("N m", "torque"),
    "rad": ("rad", "angle"),
    "deg": ("deg", "angle"),
    "rad_s": ("rad/s", "angular_velocity"),
    "deg_s": ("deg/s", "angular_velocity"),
    "rpm": ("rpm", "angular_velocity"),
    "degC": ("degC", "temperature"),
    "K": ("K", "temperature"),
    "Pa": ("Pa", "pressure"),
    "kPa": ("kPa", "pressure"),
    "bar": ("bar", "pressure"),
}

#: Standard gravity in m/s^2 (1 g), exact by definition.
STANDARD_GRAVITY = 9.80665
#: International inch and pound-force (0.45359237 kg times standard gravity), exact.
INCH = 0.0254
POUND_FORCE = 0.45359237 * STANDARD_GRAVITY

#: Unit -> (SI unit, factor to SI, quantity): a value ``x`` in the unit is ``x * factor`` in
#: the SI unit. Only multiplicative units are listed: degC is its own unit (no offset to K).
CONVERSIONS: dict[str, tuple[str, float, str]] = {
    "N": ("N", 1.0, "force"),
    "mN": ("N", 1e-3, "force"),
    "kN": ("N", 1e3, "force"),
    "lbf": ("N", POUND_FORCE, "force"),
    "kgf": ("N", STANDARD_GRAVITY, "force"),
    "m": ("m", 1.0, "displacement"),
    "cm": ("m", 1e-2, "displacement"),
    "mm": ("m", 1e-3, "displacement"),
    "um": ("m", 1e-6, "displacement"),
    "in": ("m", INCH, "displacement"),
    "mil": ("m", 1e-3 * INCH, "displacement"),
    "ft": ("m", 12 * INCH, "displacement"),
    "m/s": ("m/s", 1.0, "velocity"),
    "mm/s": ("m/s", 1e-3, "velocity"),
    "in/s": ("m/s", INCH, "velocity"),
    "m/s^2": ("m/s^2", 1.0, "acceleration"),
    "mm/s^2": ("m/s^2", 1e-3, "acceleration"),
    "in/s^2": ("m/s^2", INCH, "acceleration"),
    "g": ("m/s^2", STANDARD_GRAVITY, "acceleration"),
    "mg": ("m/s^2", 1e-3 * STANDARD_GRAVITY, "acceleration"),
    "V": ("V", 1.0, "voltage"),
    "mV": ("V", 1e-3, "voltage"),
    "uV": ("V", 1e-6, "voltage"),
    "A": ("A", 1.0, "current"),
    "mA": ("A", 1e-3, "current"),
    "uA": ("A", 1e-6, "current"),
    "N m": ("N m", 1.0, "torque"),
    "N mm": ("N m", 1e-3, "torque"),
    "kN m": ("N m", 1e3, "torque"),
    "lbf in": ("N m", POUND_FORCE * INCH, "torque"),
    "lbf ft": ("N m", POUND_FORCE * 12 * INCH, "torque"),
    "rad": ("rad", 1.0, "angle"),
    "mrad": ("rad", 1e-3, "angle"),
    "deg": ("rad", math.pi / 180, "angle"),
    "rad/s": ("rad/s", 1.0, "angular_velocity"),
    "deg/s": ("rad/s", math.pi / 180, "angular_velocity"),
    "rpm": ("rad/s", 2 * math.pi / 60, "angular_velocity"),
    "degC": ("degC", 1.0, "temperature"),
    "K": ("K", 1.0, "temperature"),
    "Pa": ("Pa", 1.0, "pressure"),
    "kPa": ("Pa", 1e3, "pressure"),
    "MPa": ("Pa", 1e6, "pressure"),
    "mbar": ("Pa", 1e2, "pressure"),
    "bar": ("Pa", 1e5, "pressure"),
    "psi": ("Pa", POUND_FORCE / INCH**2, "pressure"),
}

#: Other spellings of the units of :data:`CONVERSIONS` (as DAQ software writes them). Matched
#: exactly, then ignoring case (so ``volts``, ``NEWTONS``; never ``MV`` for ``mV``: symbols
#: are matched exactly only).
UNIT_ALIASES: dict[str, str] = {
    "µm": "um",
    "μm": "um",
    "µV": "uV",
    "μV": "uV",
    "µA": "uA",
    "m/s2": "m/s^2",
    "m/s**2": "m/s^2",
    "m/s²": "m/s^2",
    "m s^-2": "m/s^2",
    "mm/s2": "mm/s^2",
    "in/s2": "in/s^2",
    "Nm": "N m",
    "N.m": "N m",
    "N*m": "N m",
    "N·m": "N m",
    "Nmm": "N mm",
    "kNm": "kN m",
    "°": "deg",
    "°/s": "deg/s",
    "°C": "degC",
    "gn": "g",
    "g0": "g",
    "lb": "lbf",
    "inch": "in",
}
_WORD_ALIASES: dict[str, str] = {
    "volt": "V",
    "volts": "V",
    "millivolts": "mV",
    "amp": "A",
    "amps": "A",
    "amperes": "A",
    "milliamps": "mA",
    "newton": "N",
    "newtons": "N",
    "kilonewtons": "kN",
    "pounds": "lbf",
    "pound-force": "lbf",
    "pounds-force": "lbf",
    "kilogramforce": "kgf",
    "meter": "m",
    "meters": "m",
    "metre": "m",
    "metres": "m",
    "millimeters": "mm",
    "millimetres": "mm",
    "inches": "in",
    "meterspersecond": "m/s",
    "meterspersecondsquared": "m/s^2",
    "inchespersecond": "in/s",
    "inchespersecondsquared": "in/s^2",
    "newtonmeters": "N m",
    "radians": "rad",
    "degrees": "deg",
    "degc": "degC",
    "degreesc": "degC",
    "kelvin": "K",
    "kelvins": "K",
    "pascal": "Pa",
    "pascals": "Pa",
    "kilopascals": "kPa",
}

#: Unit -> quantity, for a unit given without a quantity.
QUANTITY_OF_UNIT = {
    **{unit: quantity for unit, (_, _, quantity) in CONVERSIONS.items()},
    **{unit: quantity for unit, quantity in UNIT_SUFFIXES.values()},
}


def normalize_unit(text: str) -> str:
    """The :data:`CONVERSIONS` spelling of a unit read from a file, else the text stripped.

    Parameters
    ----------
    text : str
        A unit as a file or a user writes it: ``"Volts"``, ``"m/s2"``, ``"µm"``, ``"N"``.

    Returns
    -------
    str
        ``"V"``, ``"m/s^2"``, ``"um"``, ``"N"``; an unknown unit is returned as it is (stripped).

    Examples
    --------
    >>> normalize_unit("Newtons"), normalize_unit("m/s²"), normalize_unit("mV")
    ('N', 'm/s^2', 'mV')
    """
    unit = str(text).strip()
    if unit in CONVERSIONS:
        return unit
    if unit in UNIT_ALIASES:
        return UNIT_ALIASES[unit]
    # Words only: a short symbol's case matters (mV is not MV).
    word = unit.lower().replace("_", "").replace(" ", "")
    return _WORD_ALIASES.get(word, unit) if len(unit) > 2 else unit


def unit_from_name(label: str) -> tuple[str, str, str] | None:
    """Split a column name that ends in a unit suffix of :data:`UNIT_SUFFIXES`.

    Parameters
    ----------
    label : str
        The column name, e.g. ``"accel_m_s2"``.

    Returns
    -------
    tuple of str or None
        ``(name, unit, quantity)``, e.g. ``("accel", "m/s^2", "acceleration")``; None when the
        name has no known suffix (or is nothing but one).
    """
    for suffix in sorted(UNIT_SUFFIXES, key=len, reverse=True):
        tail = f"_{suffix}"
        if label.endswith(tail) and len(label) > len(tail):
            unit, quantity = UNIT_SUFFIXES[suffix]
            return label[: -len(tail)], unit, quantity
    return None
