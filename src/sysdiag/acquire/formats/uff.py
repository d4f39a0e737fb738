"""Reader for Universal File Format dataset 58 (UFF58, ``.uff``/``.unv``), by ``pyuff``.

A UFF58 file is a sequence of records, one function each: its type (record 6 field 1: 1 time
response, 2 auto spectrum, 4 FRF, 6 coherence, ...), the response and reference node and
direction, the abscissa (even or uneven) and the ordinate's specific data type and units label
(records 8-10). :func:`read_records` turns every dataset 58 of a file into a :class:`Record`
with a channel name and SI unit; :func:`open_uff` plans the reading of the time-response
records (function type 1) as signals of one recording, for ``acquire --from file.uff``.

Channel names: a record whose ID line 2 is a channel name (``accel_m_s2``, as sysdiag writes
it; for an FRF ``output/input``) keeps it; otherwise the name is the node and direction,
``n<node><axis>`` (``n3+z``, ``n12-x``; ``n3`` for a scalar direction). Units: the ordinate
units label when it is a known unit (``g``, ``mm/s``, ``m/s2``: converted to SI, the factor
applied to the values), else the SI unit of the specific data type (8 displacement m, 11
velocity m/s, 12 acceleration m/s^2, 13 excitation force N, 15 pressure Pa).
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from sysdiag.acquire.formats.common import Plan, check_distinct, fail, resolve_column, short
from sysdiag.acquire.units import CONVERSIONS, normalize_unit

if TYPE_CHECKING:
    from sysdiag.acquire.importers import ImportConfig

#: UFF58 function types (record 6 field 1) sysdiag reads and writes.
FUNC_TIME, FUNC_AUTO, FUNC_CROSS, FUNC_FRF, FUNC_COHERENCE, FUNC_MULT_COHERENCE = 1, 2, 3, 4, 6, 26
#: Specific data type (records 8-10 field 1) -> (quantity, SI unit).
SPEC_TYPES = {
    0: ("other", ""),
    1: ("other", ""),
    8: ("displacement", "m"),
    9: ("force", "N"),
    11: ("velocity", "m/s"),
    12: ("acceleration", "m/s^2"),
    13: ("force", "N"),
    15: ("pressure", "Pa"),
    17: ("time", "s"),
    18: ("frequency", "Hz"),
}
#: Quantity -> specific data type written.
SPEC_OF_QUANTITY = {
    "displacement": 8,
    "velocity": 11,
    "acceleration": 12,
    "force": 13,
    "pressure": 15,
}
#: Direction code (record 6 fields 7 and 10) -> axis label; 0 is scalar.
DIRECTIONS = {1: "+x", 2: "+y", 3: "+z", 4: "+rx", 5: "+ry", 6: "+rz"}
DIRECTIONS.update({-k: "-" + v[1:] for k, v in list(DIRECTIONS.items())})
DIRECTIONS[0] = ""
#: Largest relative spread of the abscissa steps of an uneven time record taken as even.
EVEN_TOL = 1e-6
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_.+-]*(/[A-Za-z][A-Za-z0-9_.+-]*)?$")
_NONE = ("", "none")


@dataclass
class Record:
    """One UFF58 function in SI units.

    Attributes
    ----------
    func_type : int
        Record 6 field 1 (1 time, 2 auto spectrum, 4 FRF, 6 coherence ...).
    x : ndarray, shape (n,)
        Abscissa (s or Hz).
    data : ndarray, shape (n,)
        Ordinate, real or complex, scaled to SI by ``factor``.
    response, reference : str
        Channel names of the response and the reference (see the module docstring).
    response_unit, reference_unit : str
        SI units of the ordinate's numerator and denominator (``""`` when not known).
    response_quantity, reference_quantity : str
    nodes : dict
        ``rsp_node``, ``rsp_dir``, ``ref_node``, ``ref_dir`` as in the file.
    factor : float
        Factor applied to the file's values (1 when the units were SI already).
    ids : list of str
        ID lines 1-5.
    """

    func_type: int
    x: np.ndarray
    data: np.ndarray
    response: str
    reference: str
    response_unit: str
    reference_unit: str
    response_quantity: str
    reference_quantity: str
    nodes: dict = field(default_factory=dict)
    factor: float = 1.0
    ids: list = field(default_factory=list)


def node_name(node, direction) -> str:
    """``n<node><axis>``: the name of a node and direction (``n3+z``, ``n3`` for a scalar)."""
    return f"n{int(node)}{DIRECTIONS.get(int(direction), f'd{int(direction)}')}"


def _text(value) -> str:
    return str(value if value is not None else "").strip()


def _axis(dset: dict, prefix: str) -> tuple[str, str, float]:
    """(quantity, SI unit, factor to SI) of one axis (``ordinate``, ``orddenom``)."""
    spec = int(dset.get(f"{prefix}_spec_data_type", 0) or 0)
    quantity, unit = SPEC_TYPES.get(spec, ("other", ""))
    label = _text(dset.get(f"{prefix}_axis_units_lab"))
    if label.lower() not in _NONE:
        norm = normalize_unit(label.replace("**", "^"))
        if norm in CONVERSIONS:
            si, factor, q = CONVERSIONS[norm]
            return (q if quantity == "other" else quantity), si, float(factor)
    return quantity, unit, 1.0


def _names(dset: dict) -> tuple[str | None, str | None]:
    """Channel names from ID line 2 when it holds sysdiag's ``name`` or ``out/in``."""
    text = _text(dset.get("id2"))
    if text.lower() in _NONE or not _NAME_RE.match(text):
        return None, None
    out, _, inp = text.partition("/")
    return out, (inp or None)


def record_of(dset: dict, path: str, k: int) -> Record:
    """A :class:`Record` from a pyuff dataset-58 dictionary (``k``: its 0-based position)."""
    try:
        func = int(dset["func_type"])
        x = np.asarray(dset["x"], dtype=float)
        data = np.asarray(dset["data"])
    except (KeyError, TypeError, ValueError) as exc:
        raise fail(path, f"UFF58 record {k}: malformed ({short(exc, 80)})") from exc
    if x.shape != data.shape or x.ndim != 1 or x.size == 0:
        raise fail(path, f"UFF58 record {k}: {x.size} abscissa values for {data.size} ordinates")
    rq, ru, rf = _axis(dset, "ordinate")
    dq, du, df = _axis(dset, "orddenom") if func == FUNC_FRF else ("other", "", 1.0)
    if func == FUNC_FRF and dq == "other" and not du:
        # a denominator left unspecified by the writer: an FRF is per unit force
        dq, du = "force", "N"
    factor = rf / df
    nodes = {
        key: int(dset.get(key, 0) or 0) for key in ("rsp_node", "rsp_dir", "ref_node", "ref_dir")
    }
    out, inp = _names(dset)
    return Record(
        func_type=func,
        x=x,
        data=data * factor if factor != 1.0 else data,
        response=out or node_name(nodes["rsp_node"], nodes["rsp_dir"]),
        reference=inp or node_name(nodes["ref_node"], nodes["ref_dir"]),
        response_unit=ru,
        reference_unit=du,
        response_quantity=rq,
        reference_quantity=dq,
        nodes=nodes,
        factor=factor,
        ids=[_text(dset.get(f"id{i}")) for i in range(1, 6)],
    )


def read_records(file: str, path: str | None = None) -> list[Record]:
    """Every dataset 58 of a UFF file as a :class:`Record` (other datasets are skipped).

    Parameters
    ----------
    file : str
        The file to read.
    path : str, optional
        Name used in messages (default ``file``).

    Raises
    ------
    InputDataError
        Not a UFF file, unreadable records, or no dataset 58.
    """
    import pyuff

    path = path or file
    try:
        uff = pyuff.UFF(file)
        types = list(uff.get_set_types())
        sets = uff.read_sets() if types else []
    except Exception as exc:
        raise fail(path, f"not a readable UFF file ({short(exc, 100)})") from exc
    if isinstance(sets, dict):
        sets = [sets]
    out = [record_of(s, path, k) for k, s in enumerate(sets) if int(s.get("type", 0)) == 58]
    if not out:
        found = ", ".join(str(int(t)) for t in sorted(set(types))) or "none"
        raise fail(
            path, f"no UFF dataset 58 (function at nodal DOF) in the file (datasets: {found})"
        )
    return out


def abscissa_step(x: np.ndarray, path: str, what: str) -> float:
    """The even step of an abscissa, or InputDataError naming the record."""
    if x.size < 2:
        raise fail(path, f"{what}: a single abscissa value gives no sample step")
    steps = np.diff(x)
    dx = (x[-1] - x[0]) / (x.size - 1)
    if not (dx > 0 and np.all(np.abs(steps - dx) <= EVEN_TOL * abs(dx) + 1e-15 * abs(x).max())):
        raise fail(
            path,
            f"{what}: the abscissa is not evenly spaced (steps {steps.min():g} to {steps.max():g})",
        )
    return float(dx)


def open_uff(cfg: ImportConfig, path: str) -> Plan:
    """Plan the reading of the time-response records (function type 1) of a UFF58 file.

    Parameters
    ----------
    cfg : ImportConfig
        ``inputs``, ``outputs``: record names (see the module docstring) or 0-based indices
        among the time records.
    path : str
        File name used in messages.

    Returns
    -------
    Plan
        With ``ts`` from the abscissa step, ``t0`` its first value, the records' SI units and
        quantities.

    Raises
    ------
    InputDataError
        No time records, records of different lengths or steps, an unknown selection.
    """
    records = [r for r in read_records(cfg.path, path) if r.func_type == FUNC_TIME]
    if not records:
        raise fail(path, "no time-response record (UFF58 function type 1) in the file")
    names = [r.response for r in records]
    cols = [resolve_column(s, names, path, "record") for s in [*cfg.inputs, *cfg.outputs]]
    labels = [names[c] for c in cols]
    check_distinct(labels, None, path)
    first = records[cols[0]]
    ts = abscissa_step(first.x, path, f"record '{first.response}'")
    for c in cols[1:]:
        r = records[c]
        step = abscissa_step(r.x, path, f"record '{r.response}'")
        if r.x.size != first.x.size or abs(step - ts) > EVEN_TOL * ts:
            raise fail(
                path,
                f"record '{r.response}': {r.x.size} samples at {step:g} s, but "
                f"'{first.response}' has {first.x.size} at {ts:g} s",
            )
    data = np.column_stack([np.real(records[c].data).astype(float) for c in cols])
    n = data.shape[0]

    def blocks(size: int) -> Iterator:
        for start in range(0, n, size):
            yield start, None, data[start : start + size]

    return Plan(
        labels,
        None,
        blocks,
        ts=ts,
        t0=float(first.x[0]),
        n=n,
        units={names[c]: records[c].response_unit for c in cols},
        quantities={names[c]: records[c].response_quantity for c in cols},
        meta={"uff_nodes": {names[c]: records[c].nodes for c in cols}},
    )
