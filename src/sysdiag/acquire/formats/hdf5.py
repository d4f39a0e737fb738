"""Readers for HDF5 files (h5py, read a slice at a time) and MATLAB ``.mat`` files.

HDF5 channels are dataset paths (``"/data/force"`` or a unique base name ``"force"``); one signal
of a 2-D dataset is ``"path:i"``. MAT channels are variable names; one signal of a 2-D variable is
``"var:i"``. The samples of a 2-D array run along its longer axis and ``i`` counts along the
other one, so ``"Acceleration:1"`` is row 1 of a ``(3, n)`` and column 1 of an ``(n, 3)`` array;
a square array is read as ``(n, k)`` (MATLAB's ``n``-by-``k`` in v7.3 files). MAT v7.3 files are
HDF5 and are read like HDF5. A sample time comes from a ``ts``/``dt``-like or ``Fs``-like
attribute (HDF5) or scalar variable (MAT). A dataset's unit is its ``unit``/``units``/
``unit_string`` attribute and its quantity a ``quantity`` attribute; a MAT file states units
(and quantities) in a ``units`` (``quantities``) variable: a struct with a field per variable
(a text, or a cell with one text per signal of a 2-D variable), or a cell aligned with a
``names`` cell.
"""

from __future__ import annotations

import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from sysdiag.acquire.formats.common import (
    Block,
    Plan,
    check_distinct,
    did_you_mean,
    fail,
    listing,
    short,
    time_scale,
)
from sysdiag.errors import SysdiagError

if TYPE_CHECKING:
    from sysdiag.acquire.importers import ImportConfig

_TS_KEYS = ("ts", "Ts", "dt", "sample_time", "sampling_interval", "wf_increment")
_FS_KEYS = ("fs", "Fs", "FS", "sample_rate", "sampling_rate")
_UNIT_VARS = ("units", "Units", "unit")
_QUANTITY_VARS = ("quantities", "Quantities", "quantity")
_NAME_VARS = ("names", "Names", "channels", "labels", "signals")


@dataclass
class _Col:
    """One selected signal: a dataset/variable, and where the samples lie in it."""

    key: str
    label: str
    index: int | None  # column (or row) of a 2-D array, None for a vector
    axis: int  # axis along which the samples run
    n: int


def _split_col(sel: str, known: set[str]) -> tuple[str, int | None]:
    m = re.fullmatch(r"(.+):(\d+)", sel)
    if m and sel not in known:
        return m.group(1), int(m.group(2))
    return sel, None


def _layout(shape: tuple, index: int | None, what: str, name: str, path: str, matlab: bool):
    """(index, axis, n) of the signal in an array of ``shape``."""
    if len(shape) == 1 and index is None:
        return None, 0, shape[0]
    if len(shape) == 2:
        if index is None:
            if shape[1] == 1:
                return 0, 0, shape[0]
            if shape[0] == 1:
                return 0, 1, shape[1]
            raise fail(path, f"{what} has shape {shape}; select one signal as '{name}:0'")
        axis = sample_axis(shape, 1 if matlab else 0)
        width = shape[1 - axis]
        if index >= width:
            raise fail(
                path, f"{what} has shape {shape}: {width} signals (0-based), no signal {index}"
            )
        return index, axis, shape[axis]
    raise fail(path, f"{what} has shape {shape}, not a signal (1-D or 2-D)")


def sample_axis(shape: tuple, default: int = 0) -> int:
    """Axis of a 2-D array along which the samples run: the longer one, ``default`` if square."""
    if shape[0] == shape[1]:
        return default
    return 0 if shape[0] > shape[1] else 1


def _check_kind(dtype, what: str, path: str) -> None:
    if dtype.names or dtype.kind not in "fiub":
        raise fail(path, f"{what} is not numeric (dtype {dtype})")


def _check_lengths(cols: list[_Col], path: str) -> int:
    n = cols[0].n
    for c in cols[1:]:
        if c.n != n:
            raise fail(path, f"'{c.label}' has {c.n} samples but '{cols[0].label}' has {n}")
    if n == 0:
        raise fail(path, f"'{cols[0].label}' is empty")
    return n


def _positive(value) -> float | None:
    try:
        x = float(np.asarray(value, dtype=float).reshape(-1)[0])
    except (TypeError, ValueError, IndexError):
        return None
    return x if np.isfinite(x) and x > 0 else None


# -- HDF5 ------------------------------------------------------------------------------------------


def open_hdf5(cfg: ImportConfig, path: str, matlab: bool = False) -> Plan:
    """Plan the sliced reading of datasets of an HDF5 (or MAT v7.3) file."""
    import h5py

    try:
        fh = h5py.File(cfg.path, "r")
    except Exception as exc:
        raise fail(path, "not an HDF5 file or truncated") from exc
    try:
        with fh:
            paths: list[str] = []
            fh.visititems(
                lambda name, obj: (
                    paths.append("/" + name)
                    if isinstance(obj, h5py.Dataset) and not name.startswith("#refs#")
                    else None
                )
            )
            cols = [_h5_col(fh, s, paths, path, matlab) for s in [*cfg.inputs, *cfg.outputs]]
            time_col, scale = _h5_time(fh, cfg.time, cols, paths, path, matlab)
            everything = cols + ([time_col] if time_col else [])
            n = _check_lengths(everything, path)
            ts, t0 = _h5_ts(fh, cols[-1].key)
            ts = _h5_scalar_ts(fh) if ts is None else ts
            units = {c.label: _h5_unit(fh[c.key]) for c in cols}
            quantities = {c.label: _h5_text(fh[c.key], ("quantity",)) for c in cols}
            if matlab:
                units = _mat73_table(fh, _UNIT_VARS, cols) | {k: v for k, v in units.items() if v}
                quantities = _mat73_table(fh, _QUANTITY_VARS, cols) | {
                    k: v for k, v in quantities.items() if v
                }
    except SysdiagError:
        raise
    except Exception as exc:
        raise fail(path, f"cannot be read: truncated or corrupt ({short(exc)})") from exc
    labels = [c.label for c in cols]
    check_distinct(labels, time_col.label if time_col else None, path)

    def blocks(size: int) -> Iterator[Block]:
        yield from _h5_blocks(cfg.path, path, cols, time_col, scale, n, size)

    return Plan(
        labels,
        time_col.label if time_col else None,
        blocks,
        ts=ts,
        t0=t0,
        n=n,
        units={k: v for k, v in units.items() if v},
        quantities={k: v for k, v in quantities.items() if v},
        time_note="it has no time dataset (name one with time:)",
    )


def _h5_col(fh, sel, paths: list[str], path: str, matlab: bool) -> _Col:
    kind = "variable" if matlab else "dataset"
    if isinstance(sel, int):
        raise fail(path, f"{kind} {sel}: HDF5 signals are selected by name, not by index")
    name, index = _split_col(str(sel).strip(), set(paths) | {p[1:] for p in paths})
    full = name if name.startswith("/") else "/" + name
    if full not in paths:
        base = [p for p in paths if p.rsplit("/", 1)[-1] == name]
        if len(base) != 1:
            shown = [p[1:] if matlab else p for p in paths]
            hint = did_you_mean(name, shown + [p.rsplit("/", 1)[-1] for p in paths])
            raise fail(path, f"no {kind} '{name}' ({kind}s: {listing(shown)}{hint})")
        full = base[0]
    ds = fh[full]
    what = f"{kind} '{full[1:] if matlab else full}'"
    _check_kind(ds.dtype, what, path)
    idx, axis, n = _layout(ds.shape, index, what, name, path, matlab)
    label = full.rsplit("/", 1)[-1] + (f"_{index}" if index is not None else "")
    return _Col(full, label, idx, axis, n)


def _h5_time(fh, sel, cols, paths, path, matlab):
    if sel is not None:
        col = _h5_col(fh, sel, paths, path, matlab)
        return col, time_scale(col.label) or 1.0
    group = cols[0].key.rsplit("/", 1)[0] if cols else ""
    hits = [p for p in paths if p.rsplit("/", 1)[0] == group and time_scale(p.rsplit("/", 1)[1])]
    if len(hits) == 1:
        col = _h5_col(fh, hits[0], paths, path, matlab)
        return col, time_scale(col.label) or 1.0
    return None, 1.0


def _h5_ts(fh, key: str) -> tuple[float | None, float]:
    ts, t0 = None, 0.0
    node = fh[key]
    for obj in (node, node.parent, fh):
        attrs = obj.attrs
        for k in _TS_KEYS:
            if ts is None and k in attrs:
                ts = _positive(attrs[k])
        for k in _FS_KEYS:
            if ts is None and k in attrs and _positive(attrs[k]):
                ts = 1.0 / _positive(attrs[k])
        if "t0" in attrs and t0 == 0.0:
            try:
                t0 = float(np.asarray(attrs["t0"], dtype=float).reshape(-1)[0])
            except (TypeError, ValueError, IndexError):
                t0 = 0.0
            t0 = t0 if np.isfinite(t0) else 0.0
    return ts, t0


def _h5_scalar_ts(fh) -> float | None:
    """Sample time from a scalar root dataset ``ts``-like or ``Fs``-like (MAT v7.3 variables)."""
    import h5py

    for keys, invert in ((_TS_KEYS, False), (_FS_KEYS, True)):
        for k in keys:
            ds = fh.get(k)
            if isinstance(ds, h5py.Dataset) and ds.size == 1 and ds.dtype.kind in "fiu":
                x = _positive(ds[()])
                if x is not None:
                    return 1.0 / x if invert else x
    return None


def _h5_unit(ds) -> str:
    return _h5_text(ds, ("unit", "units", "unit_string"))


def _h5_text(ds, keys: tuple[str, ...]) -> str:
    """The first text attribute of ``keys`` on ``ds`` (stripped), else ``""``."""
    for k in keys:
        if k in ds.attrs:
            v = ds.attrs[k]
            if isinstance(v, np.ndarray) and v.size == 1:
                v = v.reshape(-1)[0]
            v = v.decode("utf-8", "replace") if isinstance(v, bytes) else v
            if isinstance(v, str):
                return v.strip()
    return ""


def _h5_read(ds, col: _Col, start: int, stop: int) -> np.ndarray:
    if col.index is None:
        return ds[start:stop]
    if col.axis == 0:
        return ds[start:stop, col.index]
    return ds[col.index, start:stop]


def _h5_blocks(file, path, cols, time_col, scale, n, size) -> Iterator[Block]:
    import h5py

    try:
        fh = h5py.File(file, "r")
    except Exception as exc:
        raise fail(path, "not an HDF5 file or truncated") from exc
    with fh:
        dsets = {c.key: fh[c.key] for c in [*cols, *([time_col] if time_col else [])]}
        for start in range(0, n, size):
            stop = min(start + size, n)
            data = np.empty((stop - start, len(cols)))
            current = cols[0]
            try:
                for j, c in enumerate(cols):
                    current = c
                    data[:, j] = _h5_read(dsets[c.key], c, start, stop)
                t = None
                if time_col is not None:
                    current = time_col
                    t = _h5_read(dsets[time_col.key], time_col, start, stop).astype(float) * scale
            except Exception as exc:
                raise fail(
                    path,
                    f"'{current.key}' rows {start + 1}-{stop}: cannot be read "
                    f"(truncated or corrupt: {short(exc, 80)})",
                ) from exc
            yield start, t, data


# -- MAT -------------------------------------------------------------------------------------------


def open_mat(cfg: ImportConfig, path: str) -> Plan:
    """Plan the reading of variables of a MATLAB ``.mat`` file (v4-v7 in memory, v7.3 sliced)."""
    import h5py
    import scipy.io

    try:
        is_v73 = h5py.is_hdf5(cfg.path)
    except Exception:
        is_v73 = False
    if is_v73:
        return open_hdf5(cfg, path, matlab=True)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            raw = scipy.io.loadmat(cfg.path, squeeze_me=False)
    except Exception as exc:
        raise fail(path, f"not a MATLAB .mat file or corrupt ({short(exc, 80)})") from exc
    variables = {k: v for k, v in raw.items() if not k.startswith("__")}
    cols = [_mat_col(variables, s, path) for s in [*cfg.inputs, *cfg.outputs]]
    time_col, scale = None, 1.0
    if cfg.time is not None:
        time_col = _mat_col(variables, cfg.time, path)
    else:
        hits = [k for k in variables if time_scale(k) is not None]
        if len(hits) == 1 and np.size(variables[hits[0]]) > 1:
            time_col = _mat_col(variables, hits[0], path)
    if time_col is not None:
        scale = time_scale(time_col[0].label) or 1.0
    everything = [c for c, _ in cols] + ([time_col[0]] if time_col else [])
    n = _check_lengths(everything, path)
    ts = _mat_ts(variables)
    units = _mat_table(variables, _UNIT_VARS, [c for c, _ in cols])
    quantities = _mat_table(variables, _QUANTITY_VARS, [c for c, _ in cols])
    labels = [c.label for c, _ in cols]
    check_distinct(labels, time_col[0].label if time_col else None, path)
    data = np.column_stack([v for _, v in cols]) if cols else np.zeros((n, 0))
    tvec = time_col[1] * scale if time_col else None

    def blocks(size: int) -> Iterator[Block]:
        for start in range(0, n, size):
            stop = min(start + size, n)
            yield start, None if tvec is None else tvec[start:stop], data[start:stop]

    return Plan(
        labels,
        time_col[0].label if time_col else None,
        blocks,
        ts=ts,
        n=n,
        units=units,
        quantities=quantities,
        time_note="it has no time variable (name one with time:)",
    )


def _mat_text(v) -> str | None:
    """A MATLAB char row (or a 1-element cell holding one) as text, else None."""
    while isinstance(v, np.ndarray):
        if v.dtype.kind in "US" and v.size == 1:
            v = v.reshape(-1)[0]
        elif v.dtype == object and v.size == 1:
            v = v.reshape(-1)[0]
        else:
            return None
    v = v.decode("utf-8", "replace") if isinstance(v, bytes) else v
    return v.strip() if isinstance(v, str) else None


def _mat_texts(v) -> list[str] | None:
    """A cell of texts or a char matrix (one text a row) as a list, else None."""
    if not isinstance(v, np.ndarray) or v.dtype.names:
        return None
    if v.dtype.kind in "US":
        return [_mat_text(np.asarray(x)) or "" for x in v.reshape(-1)]
    if v.dtype == object:
        texts = [_mat_text(x) for x in v.reshape(-1)]
        return None if any(t is None for t in texts) else texts
    return None


def _per_signal(per_var: dict, cols: list[_Col], text, texts) -> dict[str, str]:
    """Label -> text for the selected signals, from a table keyed by variable name."""
    out = {}
    for c in cols:
        if c.key.lstrip("/") not in per_var:
            continue
        v = per_var[c.key.lstrip("/")]
        found = text(v)
        if found is None and c.index is not None:
            many = texts(v)
            found = many[c.index] if many and c.index < len(many) else None
        if found:
            out[c.label] = found
    return out


def _mat_table(variables: dict, keys: tuple[str, ...], cols: list[_Col]) -> dict[str, str]:
    """Units (or quantities) of the selected signals from a ``units`` struct or cell."""
    table = next((variables[k] for k in keys if k in variables), None)
    if not isinstance(table, np.ndarray):
        return {}
    if table.dtype.names:
        if table.size != 1:
            return {}
        record = table.reshape(-1)[0]
        per_var = {name: record[name] for name in table.dtype.names}
    else:
        texts = _mat_texts(table)
        names = next((_mat_texts(variables[k]) for k in _NAME_VARS if k in variables), None)
        if not texts or not names or len(texts) != len(names):
            return {}
        per_var = dict(zip(names, texts, strict=True))
    return _per_signal(per_var, cols, _mat_text, _mat_texts)


def _mat73_class(obj) -> str:
    cls = obj.attrs.get("MATLAB_class", b"")
    return cls.decode("ascii", "replace") if isinstance(cls, bytes) else str(cls)


def _mat73_table(fh, keys: tuple[str, ...], cols: list[_Col]) -> dict[str, str]:
    """As :func:`_mat_table` for a MAT v7.3 (HDF5) file: char datasets, cells of references."""
    import h5py

    def text(obj) -> str | None:
        if not isinstance(obj, h5py.Dataset) or _mat73_class(obj) != "char":
            return None
        if "MATLAB_empty" in obj.attrs:
            return ""
        codes = np.asarray(obj[()]).reshape(-1)
        return "".join(chr(int(c)) for c in codes).strip()

    def texts(obj) -> list[str] | None:
        if not isinstance(obj, h5py.Dataset) or _mat73_class(obj) != "cell":
            return None
        found = [text(fh[ref]) for ref in np.asarray(obj[()]).reshape(-1)]
        return None if any(t is None for t in found) else found

    table = next((fh[k] for k in keys if k in fh), None)
    if table is None:
        return {}
    if isinstance(table, h5py.Group):
        per_var = dict(table.items())
    else:
        names = next((texts(fh[k]) for k in _NAME_VARS if k in fh), None)
        values = texts(table)
        if not values or not names or len(values) != len(names):
            return {}
        per_var = {n: v for n, v in zip(names, values, strict=True)}
        return _per_signal(per_var, cols, lambda v: v, lambda v: None)
    return _per_signal(per_var, cols, text, texts)


def _mat_ts(variables: dict) -> float | None:
    """Sample time from a scalar ``ts``-like variable, else ``1 / Fs``-like, else ``None``."""

    def scalar(key: str) -> float | None:
        v = variables.get(key)
        ok = isinstance(v, np.ndarray) and v.size == 1 and v.dtype.kind in "fiu"
        return _positive(v) if ok else None

    for k in _TS_KEYS:
        if scalar(k) is not None:
            return scalar(k)
    for k in _FS_KEYS:
        if scalar(k) is not None:
            return 1.0 / scalar(k)
    return None


def _mat_col(variables: dict, sel, path: str) -> tuple[_Col, np.ndarray]:
    if isinstance(sel, int):
        raise fail(path, f"variable {sel}: MAT signals are selected by name, not by index")
    name, index = _split_col(str(sel).strip(), set(variables))
    if name not in variables:
        names = sorted(variables)
        raise fail(
            path, f"no variable '{name}' (variables: {listing(names)}{did_you_mean(name, names)})"
        )
    arr = variables[name]
    what = f"variable '{name}'"
    if not isinstance(arr, np.ndarray):
        raise fail(path, f"{what} is not a numeric array ({type(arr).__name__})")
    _check_kind(arr.dtype, what, path)
    idx, axis, n = _layout(arr.shape, index, what, name, path, matlab=False)
    if idx is None:
        vec = arr
    else:
        vec = arr[:, idx] if axis == 0 else arr[idx, :]
    label = name + (f"_{index}" if index is not None else "")
    return _Col(name, label, idx, axis, n), np.asarray(vec, dtype=float)
