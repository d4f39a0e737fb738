"""The fleet artifact: one HDF5 table of every unit's records plus its JSON summary.

``fleet.h5``: root attributes ``kind`` (``"fleet"``), ``schema_version`` and ``envelope``
(JSON); group ``rows`` with one dataset per column of :data:`COLUMNS`, one entry per record
(strings UTF-8, a missing number NaN, a missing flag -1). ``pandas`` reads it as
``pd.DataFrame(read_fleet_table(path)[0])``.

``fleet.json``: the same envelope, the fleet statistics, the ranking and the rows. Both files
are written together or not at all (:func:`~sysdiag.artifacts.atomic.write_all`).
"""

from __future__ import annotations

import math
import os
from pathlib import Path

from sysdiag.artifacts.atomic import text_writer, write_all
from sysdiag.artifacts.envelope import check_envelope
from sysdiag.artifacts.jsonio import dumps, dumps_compact
from sysdiag.errors import InputDataError

#: The fleet table's columns and their types (``str``, ``int``, ``float``, ``flag``).
COLUMNS = (
    ("unit", "str"),
    ("record", "str"),
    ("verdict", "str"),
    ("exit_code", "int"),
    ("fault_kind", "str"),
    ("change_percent", "float"),
    ("ci_low", "float"),
    ("ci_high", "float"),
    ("fault", "str"),
    ("alarm_time", "float"),
    ("since", "float"),
    ("detectors", "str"),
    ("p_value", "float"),
    ("false_alarm_rate", "float"),
    ("fleet_alarm", "flag"),
    ("statistic_ratio", "float"),
    ("error", "str"),
)


def write_fleet(
    table_path: str | os.PathLike,
    summary_path: str | os.PathLike,
    rows: list[dict],
    summary: dict,
    envelope: dict,
) -> None:
    """Write the fleet table (HDF5) and its summary (JSON), both or neither.

    Parameters
    ----------
    table_path : path-like
        ``.h5`` file of the table.
    summary_path : path-like
        ``.json`` file of the summary.
    rows : list of dict
        One per record, with the keys of :data:`COLUMNS`.
    summary : dict
        JSON-ready summary (the envelope is added).
    envelope : dict
        The artifact's envelope (kind ``fleet``).
    """
    write_all(
        [
            (table_path, lambda tmp: _write_table(tmp, rows, envelope)),
            (summary_path, text_writer(dumps({"envelope": envelope, **summary}))),
        ]
    )


def _write_table(path: Path, rows: list[dict], envelope: dict) -> None:
    import h5py
    import numpy as np

    with h5py.File(path, "w") as f:
        f.attrs["kind"] = "fleet"
        f.attrs["schema_version"] = envelope["schema_version"]
        f.attrs["envelope"] = dumps_compact(envelope)
        group = f.create_group("rows")
        for name, kind in COLUMNS:
            values = [row.get(name) for row in rows]
            if kind == "str":
                data = np.array(["" if v is None else str(v) for v in values], dtype=object)
                group.create_dataset(name, data=data, dtype=h5py.string_dtype("utf-8"))
            elif kind == "int":
                group.create_dataset(name, data=np.array([int(v or 0) for v in values], "i4"))
            elif kind == "flag":
                flags = [-1 if v is None else int(bool(v)) for v in values]
                group.create_dataset(name, data=np.array(flags, dtype="i1"))
            else:
                nums = [math.nan if v is None else float(v) for v in values]
                group.create_dataset(name, data=np.array(nums, dtype="f8"))


def read_fleet_table(path: str | os.PathLike) -> tuple[list[dict], dict]:
    """Read a fleet table back.

    Returns
    -------
    rows : list of dict
        One per record (NaN and -1 read back as None).
    envelope : dict

    Raises
    ------
    InputDataError
        Not a readable fleet artifact (one line naming the file).
    """
    import json

    import h5py

    p = Path(path)
    if not p.is_file():
        raise InputDataError(f"{p}: fleet table not found")
    try:
        with h5py.File(p, "r") as f:
            envelope = check_envelope(json.loads(f.attrs["envelope"]), "fleet", p)
            group = f["rows"]
            columns = {name: group[name][()] for name, _ in COLUMNS if name in group}
    except (OSError, KeyError, ValueError) as exc:
        raise InputDataError(f"{p}: not a readable fleet table ({exc})") from exc
    n = len(next(iter(columns.values()))) if columns else 0
    kinds = dict(COLUMNS)
    rows = []
    for i in range(n):
        row = {}
        for name, values in columns.items():
            v = values[i]
            if kinds[name] == "str":
                row[name] = v.decode("utf-8") if isinstance(v, bytes) else str(v)
            elif kinds[name] == "int":
                row[name] = int(v)
            elif kinds[name] == "flag":
                row[name] = None if v < 0 else bool(v)
            else:
                row[name] = None if math.isnan(v) else float(v)
        rows.append(row)
    return rows, envelope
