"""Reader for NumPy ``.npy`` arrays, memory-mapped so that large files stream block by block.

A 1-D array is one signal. In a 2-D array the samples run along the longer axis (along axis 0
if it is square) and the signals are counted along the other one: an ``(3, n)`` array holds the
signals ``row0``, ``row1``, ``row2``, an ``(n, 3)`` array ``col0``, ``col1``, ``col2``. Signals
and the time are selected by 0-based index (``1`` or ``"1"``) or by the names given in
``columns``. There is no sample time in a ``.npy`` file: name a time signal or give ``ts``.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np

from sysdiag.acquire.formats.common import Block, Plan, check_distinct, fail, resolve_column, short
from sysdiag.acquire.formats.hdf5 import sample_axis

if TYPE_CHECKING:
    from sysdiag.acquire.importers import ImportConfig

_NUMERIC_KINDS = "fiub"


def _load(file: str, path: str) -> np.ndarray:
    """The array of ``file``, memory-mapped (nothing is read until it is sliced)."""
    try:
        arr = np.load(file, mmap_mode="r", allow_pickle=False)
    except Exception as exc:
        raise fail(path, f"not a NumPy .npy file, or truncated ({short(exc, 80)})") from exc
    if not isinstance(arr, np.ndarray):
        raise fail(path, f"holds a {type(arr).__name__}, not a single array (use a .npy file)")
    return arr


def _layout(arr: np.ndarray, path: str) -> tuple[int | None, int, int]:
    """(sample axis or ``None`` for 1-D, number of samples, number of signals)."""
    if arr.dtype.names or arr.dtype.kind not in _NUMERIC_KINDS:
        raise fail(path, f"the array is not numeric (dtype {arr.dtype})")
    if arr.ndim == 1:
        axis, n, k = None, arr.shape[0], 1
    elif arr.ndim == 2:
        axis = sample_axis(arr.shape)
        n, k = arr.shape[axis], arr.shape[1 - axis]
    else:
        raise fail(path, f"the array has shape {arr.shape}, not a signal (1-D or 2-D)")
    if n == 0 or k == 0:
        raise fail(path, f"the array has shape {arr.shape}: no samples")
    return axis, n, k


def _names(axis: int | None, k: int, columns: list[str] | None, path: str) -> list[str]:
    if columns is not None:
        if len(columns) != k:
            raise fail(path, f"columns: {len(columns)} names given but the array has {k} signals")
        return list(columns)
    return [f"{'col' if axis == 0 else 'row'}{i}" for i in range(k)] if axis is not None else ["x"]


def _take(arr: np.ndarray, axis: int | None, index: int, start: int, stop: int) -> np.ndarray:
    if axis is None:
        return arr[start:stop]
    return arr[start:stop, index] if axis == 0 else arr[index, start:stop]


def open_npy(cfg: ImportConfig, path: str) -> Plan:
    """Plan the block-wise reading of signals of a ``.npy`` array.

    Parameters
    ----------
    cfg : ImportConfig
        ``inputs``, ``outputs`` and ``time`` are 0-based signal indices (int or digit string)
        or names from ``cfg.columns``.
    path : str
        File name used in messages.

    Returns
    -------
    Plan
        With ``n`` known; ``ts`` is never taken from the file.

    Raises
    ------
    InputDataError
        Not a readable ``.npy`` file, a non-numeric or >2-D array, an unknown signal.
    """
    arr = _load(cfg.path, path)
    axis, n, k = _layout(arr, path)
    names = _names(axis, k, cfg.columns, path)
    kind = "signal"
    cols = [resolve_column(s, names, path, kind) for s in [*cfg.inputs, *cfg.outputs]]
    t_col = None if cfg.time is None else resolve_column(cfg.time, names, path, kind)
    labels = [names[c] for c in cols]
    time_label = None if t_col is None else names[t_col]
    check_distinct(labels, time_label, path)
    shape = [int(d) for d in arr.shape]
    del arr  # reopened per pass: no file handle is held between passes

    def blocks(size: int) -> Iterator[Block]:
        data_arr = _load(cfg.path, path)
        for start in range(0, n, size):
            stop = min(start + size, n)
            data = np.empty((stop - start, len(cols)))
            try:
                for j, c in enumerate(cols):
                    data[:, j] = _take(data_arr, axis, c, start, stop)
                t = None
                if t_col is not None:
                    t = np.asarray(_take(data_arr, axis, t_col, start, stop), dtype=float)
            except Exception as exc:
                raise fail(
                    path, f"samples {start + 1}-{stop}: cannot be read ({short(exc, 80)})"
                ) from exc
            yield start, t, data

    return Plan(
        labels,
        time_label,
        blocks,
        n=n,
        time_note="a .npy array holds no sample time (name the time signal with time:)",
        meta={"shape": shape},
    )
