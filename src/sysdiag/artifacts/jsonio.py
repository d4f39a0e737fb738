"""Deterministic JSON: sorted keys, fixed float format, numpy types converted."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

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
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        x = float(obj)
        if not math.isfinite(x):
            return None
        return float(f"{x:.{FLOAT_DIGITS}g}")
    if isinstance(obj, complex | np.complexfloating):
        return [to_jsonable(obj.real), to_jsonable(obj.imag)]
    if hasattr(obj, "to_dict"):
        return to_jsonable(obj.to_dict())
    if obj is None or isinstance(obj, str):
        return obj
    return str(obj)


def dumps(obj: Any) -> str:
    """Serialise ``obj`` deterministically: same content, byte-identical text."""
    return json.dumps(to_jsonable(obj), sort_keys=True, indent=2, allow_nan=False) + "\n"


def dumps_compact(obj: Any) -> str:
    """Deterministic single-line JSON (for headers and HDF5 attributes)."""
    return json.dumps(to_jsonable(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)
