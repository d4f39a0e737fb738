"""A disk cache of the change detectors' simulated nulls.

A null is a pure function of its key (detector, simulated length, warm-up or segment, design
values, number of runs, seed): every ``sysdiag diagnose`` process and every fleet worker would
otherwise simulate the same few hundred records again. The sorted record maxima are kept as
``.npy`` files under :func:`cache_dir`, one per key, written atomically (a file is either
whole or absent, whatever runs at the same time), and read back only when they hold the
expected number of finite values. Bump :data:`NULL_CACHE_VERSION` when the simulation changes.

``SYSDIAG_CACHE_DIR`` chooses the folder (default ``$XDG_CACHE_HOME/sysdiag`` or
``~/.cache/sysdiag``); ``SYSDIAG_CACHE=off`` turns the cache off. A folder that cannot be
written is not an error: the null is then simulated every time, as without the cache.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

#: Part of every key: a new value invalidates every stored null.
NULL_CACHE_VERSION = 1
#: Subfolder of the cache folder holding the nulls.
NULLS_SUBDIR = "nulls"


def cache_dir() -> Path | None:
    """The sysdiag cache folder, or None when the cache is turned off."""
    if os.environ.get("SYSDIAG_CACHE", "").strip().lower() in {"off", "0", "no", "false"}:
        return None
    root = os.environ.get("SYSDIAG_CACHE_DIR")
    if root:
        return Path(root)
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg) if xdg else Path.home() / ".cache") / "sysdiag"


def _path(kind: str, key: tuple) -> Path | None:
    root = cache_dir()
    if root is None:
        return None
    digest = hashlib.sha256(repr((NULL_CACHE_VERSION, kind, key)).encode()).hexdigest()[:24]
    return root / NULLS_SUBDIR / f"{kind}-{digest}.npy"


def _load(path: Path, size: int) -> np.ndarray | None:
    try:
        values = np.load(path, allow_pickle=False)
    except (OSError, ValueError):
        return None
    if values.shape != (size,) or values.dtype != np.float64 or not np.all(np.isfinite(values)):
        return None
    return values


def _store(path: Path, values: np.ndarray) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=".npy")
        try:
            with os.fdopen(fd, "wb") as fh:
                np.save(fh, values, allow_pickle=False)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
    except OSError:
        pass  # an unwritable cache only costs the simulation next time


def cached_null(kind: str, key: tuple, runs: int, compute: Callable[[], np.ndarray]) -> np.ndarray:
    """The null of ``kind`` and ``key`` from the disk cache, or ``compute()`` stored there.

    Parameters
    ----------
    kind : str
        Detector name (part of the file name).
    key : tuple
        Everything the null depends on (numbers and strings; its ``repr`` is hashed).
    runs : int
        Number of values the null holds (a stored file of another size is not used).
    compute : callable
        Simulates the null: a float64 array of ``runs`` values.

    Returns
    -------
    ndarray
    """
    path = _path(kind, key)
    if path is not None:
        values = _load(path, runs) if path.exists() else None
        if values is not None:
            return values
    values = np.asarray(compute(), dtype=np.float64)
    if path is not None and values.shape == (runs,) and np.all(np.isfinite(values)):
        _store(path, values)
    return values
