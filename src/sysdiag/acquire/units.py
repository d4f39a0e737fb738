"""Units and quantities of recorded channels read from their column names.

A DAQ, LabVIEW or a spreadsheet names a column with its unit: ``force_N``, ``disp_m``,
``vel_m_s``, ``accel_m_s2``, ``u_V``, ``pitch_rad``, ``temp_degC`` (the form sysdiag itself writes,
:func:`sysdiag.data.column_name`). :data:`UNIT_SUFFIXES` is the documented table of suffixes
understood on import; the longest matching suffix wins (``_m_s2`` before ``_m_s`` before ``_m``).
A unit given in the config (``acquire.import.units``), on the command line
(``--input NAME:QUANTITY:UNIT``) or in the file's attributes takes precedence.
"""

from __future__ import annotations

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

#: Unit -> quantity, for a unit given without a quantity.
QUANTITY_OF_UNIT = {unit: quantity for unit, quantity in UNIT_SUFFIXES.values()}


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
