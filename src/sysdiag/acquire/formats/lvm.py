"""Reader for LabVIEW Measurement files (``.lvm``, writer version 1 and 2).

Layout: a file header starting with the line ``LabVIEW Measurement`` and ending with
``***End_of_Header***``, then per segment a channel header (``Channels``, ``Samples``,
``Y_Unit_Label``, ``X0``, ``Delta_X`` ... one value per channel) ending with
``***End_of_Header***``, a column-name line (``X_Value``, channel names, ``Comment``) and the
data rows. ``Separator`` (Tab or Comma) and ``Decimal_Separator`` come from the file header.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from sysdiag.acquire.formats.common import (
    Block,
    Plan,
    check_distinct,
    fail,
    resolve_column,
    show,
    time_scale,
    to_float,
)

if TYPE_CHECKING:
    from sysdiag.acquire.importers import ImportConfig

END = "***End_of_Header***"
MAGIC = "LabVIEW Measurement"
_MAX_HEADER_LINES = 2000
_SEGMENT_KEYS = {
    "Channels",
    "Samples",
    "Date",
    "Time",
    "Y_Unit_Label",
    "X_Dimension",
    "X0",
    "Delta_X",
    "Notes",
    "Test_Name",
    "Test_Numbers",
    "UUT_Part_Number",
    "UUT_Serial_Number",
    "UUT_Name",
    END,
}


class _Lines:
    """Numbered line iterator over a text file (latin-1: never fails to decode)."""

    def __init__(self, file: str):
        self.fh = open(file, encoding="latin-1", newline=None)  # noqa: SIM115
        self.number = 0

    def next(self) -> str | None:
        line = self.fh.readline()
        if not line:
            return None
        self.number += 1
        return line.rstrip("\r\n")

    def close(self) -> None:
        self.fh.close()


def _fields(line: str, sep: str | None) -> list[str]:
    if sep is None:  # file header: the separator is not known yet
        sep = "\t" if "\t" in line else ","
    return line.split(sep)


def _read_block(lines: _Lines, sep: str | None, path: str, what: str) -> dict[str, list[str]]:
    """Key/value lines up to ``***End_of_Header***``."""
    out: dict[str, list[str]] = {}
    for _ in range(_MAX_HEADER_LINES):
        line = lines.next()
        if line is None:
            raise fail(path, f"ends inside the {what} (no '{END}')")
        parts = _fields(line, sep)
        key = parts[0].strip()
        if key == END:
            return out
        if key:
            out.setdefault(key, [p.strip() for p in parts[1:]])
    raise fail(path, f"{what} longer than {_MAX_HEADER_LINES} lines (no '{END}')")


def _parse_header(file: str, path: str):
    lines = _Lines(file)
    try:
        first = lines.next()
        if first is None or not first.strip().startswith(MAGIC):
            raise fail(path, f"not a LabVIEW measurement file (first line is not '{MAGIC}')")
        head = _read_block(lines, None, path, "file header")
        sep = {"tab": "\t", "comma": ","}.get((head.get("Separator") or ["Tab"])[0].lower())
        if sep is None:
            raise fail(path, f"header field 'Separator': {show(head['Separator'][0])} unknown")
        dec = (head.get("Decimal_Separator") or ["."])[0] or "."
        if dec not in (".", ","):
            raise fail(path, f"header field 'Decimal_Separator': {show(dec)} unknown")
        seg = _read_block(lines, sep, path, "channel header")
        while True:
            names_line = lines.next()
            if names_line is None:
                raise fail(path, "has no column-name line after the channel header")
            if names_line.strip():
                break
        names = [n.strip() for n in names_line.split(sep)]
        while names and names[-1] in ("", "Comment"):
            names.pop()
        if not names or all(_numberlike(n, dec) for n in names):
            raise fail(path, f"line {lines.number}: expected the column names, got data")
        return sep, dec, seg, names, lines.number
    finally:
        lines.close()


def _numberlike(text: str, dec: str) -> bool:
    try:
        to_float(text, dec)
    except ValueError:
        return False
    return True


def _header_float(seg: dict, key: str, dec: str, path: str) -> float | None:
    for value in seg.get(key, []):
        if value:
            try:
                x = to_float(value, dec)
            except ValueError:
                raise fail(path, f"header field '{key}': {show(value)} is not a number") from None
            return x if np.isfinite(x) else None
    return None


def open_lvm(cfg: ImportConfig, path: str) -> Plan:
    """Plan the reading of a LabVIEW Measurement text file."""
    sep, dec, seg, names, data_line = _parse_header(cfg.path, path)
    cols = [resolve_column(s, names, path) for s in [*cfg.inputs, *cfg.outputs]]
    t_col, scale = None, 1.0
    if cfg.time is not None:
        t_col = resolve_column(cfg.time, names, path)
        scale = time_scale(names[t_col]) or 1.0
    elif "X_Value" in names:
        t_col = names.index("X_Value")
    elif time_scale(names[0]) is not None:
        t_col, scale = 0, time_scale(names[0])
    labels = [names[c] for c in cols]
    check_distinct(labels, names[t_col] if t_col is not None else None, path)
    ts = _header_float(seg, "Delta_X", dec, path)
    units = {}
    y_names = [n for n in names if n != "X_Value"]
    for name, unit in zip(y_names, seg.get("Y_Unit_Label", []), strict=False):
        if unit:
            units[name] = unit

    def blocks(size: int) -> Iterator[Block]:
        yield from _lvm_blocks(cfg.path, path, sep, dec, names, data_line, cols, t_col, scale, size)

    return Plan(
        labels,
        names[t_col] if t_col is not None else None,
        blocks,
        ts=ts if ts and ts > 0 else None,
        t0=_header_float(seg, "X0", dec, path) or 0.0,
        units=units,
        time_note="the file has no X_Value column",
    )


def _lvm_blocks(file, path, sep, dec, names, data_line, cols, t_col, scale, size):
    lines = _Lines(file)
    try:
        for _ in range(data_line):
            lines.next()
        want = [*cols, *([t_col] if t_col is not None else [])]
        need = max(want) + 1
        rows: list[list[float]] = []
        row0 = 0
        while True:
            line = lines.next()
            if line is None:
                break
            if not line.strip():
                continue
            cells = line.split(sep)
            if cells[0].strip() in _SEGMENT_KEYS:
                _next_segment(lines, sep, path, names, cells)
                continue
            if len(cells) < need:
                cells = cells + [""] * (need - len(cells))
            row = []
            for c in want:
                try:
                    row.append(to_float(cells[c], dec))
                except ValueError:
                    r = row0 + len(rows) + 1
                    cell = show(cells[c].strip())
                    msg = f"column '{names[c]}' row {r}: {cell} is not a number"
                    raise fail(path, msg) from None
            rows.append(row)
            if len(rows) == size:
                yield _block(row0, rows, len(cols), t_col, scale)
                row0 += len(rows)
                rows = []
        if rows:
            yield _block(row0, rows, len(cols), t_col, scale)
            row0 += len(rows)
        if row0 == 0:
            raise fail(path, "has no data rows")
    finally:
        lines.close()


def _next_segment(lines: _Lines, sep: str, path: str, names: list[str], cells: list[str]) -> None:
    """Skip a further segment's channel header and check its column names."""
    start = lines.number
    if cells[0].strip() != END:
        _read_block(lines, sep, path, f"channel header at line {start}")
    while True:
        line = lines.next()
        if line is None:
            return
        if line.strip():
            break
    again = [n.strip() for n in line.split(sep)]
    while again and again[-1] in ("", "Comment"):
        again.pop()
    if again != names:
        raise fail(
            path, f"line {lines.number}: segment columns {again} differ from the first {names}"
        )


def _block(row0: int, rows: list[list[float]], k: int, t_col, scale: float) -> Block:
    arr = np.array(rows, dtype=float).reshape(len(rows), -1)
    t = arr[:, k] * scale if t_col is not None else None
    return row0, t, np.ascontiguousarray(arr[:, :k])
