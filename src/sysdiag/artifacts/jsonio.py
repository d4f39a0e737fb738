"""Deterministic JSON: sorted keys, fixed float format, numpy types converted."""

from __future__ import annotations

import json
import math
from typing import Any

import lazy_loader

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

FLOAT_DIGITS = 12


def to_jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, tuples, paths and dataclass-like objects to plain JSON types.

    Floats are rounded to ``FLOAT_DIGITS`` significant digits so that tiny floating-point noise
    between platforms does not change the file; NaN and infinities become ``None``.
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if obj is None or isinstance(obj, (str, bool)) or type(obj) is int:
        return obj  # plain values are tested first: they need no numpy
    if isinstance(obj, float):
        return _float(obj)
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, np.floating):
        return _float(obj)
    if isinstance(obj, complex | np.complexfloating):
        return [to_jsonable(obj.real), to_jsonable(obj.imag)]
    if hasattr(obj, "to_dict"):
        return to_jsonable(obj.to_dict())
    return str(obj)


def _float(obj) -> float | None:
    x = float(obj)
    if not math.isfinite(x):
        return None
    return float(f"{x:.{FLOAT_DIGITS}g}")


def dumps(obj: Any) -> str:
    """Serialise ``obj`` deterministically: same content, byte-identical text."""
    return json.dumps(to_jsonable(obj), sort_keys=True, indent=2, allow_nan=False) + "\n"


def dumps_compact(obj: Any) -> str:
    """Deterministic single-line JSON (for headers and HDF5 attributes)."""
    return json.dumps(to_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)
