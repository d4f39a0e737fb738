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
    """Read a model artifact; returns the model and its envelope."""
    payload = read_artifact_json(path, "model")
    return Model.from_dict(payload, source=str(path)), payload["envelope"]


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
