"""The frf artifact: a frequency response as CSV with the envelope in ``#`` header lines.

Layout (readable by ``pandas.read_csv(path, comment="#")``)::

    # sysdiag-frf
    # envelope: {"config": {"bode": {...}}, "inputs": [{"path": ..., "sha256": ...}], "kind": "frf"}
    # frf: {"role": "model", "method": "model", "inputs": [...], "outputs": [...], "ts": ..., ...}
    freq_hz,mag_db_<out>/<in>,phase_deg_<out>/<in>,real_<out>/<in>,imag_<out>/<in>,...
    0.25,12.3,...

The data columns are :func:`sysdiag.frequency.frf_columns` (``freq_hz``, then per channel pair
``"output/input"``: ``mag_db``, ``phase_deg`` (unwrapped), ``real``, ``imag``, ``coherence``,
``mag_db_low``, ``mag_db_high``, ``phase_deg_low``, ``phase_deg_high``), followed by the band
details ``std_mag``, ``std_phase_deg`` and ``band_valid`` (1/0) per pair and, with several inputs,
``multiple_coherence_<output>`` per output. Missing values are written ``nan``, a band reaching
zero magnitude ``-inf``. Every float is written with :data:`FLOAT_FORMAT`, so the same response
gives a byte-identical file; the reader rebuilds the response from ``real`` and ``imag``.

The ``frf`` header line holds the metadata of :class:`~sysdiag.frequency.FrequencyResponse`
(method, channel names, confidence, band method, averages, sample time, estimator settings),
the ``role`` (``"model"`` or ``"data"``) and ``companion``, the file name of the other half
when ``sysdiag bode`` wrote a model response and a data estimate side by side.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sysdiag.artifacts.atomic import (
    CSV_SUFFIXES,
    HDF5_SUFFIXES,
    check_output_file,
    write_text_atomic,
)
from sysdiag.artifacts.envelope import check_envelope
from sysdiag.artifacts.jsonio import dumps_compact
from sysdiag.errors import InputDataError
from sysdiag.frequency.report import PAIR_QUANTITIES, frf_column_name, frf_columns, pair_columns
from sysdiag.frequency.response import FrequencyResponse

CSV_MAGIC = "# sysdiag-frf"
#: 14 significant digits: a relative round-trip error below 1e-13, and no digits deep enough to
#: show last-bit floating-point noise in the file.
FLOAT_FORMAT = "%.14g"
ROLES = ("model", "data")
#: Per-pair columns written after :func:`frf_columns`'s.
EXTRA_PAIR_QUANTITIES = ("std_mag", "std_phase_deg", "band_valid")
MULTIPLE_COHERENCE = "multiple_coherence"
_META_KEYS = ("method", "inputs", "outputs", "confidence", "band_method", "n_averages", "ts")
_BAND_ARRAYS = ("mag_db_low", "mag_db_high", "phase_deg_low", "phase_deg_high")


def frf_table(fr: FrequencyResponse) -> dict[str, np.ndarray]:
    """All columns of the frf CSV (each of shape (n,)), in order: those of
    :func:`sysdiag.frequency.frf_columns`, the band details per pair and, with several inputs,
    the multiple coherence per output (see the module docstring)."""
    cols = frf_columns(fr)
    extra = {"std_mag": fr.std_mag, "std_phase_deg": fr.std_phase, "band_valid": fr.band_valid}
    cols.update(pair_columns(fr, {q: extra[q] for q in EXTRA_PAIR_QUANTITIES}))
    nan = np.full(fr.freq_hz.shape, np.nan)
    if fr.n_inputs > 1:
        for i, out in enumerate(fr.outputs):
            mult = nan if fr.multiple_coherence is None else fr.multiple_coherence[:, i]
            cols[f"{MULTIPLE_COHERENCE}_{out}"] = np.asarray(mult, dtype=float)
    return cols


def frf_metadata(fr: FrequencyResponse, role: str = "model", companion: str | None = None) -> dict:
    """The ``frf`` header line's content."""
    if role not in ROLES:
        raise ValueError(f"role must be one of {ROLES}, got {role!r}")
    meta = {key: getattr(fr, key) for key in _META_KEYS}
    meta.update(role=role, companion=companion, info=fr.info, n_points=int(fr.freq_hz.size))
    return meta


def format_frf_csv(
    fr: FrequencyResponse, envelope: dict, role: str = "model", companion: str | None = None
) -> str:
    """The frf artifact as text (deterministic: same response, same bytes).

    Parameters
    ----------
    fr : FrequencyResponse
    envelope : dict
        Envelope of kind ``"frf"`` (:func:`sysdiag.artifacts.envelope.make_envelope`).
    role : {"model", "data"}
        Whether the response is a model's or an estimate from data.
    companion : str, optional
        File name of the other half of the same ``bode`` run.

    Returns
    -------
    str
    """
    return "".join(iter_frf_csv(fr, envelope, role, companion))


#: Rows formatted at once by :func:`iter_frf_csv` (bounds the memory of a long estimate's file).
CSV_CHUNK_ROWS = 16384


def iter_frf_csv(
    fr: FrequencyResponse, envelope: dict, role: str = "model", companion: str | None = None
) -> Iterator[str]:
    """The text of :func:`format_frf_csv` in pieces: the header, then
    :data:`CSV_CHUNK_ROWS` rows at a time (a long data estimate's file is never held whole)."""
    check_envelope(envelope, "frf", "frf envelope")
    cols = frf_table(fr)
    yield "\n".join([
        CSV_MAGIC,
        f"# envelope: {dumps_compact(envelope)}",
        f"# frf: {dumps_compact(frf_metadata(fr, role, companion))}",
        ",".join(cols),
    ]) + "\n"  # fmt: skip
    columns = [np.asarray(c, dtype=float) for c in cols.values()]
    row_format = ",".join([FLOAT_FORMAT] * len(columns)) + "\n"  # one %-format per row
    for k in range(0, fr.freq_hz.size, CSV_CHUNK_ROWS):
        block = np.column_stack([c[k : k + CSV_CHUNK_ROWS] for c in columns])
        yield "".join([row_format % tuple(row) for row in block.tolist()])


def frf_csv_writer(
    fr: FrequencyResponse, envelope: dict, role: str = "model", companion: str | None = None
):
    """A writer (``sysdiag.artifacts.atomic.write_all``) of the frf CSV, piece by piece."""

    def write(tmp: Path) -> None:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            for text in iter_frf_csv(fr, envelope, role, companion):
                fh.write(text)

    return write


def write_frf(
    path: str | os.PathLike,
    fr: FrequencyResponse,
    envelope: dict,
    role: str = "model",
    companion: str | None = None,
) -> Path:
    """Write the frf artifact atomically (see :func:`format_frf_csv`).

    Raises
    ------
    OutputPathError
        The path does not end in ``.csv`` or cannot be written.
    """
    check_frf_path(path)
    return write_text_atomic(path, format_frf_csv(fr, envelope, role, companion))


def check_frf_path(path: str | os.PathLike) -> Path:
    """Refuse a frf output that cannot be written or does not end in ``.csv``."""
    return check_output_file(path, CSV_SUFFIXES, "a frequency response")


def read_frf(path: str | os.PathLike) -> tuple[FrequencyResponse, dict]:
    """Read a frf artifact back into a :class:`FrequencyResponse`.

    Parameters
    ----------
    path : path-like

    Returns
    -------
    (FrequencyResponse, dict)
        The response (its ``info`` gains ``role`` and ``companion``) and the envelope.

    Raises
    ------
    InputDataError
        Missing file, another artifact kind (a model, a dataset), a malformed header or
        columns that do not match it; one line naming the file.
    """
    p = Path(path)
    envelope, meta = _read_header(p)
    import pandas as pd

    try:
        frame = pd.read_csv(p, comment="#", dtype=float, engine="c")
    except ValueError as exc:
        raise InputDataError(f"{p}: non-numeric value in the frf table ({_short(exc)})") from exc
    try:
        fr = _response_from_frame(frame, meta)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputDataError(
            f"{p}: frf columns do not match its header ({type(exc).__name__}: {_short(exc)})"
        ) from exc
    return fr, envelope


def _read_header(p: Path) -> tuple[dict, dict]:
    if not p.is_file():
        raise InputDataError(f"{p}: no such file")
    header: dict[str, str] = {}
    try:
        with open(p, encoding="utf-8") as fh:
            first = fh.readline().rstrip("\n")
            if first != CSV_MAGIC:
                raise _wrong_kind(p, first, fh)
            for line in fh:
                if not line.startswith("#"):
                    break
                key, _, value = line[1:].strip().partition(":")
                header[key.strip()] = value.strip()
    except UnicodeDecodeError as exc:
        raise _wrong_kind(p, "", None) from exc
    envelope = _json(header.get("envelope"), "envelope", p)
    check_envelope(envelope, "frf", p)
    meta = _json(header.get("frf"), "frf", p)
    return envelope, meta


def _wrong_kind(p: Path, first: str, fh) -> InputDataError:
    """The one-line refusal of a file that is not a frf artifact, naming what it is."""
    kind = None
    if first.startswith("# sysdiag-"):
        kind = first[len("# sysdiag-") :].strip()
    elif first.lstrip().startswith("{") and fh is not None:
        try:
            kind = json.loads(first + fh.read(1 << 22))["envelope"]["kind"]
        except (ValueError, KeyError, TypeError):
            kind = None
    elif p.suffix.lower() in HDF5_SUFFIXES:
        kind = "dataset"
    what = f"is a {kind} artifact" if kind else "is not a sysdiag frf artifact"
    return InputDataError(
        f"{p}: {what}, expected a frf", hint="a frf artifact is written by `sysdiag bode`"
    )


def _json(text: str | None, key: str, p: Path):
    if text is None:
        raise InputDataError(f"{p}: header line '{key}' is missing")
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputDataError(f"{p}: header '{key}' is not valid JSON ({exc.msg})") from exc
    if not isinstance(value, dict):
        raise InputDataError(f"{p}: header '{key}' is not a JSON object")
    return value


def _response_from_frame(frame, meta: dict) -> FrequencyResponse:
    inputs, outputs = list(meta["inputs"]), list(meta["outputs"])
    n, ny, nu = len(frame), len(outputs), len(inputs)

    def pair_array(quantity: str) -> np.ndarray:
        arr = np.empty((n, ny, nu))
        for i, out in enumerate(outputs):
            for j, inp in enumerate(inputs):
                arr[:, i, j] = frame[frf_column_name(quantity, f"{out}/{inp}")].to_numpy()
        return arr

    def optional(quantity: str) -> np.ndarray | None:
        arr = pair_array(quantity)
        return None if np.all(np.isnan(arr)) else arr

    kwargs: dict = {q: optional(q) for q in _BAND_ARRAYS}
    kwargs["coherence"] = optional("coherence")
    kwargs["std_mag"] = optional("std_mag")
    kwargs["std_phase"] = optional("std_phase_deg")
    valid = optional("band_valid")
    kwargs["band_valid"] = None if valid is None else valid > 0
    if nu > 1:
        mult = np.column_stack([frame[f"{MULTIPLE_COHERENCE}_{o}"].to_numpy() for o in outputs])
        kwargs["multiple_coherence"] = None if np.all(np.isnan(mult)) else mult
    elif kwargs["coherence"] is not None:
        kwargs["multiple_coherence"] = kwargs["coherence"][:, :, 0].copy()
    expected = ["freq_hz", *frf_columns_names(inputs, outputs)]
    if list(frame.columns[: len(expected)]) != expected:
        raise ValueError("column order differs from frf_columns")
    info = dict(meta.get("info") or {})
    info.update(role=meta.get("role"), companion=meta.get("companion"))
    return FrequencyResponse(
        freq_hz=frame["freq_hz"].to_numpy(),
        response=pair_array("real") + 1j * pair_array("imag"),
        method=meta["method"],
        inputs=inputs,
        outputs=outputs,
        confidence=meta.get("confidence"),
        band_method=meta.get("band_method"),
        n_averages=meta.get("n_averages"),
        ts=meta.get("ts"),
        info=info,
        **kwargs,
    )


def frf_columns_names(inputs: list[str], outputs: list[str]) -> list[str]:
    """Names of the per-pair columns of :func:`frf_columns`, in order (without ``freq_hz``)."""
    return [
        frf_column_name(q, f"{o}/{i}") for o in outputs for i in inputs for q in PAIR_QUANTITIES
    ]


def _short(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:120] or type(exc).__name__
