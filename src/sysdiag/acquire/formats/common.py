"""Shared pieces of the file readers (the read plan, column lookup, messages) and the CSV reader.

A reader turns an :class:`~sysdiag.acquire.importers.ImportConfig` into a :class:`Plan`: the
labels of the selected columns, what the file itself says about time and units, and a block
generator ``blocks(chunk_size)`` yielding ``(row0, t, data)``, where ``row0`` is the 0-based
index of the block's first data row, ``t`` the time stamps in seconds (``None`` if the file has
no time column) and ``data`` an ``(n, n_inputs + n_outputs)`` float64 array.
"""

from __future__ import annotations

import codecs
import csv
import difflib
import re
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from sysdiag.errors import InputDataError, SysdiagError

if TYPE_CHECKING:
    from sysdiag.acquire.importers import ImportConfig

Block = tuple[int, "np.ndarray | None", np.ndarray]

_TIME_RE = re.compile(
    r"^(?:t|time)(?:(?:[\s_]+|\s*(?=[\[(]))[\[(]?\s*(s|sec|ms|us|µs)\s*[\])]?)?$", re.IGNORECASE
)
_TIME_SCALES = {None: 1.0, "s": 1.0, "sec": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}
_PEEK_BYTES = 1 << 16


@dataclass
class Plan:
    """What a reader found in a file, and how to read its selected columns block by block."""

    labels: list[str]
    time_label: str | None
    blocks: Callable[[int], Iterator[Block]]
    ts: float | None = None
    t0: float = 0.0
    n: int | None = None
    units: dict[str, str] = field(default_factory=dict)
    quantities: dict[str, str] = field(default_factory=dict)
    time_note: str = "the file has no time column"
    meta: dict = field(default_factory=dict)


def fail(path: str, message: str, hint: str | None = None) -> InputDataError:
    """An :class:`InputDataError` whose one-line message starts with the file name."""
    return InputDataError(f"{path}: {message}", hint)


def short(exc: BaseException, limit: int = 160) -> str:
    """A one-line, length-limited description of an exception."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def show(value: object, limit: int = 40) -> str:
    """``repr`` of a cell for a message, shortened."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 4] + "...'"


def listing(names: list[str], limit: int = 12) -> str:
    """Comma-separated names, cut after ``limit``."""
    shown = ", ".join(names[:limit])
    return shown + (f", ... ({len(names)} in all)" if len(names) > limit else "")


def did_you_mean(name: str, candidates: list[str]) -> str:
    """``"; did you mean 'x'?"`` for the closest candidate, or ``""``."""
    lower = {c.lower(): c for c in candidates}
    close = difflib.get_close_matches(name.lower(), list(lower), n=1, cutoff=0.6)
    return f"; did you mean '{lower[close[0]]}'?" if close else ""


def time_scale(name: str) -> float | None:
    """Seconds per unit if ``name`` looks like a time column (t, time, time_s, t [ms] ...)."""
    m = _TIME_RE.match(name.strip())
    if not m:
        return None
    unit = m.group(1)
    return _TIME_SCALES[unit.lower() if unit else None]


def resolve_column(sel: str | int, names: list[str], path: str, kind: str = "column") -> int:
    """Index of the column ``sel`` (a name or a 0-based index) among ``names``.

    Raises
    ------
    InputDataError
        If there is no such column, naming the file, the columns and the closest match.
    """
    if isinstance(sel, int) and not isinstance(sel, bool):
        if 0 <= sel < len(names):
            return sel
        raise fail(path, f"no {kind} {sel} (0-based; {kind}s: {listing(names)})")
    text = str(sel).strip()
    for exact in (True, False):
        key = text if exact else text.lower()
        hits = [i for i, n in enumerate(names) if (n if exact else n.lower()) == key]
        if len(hits) == 1:
            return hits[0]
        if len(hits) > 1:
            raise fail(
                path,
                f"{kind} '{text}' appears {len(hits)} times (at {', '.join(map(str, hits))}); "
                "select it by its 0-based index",
            )
    if text.isdigit():
        return resolve_column(int(text), names, path, kind)
    raise fail(path, f"no {kind} '{text}' ({kind}s: {listing(names)}{did_you_mean(text, names)})")


def check_distinct(labels: list[str], time_label: str | None, path: str) -> None:
    """Each column may be used once, and the time column not as a channel."""
    seen: set[str] = set()
    for lab in labels:
        if lab in seen:
            raise fail(path, f"column '{lab}' is selected twice")
        if lab == time_label:
            raise fail(path, f"column '{lab}' is the time column and cannot also be a channel")
        seen.add(lab)


def to_float(text: str, decimal: str = ".") -> float:
    """Parse one numeric cell; ``""`` is NaN. Raises ``ValueError`` on anything else."""
    s = text.strip()
    if not s:
        return float("nan")
    if decimal != ".":
        s = s.replace(decimal, ".")
    if "_" in s:
        raise ValueError(s)
    return float(s)


# -- CSV -------------------------------------------------------------------------------------------


def open_csv(cfg: ImportConfig, path: str) -> Plan:
    """Plan the chunked reading of a delimited text file, with or without a header row.

    Without a header row (``cfg.header`` false, or ``None`` and the first row is all numbers)
    the columns are named ``col0``, ``col1`` ... (or ``cfg.columns``) and selected by 0-based
    index; no time column is assumed unless ``cfg.time`` names one.
    """
    enc, lines, complete = _peek_text(cfg.path, cfg.comment, path)
    if not lines:
        raise fail(path, "is empty (no header row)" if cfg.header else "is empty (no data rows)")
    sep = _delimiter(cfg.delimiter) or _sniff_delimiter(lines)
    first = _split(lines[0], sep)
    numeric = all(_is_number(n, _sniff_decimal(lines, sep)) for n in first if n)
    headerless = numeric if cfg.header is None else not cfg.header
    decimal = _sniff_decimal(lines if headerless else lines[1:], sep)
    if headerless:
        names = _headerless_names(first, cfg.columns, path)
    elif numeric:
        raise fail(
            path,
            f"has no header row (first line {show(lines[0])} looks like data)",
            hint="add a header row naming the columns, or set header: false to select by index",
        )
    elif cfg.columns is not None:
        raise fail(path, "has a header row; columns: names the columns of headerless files only")
    else:
        names = first
    if complete and len(lines) < 2 and not headerless:
        raise fail(path, "has no data rows after the header")
    sels = [*cfg.inputs, *cfg.outputs]
    cols = [resolve_column(s, names, path) for s in sels]
    t_col, scale, note = None, 1.0, ""
    if cfg.time is not None:
        t_col = resolve_column(cfg.time, names, path)
        scale = time_scale(names[t_col]) or 1.0
    elif headerless:
        note = "it has no header row naming a time column"
    elif names and time_scale(names[0]) is not None:
        t_col, scale = 0, time_scale(names[0])
    else:
        note = f"its first column '{names[0]}' is not named t, time or time_s"
    labels = [names[c] for c in cols]
    check_distinct(labels, names[t_col] if t_col is not None else None, path)
    wanted = list(range(len(names)))  # all columns: pandas then reports ragged rows
    opts = dict(
        sep=r"\s+" if sep == " " else sep,
        comment=cfg.comment or None,
        header=None if headerless else 0,
        names=names if headerless else None,
        encoding=enc,
        encoding_errors="replace",
        index_col=False,
        decimal=decimal,
        skipinitialspace=True,
        engine="c",
    )

    def blocks(size: int) -> Iterator[Block]:
        yield from _csv_blocks(cfg.path, path, opts, names, wanted, cols, t_col, scale, size)

    return Plan(
        labels,
        names[t_col] if t_col is not None else None,
        blocks,
        time_note=note or "the file has no time column",
        meta={"header": not headerless},
    )


def _headerless_names(first: list[str], columns: list[str] | None, path: str) -> list[str]:
    """``col0``, ``col1`` ... (or the configured names) for the fields of a headerless row."""
    width = len(first)
    while width > 1 and not first[width - 1]:
        width -= 1  # trailing delimiters, as in the DaISy files
    if columns is None:
        return [f"col{i}" for i in range(width)]
    if len(columns) != width:
        raise fail(path, f"columns: {len(columns)} names given but the rows have {width} fields")
    return list(columns)


def _csv_blocks(file, path, opts, names, wanted, cols, t_col, scale, size) -> Iterator[Block]:
    import pandas as pd

    pos = {c: i for i, c in enumerate(wanted)}
    row0 = 0
    try:
        with pd.read_csv(file, chunksize=size, **opts) as reader:
            while True:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always", pd.errors.ParserWarning)
                    df = next(reader, None)
                if df is None:
                    break
                if any(issubclass(w.category, pd.errors.ParserWarning) for w in caught):
                    where = "header" if opts["header"] == 0 else "first row"
                    raise fail(
                        path,
                        f"rows {row0 + 1}-{row0 + len(df)}: a row has more fields than the "
                        f"{len(names)} columns of the {where}",
                    )
                if df.shape[1] != len(wanted):
                    raise fail(path, "the header and the data rows do not match (quotes?)")
                data = np.empty((len(df), len(cols)))
                for j, c in enumerate(cols):
                    data[:, j] = _numeric(df.iloc[:, pos[c]], path, names[c], row0, opts)
                t = None
                if t_col is not None:
                    t = _numeric(df.iloc[:, pos[t_col]], path, names[t_col], row0, opts) * scale
                yield row0, t, data
                row0 += len(df)
    except SysdiagError:
        raise
    except Exception as exc:
        raise fail(path, _parser_message(exc, row0)) from exc
    if row0 == 0:
        raise fail(path, "has no data rows" + (" after the header" if opts["header"] == 0 else ""))


def _numeric(col, path: str, name: str, row0: int, opts: dict) -> np.ndarray:
    import pandas as pd
    from pandas.api.types import is_bool_dtype, is_numeric_dtype

    if is_numeric_dtype(col.dtype) and not is_bool_dtype(col.dtype):
        return col.to_numpy(dtype=float, na_value=np.nan)
    values = col.astype(object)
    if opts["decimal"] != ".":
        values = values.map(lambda v: v.replace(opts["decimal"], ".") if isinstance(v, str) else v)
    num = pd.to_numeric(values.map(lambda v: v if isinstance(v, str) else str(v)), errors="coerce")
    bad = (num.isna() & col.notna()).to_numpy() | is_bool_dtype(col.dtype)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise fail(path, f"column '{name}' row {row0 + i + 1}: {show(col.iloc[i])} is not a number")
    return num.to_numpy(dtype=float, na_value=np.nan)


def _parser_message(exc: Exception, row0: int) -> str:
    text = short(exc)
    m = re.search(r"Expected (\d+) fields in line (\d+), saw (\d+)", text)
    if m:
        return f"line {m.group(2)}: expected {m.group(1)} fields, saw {m.group(3)}"
    return f"cannot be parsed as CSV after data row {row0} ({text})"


def _peek_text(file: str, comment: str, path: str) -> tuple[str, list[str], bool]:
    """Encoding, the first non-comment lines, and whether the whole file was read."""
    with open(file, "rb") as fh:
        raw = fh.read(_PEEK_BYTES)
        complete = not fh.read(1)
    if raw.startswith(codecs.BOM_UTF8):
        enc = "utf-8-sig"
    elif raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        enc = "utf-16"
    else:
        try:
            raw.decode("utf-8")
            enc = "utf-8"
        except UnicodeDecodeError as exc:
            enc = "utf-8" if not complete and exc.start > len(raw) - 4 else "latin-1"
    text = raw.decode(enc, errors="replace")
    if "\x00" in text:
        raise fail(path, "contains binary data (NUL bytes); not a CSV text file")
    rows = re.split(r"\r\n|\r|\n", text)
    if not complete:
        rows = rows[:-1]
    lines = []
    for row in rows[:200]:
        body = row.split(comment, 1)[0] if comment else row
        if body.strip():
            lines.append(body)
    return enc, lines, complete


def _delimiter(spec: str | None) -> str | None:
    if spec is None:
        return None
    named = {"tab": "\t", "\\t": "\t", "whitespace": " ", "space": " ", "comma": ",", ";": ";"}
    return named.get(spec.lower(), " " if spec.isspace() and spec != "\t" else spec)


def _sniff_delimiter(lines: list[str]) -> str:
    sample = lines[:20]
    for sep in ("\t", ";", ","):
        counts = {len(_split(line, sep)) for line in sample}
        if len(counts) == 1 and counts.pop() >= 2:
            return sep
    counts = {len(line.split()) for line in sample}
    if len(counts) == 1 and counts.pop() >= 2:
        return " "
    best = max(("\t", ";", ","), key=lambda s: len(_split(sample[0], s)))
    return " " if len(sample[0].split()) > len(_split(sample[0], best)) else best


def _sniff_decimal(data_lines: list[str], sep: str) -> str:
    if sep == ",":
        return "."
    cells = [c for line in data_lines[:20] for c in _split(line, sep)]
    comma = any(re.fullmatch(r"[+-]?\d*,\d+([eE][+-]?\d+)?", c) for c in cells)
    dot = any(re.fullmatch(r"[+-]?\d*\.\d+([eE][+-]?\d+)?", c) for c in cells)
    return "," if comma and not dot else "."


def _split(line: str, sep: str) -> list[str]:
    if sep == " ":
        return line.split()
    try:
        return [c.strip() for c in next(csv.reader([line], delimiter=sep))]
    except (csv.Error, StopIteration):
        return [c.strip() for c in line.split(sep)]


def _is_number(text: str, decimal: str) -> bool:
    try:
        to_float(text, decimal)
    except ValueError:
        return False
    return True
