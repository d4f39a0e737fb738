"""The model artifact: JSON with the envelope and :meth:`sysdiag.model.types.Model.to_dict`.

The MATLAB export (:func:`export_mat`) carries that same JSON next to the MATLAB variables, so
every command that reads a model (:func:`read_model`) also reads a ``.mat`` written by sysdiag.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from sysdiag import __version__
from sysdiag.artifacts.atomic import (
    DATASET_SUFFIXES,
    JSON_SUFFIXES,
    MAT_SUFFIXES,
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
    _check_envelope_of(payload, kind, p)
    return payload


def _check_envelope_of(payload, kind: str, p) -> None:
    if not isinstance(payload, dict) or not isinstance(payload.get("envelope"), dict):
        raise InputDataError(f"{p}: not a sysdiag artifact (no envelope)")
    check_envelope(payload["envelope"], kind, p)


def read_model(path: str | os.PathLike) -> tuple[Model, dict]:
    """Read a model artifact (.json, or a .mat written by :func:`export_mat`).

    The file is checked as it is now (it may have been edited by hand): the public fields are
    present and of their types, ``parameters`` and ``orders`` agree with the polynomial or
    state-space blocks the model is rebuilt from, and the covariance is square over the
    parameters. A ``.mat`` is read by :func:`read_model_mat`.

    Returns
    -------
    tuple of (Model, dict)
        The model and its envelope.

    Raises
    ------
    InputDataError
        One line naming the file and the field at fault.
    """
    if Path(path).suffix.lower() in MAT_SUFFIXES:
        return read_model_mat(path)
    payload = read_artifact_json(path, "model")
    return _model_from_payload(payload, path), payload["envelope"]


def _model_from_payload(payload: dict, path) -> Model:
    """The checked model of a model artifact's content (envelope already checked)."""
    import numpy as np

    _check_fields(payload, path)
    model = Model.from_dict(payload, source=str(path))
    try:
        _check_consistent(payload, model, path)
        model.to_dict()  # blocks whose shapes disagree fail here, not in a later command
    except (ValueError, TypeError, IndexError, KeyError, np.linalg.LinAlgError) as exc:
        raise InputDataError(
            f"{path}: malformed model ({type(exc).__name__}: {_short(exc)})"
        ) from exc
    return model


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
    "offsets": ((dict, type(None)), "an object with the levels u and y, or null"),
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
    _check_offsets(payload, path)


def _check_offsets(payload: dict, path) -> None:
    """``offsets`` (optional; absent in older artifacts, which read as zero offsets): one finite
    level per input under ``u`` and one per output under ``y``."""
    import math

    offsets = payload.get("offsets")
    if offsets is None:
        return
    for key, channels in (("u", "inputs"), ("y", "outputs")):
        levels = offsets.get(key)
        n = len(payload[channels])
        if (
            not isinstance(levels, list)
            or len(levels) != n
            or not all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in levels
            )
        ):
            raise InputDataError(
                f"{path}: field 'offsets.{key}' must be a list of {n} finite number(s), one per "
                f"{channels[:-1]}",
                hint=REWRITE_HINT,
            )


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


#: The MAT-file variable holding the model artifact's JSON (envelope included), for read-back.
MAT_MODEL_VAR = "sysdiag_model_json"
#: Matrices of a read-back export must equal the realisation of its JSON model to this
#: (relative to the largest entry): they are computed from that same rounded model.
MAT_MATRIX_RTOL = 1e-9
MAT_EXPORT_HINT = "export it with `sysdiag identify ... --export model.mat`"


def export_mat(path: str | os.PathLike, model: Model, envelope: dict | None = None) -> Path:
    """Export a model for MATLAB, with everything needed to read it back as a sysdiag model.

    Variables (cell arrays are ``ny x nu`` unless said otherwise; polynomials in descending
    powers of ``z``, numerator and denominator of the same length):

    * ``num``, ``den``: the deterministic part ``G``, one pair per output/input;
    * ``A, B, C, D, K``: the innovations form ``x+ = A x + B u + K e``, ``y = C x + D u + e``
      (:func:`sysdiag.model.realize.realize`, computed without python-control), e.g.
      ``idss(A, B, C, D, K, zeros(nx, 1), Ts)``;
    * ``noise_num``, ``noise_den`` (``ny x ny``): the noise model ``H``; ``NoiseVariance``
      (``ny x ny``, empty when not known);
    * ``Ts``, ``structure``, ``orders`` (a struct: ``na, nc, nd`` per output and ``nb, nf, nk``
      per output and input, or ``nx``);
    * ``InputName``, ``InputUnit``, ``OutputName``, ``OutputUnit`` (column cells);
    * ``ParameterNames``, ``ParameterValues``, ``ParameterStd``, ``Covariance``;
    * ``InputOffset`` (``nu x 1``), ``OutputOffset`` (``ny x 1``): the operating point the
      model is about (``y - OutputOffset = G (u - InputOffset)``; the names of MATLAB's
      ``compareOptions``), zeros when the model records none;
    * :data:`MAT_MODEL_VAR`: the model artifact's JSON with `envelope`
      (:func:`read_model_mat` rebuilds the model from it).

    Every variable is computed from the model as the JSON holds it (floats rounded as in
    every artifact), so the numbers agree with the read-back model. Written atomically with
    :func:`scipy.io.savemat`; the header text, where savemat puts the creation time, is replaced
    by a fixed one (:data:`MAT_HEADER`), so the same model gives a byte-identical file.

    Parameters
    ----------
    path : path-like
        The ``.mat`` file.
    model : Model
        Polynomial or state-space model, any number of inputs and outputs.
    envelope : dict, optional
        The model artifact's envelope (a bare model envelope without inputs by default).

    Returns
    -------
    Path
        The file written.
    """
    import scipy.io

    from sysdiag.artifacts.atomic import atomic_output
    from sysdiag.artifacts.envelope import make_envelope
    from sysdiag.artifacts.jsonio import dumps_compact

    payload = {"envelope": envelope or make_envelope("model"), **model.to_dict()}
    text = dumps_compact(payload)
    content = _mat_content(Model.from_dict(json.loads(text), source=str(path)))
    content[MAT_MODEL_VAR] = text
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as fh:
            scipy.io.savemat(fh, content)
            fh.seek(0)
            fh.write(MAT_HEADER)
    return Path(path)


def _cells(grid, rows: int, cols: int):
    import numpy as np

    out = np.empty((rows, cols), dtype=object)
    for i in range(rows):
        for j in range(cols):
            out[i, j] = np.atleast_2d(np.asarray(grid[i][j], dtype=float))
    return out


def _text_cells(values: list[str]):
    import numpy as np

    out = np.empty((len(values), 1), dtype=object)
    for i, v in enumerate(values):
        out[i, 0] = v
    return out


def _mat_content(model: Model) -> dict:
    """The MATLAB variables of :func:`export_mat` but the JSON, in a fixed order."""
    import numpy as np

    from sysdiag.model.realize import noise_transfer, realize

    ny, nu = model.n_outputs, model.n_inputs
    pairs = [[model.transfer(i, j) for j in range(nu)] for i in range(ny)]
    noise = noise_transfer(model)
    ss = realize(model)
    nv = np.asarray(model.noise_variance, dtype=float).ravel()  # per output, or ny x ny
    noise_cov = np.diag(nv) if nv.size == ny else nv.reshape(ny, ny) if nv.size else nv
    if model.poly is not None:
        o = [b.poly_orders for b in model.poly]
        orders = {
            "na": np.array([[b.na] for b in o]),
            "nb": np.array([list(b.nb) for b in o]),
            "nc": np.array([[b.nc] for b in o]),
            "nd": np.array([[b.nd] for b in o]),
            "nf": np.array([list(b.nf) for b in o]),
            "nk": np.array([list(b.nk) for b in o]),
        }
    else:
        orders = {"nx": np.array([[model.ss.A.shape[0]]])}
    std = model.standard_errors()
    theta = model.parameter_vector()
    return {
        "num": _cells([[p[0] for p in row] for row in pairs], ny, nu),
        "den": _cells([[p[1] for p in row] for row in pairs], ny, nu),
        "Ts": float(model.ts),
        "structure": model.structure,
        "A": ss.A,
        "B": ss.B,
        "C": ss.C,
        "D": ss.D,
        "K": ss.K,
        "noise_num": _cells([[p[0] for p in row] for row in noise], ny, ny),
        "noise_den": _cells([[p[1] for p in row] for row in noise], ny, ny),
        "NoiseVariance": noise_cov.reshape(ny, ny) if nv.size else np.zeros((0, 0)),
        "orders": orders,
        "InputName": _text_cells([c.name for c in model.inputs]),
        "InputUnit": _text_cells([c.unit for c in model.inputs]),
        "OutputName": _text_cells([c.name for c in model.outputs]),
        "OutputUnit": _text_cells([c.unit for c in model.outputs]),
        "ParameterNames": _text_cells(model.parameter_names()),
        "ParameterValues": theta.reshape(-1, 1),
        "ParameterStd": np.zeros((0, 1)) if std is None else std.reshape(-1, 1),
        "Covariance": np.zeros((0, 0)) if model.covariance is None else model.covariance,
        "InputOffset": model.offset_arrays()[0].reshape(-1, 1),
        "OutputOffset": model.offset_arrays()[1].reshape(-1, 1),
    }


def read_model_mat(path: str | os.PathLike) -> tuple[Model, dict]:
    """Read a model back from a ``.mat`` written by :func:`export_mat`.

    The model is rebuilt from the JSON in :data:`MAT_MODEL_VAR`, checked as :func:`read_model`
    checks a JSON model, and its realisation compared with the file's ``Ts, A, B, C, D, K`` (a
    file whose matrices were edited outside sysdiag is refused rather than half-believed).

    Parameters
    ----------
    path : path-like
        A ``.mat`` file written by ``sysdiag identify --export``.

    Returns
    -------
    tuple of (Model, dict)
        The model and its envelope.

    Raises
    ------
    InputDataError
        Not a readable MAT-file, a MAT-file without the sysdiag model JSON, a malformed model,
        or matrices that do not match the JSON; one line naming the file and the variable.
    """
    import numpy as np
    import scipy.io

    from sysdiag.model.realize import realize

    p = Path(path)
    if not p.is_file():
        raise InputDataError(f"{p}: no such file")
    names = [MAT_MODEL_VAR, "Ts", "A", "B", "C", "D", "K"]
    try:
        content = scipy.io.loadmat(p, variable_names=names)
    except Exception as exc:  # scipy raises many types on a damaged or foreign file
        raise InputDataError(
            f"{p}: not a readable MAT-file ({type(exc).__name__})", hint=MAT_EXPORT_HINT
        ) from exc
    raw = content.get(MAT_MODEL_VAR)
    if raw is None:
        raise InputDataError(
            f"{p}: has no variable '{MAT_MODEL_VAR}': reading a .mat as a model needs the model "
            "JSON written by sysdiag identify",
            hint=MAT_EXPORT_HINT,
        )
    if not isinstance(raw, np.ndarray) or raw.dtype.kind != "U" or raw.size != 1:
        raise InputDataError(f"{p}: variable '{MAT_MODEL_VAR}' must be one line of text")
    try:
        payload = json.loads(str(raw.item()))
    except json.JSONDecodeError as exc:
        raise InputDataError(f"{p}: variable '{MAT_MODEL_VAR}' is not JSON ({exc.msg})") from exc
    _check_envelope_of(payload, "model", p)
    model = _model_from_payload(payload, p)
    expected = realize(model)
    for name in ("Ts", "A", "B", "C", "D", "K"):
        want = np.atleast_2d(model.ts if name == "Ts" else getattr(expected, name))
        got = content.get(name)
        scale = float(np.max(np.abs(want), initial=0.0))
        if (
            got is None
            or got.dtype.kind not in "fiu"
            or got.shape != want.shape
            or np.max(np.abs(got - want), initial=0.0) > MAT_MATRIX_RTOL * scale
        ):
            raise InputDataError(
                f"{p}: variable '{name}' does not match the model JSON it was exported with",
                hint="re-export the model rather than editing the .mat",
            )
    return model, payload["envelope"]
