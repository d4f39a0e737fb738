"""The model artifact: JSON with the envelope and :meth:`sysdiag.model.types.Model.to_dict`."""

from __future__ import annotations

import json
import os
from pathlib import Path

from sysdiag import __version__
from sysdiag.artifacts.atomic import (
    DATASET_SUFFIXES,
    JSON_SUFFIXES,
    check_output_file,
    write_text_atomic,
)
from sysdiag.artifacts.envelope import check_envelope
from sysdiag.artifacts.jsonio import dumps
from sysdiag.errors import InputDataError
from sysdiag.model.types import Model

#: The descriptive text of a MAT 5 file's 128-byte header (its first 116 bytes), fixed.
MAT_HEADER = f"MATLAB 5.0 MAT-file, written by sysdiag {__version__}".ljust(116).encode("ascii")


def write_model(path: str | os.PathLike, model: Model, envelope: dict) -> Path:
    """Write ``model`` as deterministic JSON (sorted keys, fixed floats), atomically."""
    check_output_file(path, JSON_SUFFIXES, "a model")
    payload = {"envelope": envelope, **model.to_dict()}
    return write_text_atomic(path, dumps(payload))


def read_artifact_json(path: str | os.PathLike, kind: str) -> dict:
    """Load a JSON artifact and check its envelope's kind and schema version."""
    p = Path(path)
    if not p.is_file():
        raise InputDataError(f"{p}: no such file")
    if p.suffix.lower() in DATASET_SUFFIXES:
        raise InputDataError(
            f"{p}: is a dataset file, expected a {kind} (.json)",
            hint=f"a {kind} artifact comes from its own sysdiag command",
        )
    try:
        payload = json.loads(p.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputDataError(f"{p}: not a JSON artifact ({type(exc).__name__})") from exc
    if not isinstance(payload, dict) or not isinstance(payload.get("envelope"), dict):
        raise InputDataError(f"{p}: not a sysdiag artifact (no envelope)")
    check_envelope(payload["envelope"], kind, p)
    return payload


def read_model(path: str | os.PathLike) -> tuple[Model, dict]:
    """Read a model artifact; returns the model and its envelope.

    The file is checked as it is now (it may have been edited by hand): the public fields are
    present and of their types, ``parameters`` and ``orders`` agree with the polynomial or
    state-space blocks the model is rebuilt from, and the covariance is square over the
    parameters.

    Raises
    ------
    InputDataError
        One line naming the file and the field at fault.
    """
    import numpy as np

    payload = read_artifact_json(path, "model")
    _check_fields(payload, path)
    model = Model.from_dict(payload, source=str(path))
    try:
        _check_consistent(payload, model, path)
        model.to_dict()  # blocks whose shapes disagree fail here, not in a later command
    except (ValueError, TypeError, IndexError, KeyError, np.linalg.LinAlgError) as exc:
        raise InputDataError(
            f"{path}: malformed model ({type(exc).__name__}: {_short(exc)})"
        ) from exc
    return model, payload["envelope"]


def _short(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:160]


#: Public fields of a model artifact and the JSON types they must have.
MODEL_FIELDS = {
    "structure": (str, "a string"),
    "ts": ((int, float), "a number"),
    "inputs": (list, "a list of channels"),
    "outputs": (list, "a list of channels"),
    "parameters": (dict, "an object with names, values and std"),
    "orders": ((list, dict), "a list (polynomial) or an object (state space)"),
}
REWRITE_HINT = "rewrite the model with `sysdiag identify`"
#: Fields a model may leave out, and the JSON types they must have when present.
OPTIONAL_FIELDS = {
    "fit": (dict, "an object"),
    "preprocessing": (dict, "an object"),
    "info": (dict, "an object"),
    "noise_variance": ((list, int, float), "a number or a list of numbers"),
    "covariance": ((list, type(None)), "a matrix (list of rows) or null"),
    "polynomial": (list, "a list of blocks, one per output"),
    "state_space": (dict, "an object with A, B, C, D"),
}
#: A covariance must be symmetric to this relative tolerance (it is written rounded).
COVARIANCE_SYMMETRY_RTOL = 1e-9
#: Entries above this cannot be a parameter covariance (their products overflow).
COVARIANCE_MAX = 1e150
#: Relative agreement of ``parameters.values`` with the blocks (both are written rounded alike).
PARAMETER_RTOL = 1e-9


def _check_fields(payload: dict, path) -> None:
    for key, (types, what) in MODEL_FIELDS.items():
        if key not in payload:
            raise InputDataError(
                f"{path}: field '{key}' is missing", hint="rewrite it with identify"
            )
        value = payload[key]
        if not isinstance(value, types) or isinstance(value, bool):
            raise InputDataError(
                f"{path}: field '{key}' must be {what}, not {type(value).__name__}"
            )
    for key, (types, what) in OPTIONAL_FIELDS.items():
        if key in payload and (not isinstance(payload[key], types) or payload[key] is True):
            kind = type(payload[key]).__name__
            raise InputDataError(f"{path}: field '{key}' must be {what}, not {kind}")
    if not payload["ts"] > 0:
        raise InputDataError(f"{path}: field 'ts' must be positive, not {payload['ts']}")
    if ("polynomial" in payload) == ("state_space" in payload):
        raise InputDataError(f"{path}: needs exactly one of the fields 'polynomial', 'state_space'")
    values = payload["parameters"].get("values")
    if not isinstance(values, list) or not all(
        isinstance(v, int | float) and not isinstance(v, bool) for v in values
    ):
        raise InputDataError(f"{path}: field 'parameters.values' must be a list of numbers")


def _check_blocks(model: Model, path) -> None:
    """Every coefficient finite; A, C, D and each F monic polynomials (leading 1)."""
    import numpy as np

    def bad(where: str, what: str):
        return InputDataError(f"{path}: field '{where}' must be {what}", hint=REWRITE_HINT)

    if model.poly is not None:
        for i, b in enumerate(model.poly):
            monic = [("A", b.A), ("C", b.C), ("D", b.D)]
            monic += [(f"F[{j}]", f) for j, f in enumerate(b.F)]
            for name, arr in monic:
                if arr.ndim != 1 or arr.size == 0 or not np.all(np.isfinite(arr)) or arr[0] != 1:
                    raise bad(f"polynomial[{i}].{name}", "a list of finite numbers starting with 1")
            for j, arr in enumerate(b.B):
                if arr.ndim != 1 or not np.all(np.isfinite(arr)):
                    raise bad(f"polynomial[{i}].B[{j}]", "a list of finite numbers")
    else:
        for name in ("A", "B", "C", "D"):
            if not np.all(np.isfinite(getattr(model.ss, name))):
                raise bad(f"state_space.{name}", "a matrix of finite numbers")
    nv = np.asarray(model.noise_variance, dtype=float)
    ny = model.n_outputs
    if nv.size not in (0, ny, ny * ny):  # empty: not known (a model written by hand)
        raise bad("noise_variance", f"one variance per output ({ny}) or a {ny} x {ny} covariance")
    if not np.all(np.isfinite(nv)) or np.any(np.diagonal(np.atleast_2d(nv)) < 0):
        raise bad("noise_variance", "finite and not negative")


def _check_consistent(payload: dict, model: Model, path) -> None:
    import numpy as np

    _check_blocks(model, path)
    theta = model.parameter_vector()
    values = np.asarray(payload["parameters"]["values"], dtype=float)
    if values.shape != theta.shape or not np.allclose(values, theta, rtol=PARAMETER_RTOL, atol=0):
        raise InputDataError(
            f"{path}: field 'parameters.values' ({values.size}) does not match the model's "
            f"blocks ({theta.size} parameters)",
            hint=REWRITE_HINT,
        )
    orders = [b.orders for b in model.poly] if model.poly else {"nx": int(model.ss.A.shape[0])}
    if dumps(payload["orders"]) != dumps(orders):
        raise InputDataError(f"{path}: field 'orders' does not match the model's blocks")
    cov = payload.get("covariance")
    if cov is not None:
        c = np.asarray(cov, dtype=float) if isinstance(cov, list) else np.zeros(0)
        n = theta.size
        if c.ndim != 2 or c.shape[0] != c.shape[1] or (n and c.shape[0] != n):
            raise InputDataError(
                f"{path}: field 'covariance' must be a square {n} x {n} matrix, "
                f"not of shape {c.shape}"
            )
        scale = float(np.max(np.abs(c))) if c.size else 0.0
        if (
            not np.all(np.isfinite(c))
            or np.any(np.diagonal(c) < 0)
            or np.max(np.abs(c - c.T), initial=0.0) > COVARIANCE_SYMMETRY_RTOL * scale
            or scale > COVARIANCE_MAX
        ):
            raise InputDataError(
                f"{path}: field 'covariance' must be symmetric with a non-negative diagonal and "
                "finite entries",
                hint=REWRITE_HINT,
            )


def export_mat(path: str | os.PathLike, model: Model) -> Path:
    """Export a model for MATLAB: ``num``/``den`` cell arrays per channel pair and ``A,B,C,D``.

    Written atomically with :func:`scipy.io.savemat`; ``Ts`` holds the sample time. The header
    text, where savemat puts the creation time, is replaced by a fixed one
    (:data:`MAT_HEADER`), so the same model gives a byte-identical file.
    """
    import numpy as np
    import scipy.io

    from sysdiag.artifacts.atomic import atomic_output

    ny, nu = model.n_outputs, model.n_inputs
    num = np.empty((ny, nu), dtype=object)
    den = np.empty((ny, nu), dtype=object)
    for i in range(ny):
        for j in range(nu):
            n_, d_ = model.transfer(i, j)
            num[i, j], den[i, j] = np.atleast_2d(n_), np.atleast_2d(d_)
    ss = _state_space(model)
    content = {
        "num": num,
        "den": den,
        "Ts": model.ts,
        "structure": model.structure,
        "A": ss[0],
        "B": ss[1],
        "C": ss[2],
        "D": ss[3],
    }
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as fh:
            scipy.io.savemat(fh, content)
            fh.seek(0)
            fh.write(MAT_HEADER)
    return Path(path)


def _state_space(model: Model):
    if model.ss is not None:
        return model.ss.A, model.ss.B, model.ss.C, model.ss.D
    import control

    sys_ = control.ss(model.to_control())
    return sys_.A, sys_.B, sys_.C, sys_.D
