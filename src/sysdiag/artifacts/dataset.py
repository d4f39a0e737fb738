"""The dataset artifact in CSV and HDF5: streaming writer, chunked reader, envelope checks.

HDF5 layout: root attributes ``kind``, ``schema_version``, ``envelope`` (JSON), ``channels``
(JSON), ``ts``, ``t0``, ``meta`` (JSON); datasets ``time`` (n,), ``u`` (n, nu), ``y`` (n, ny),
chunked and gzip-compressed so long recordings are written and read a slice at a time.

CSV layout: ``#`` header lines (``# sysdiag-dataset``, then ``# envelope: {json}``,
``# channels: [json]``, ``# ts: ...``, ``# meta: {json}``), a header row ``time_s,<columns>`` and
one row per sample, readable by ``pandas.read_csv(path, comment="#")``.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from sysdiag.artifacts.atomic import CSV_SUFFIXES, HDF5_SUFFIXES, atomic_output
from sysdiag.artifacts.envelope import check_envelope
from sysdiag.artifacts.jsonio import dumps_compact
from sysdiag.data import Channel, IOData
from sysdiag.errors import InputDataError, OutputPathError

CHUNK_SAMPLES = 65536
#: A dataset's time step may deviate from its ``ts`` by this fraction and still be read: wide
#: enough for the jitter an import accepts, narrow enough to catch a swapped, repeated or
#: missing row in a file edited by hand.
READ_STEP_TOLERANCE = 0.5
#: The meta key of a dataset of estimates over time (identify --trajectory): its values may be
#: NaN where an estimate is not defined yet, so only its time column must be finite.
TRAJECTORY_META_KEY = "trajectory_of"
CSV_MAGIC = "# sysdiag-dataset"


def dataset_format(path: str | os.PathLike) -> str:
    """``"hdf5"`` or ``"csv"`` from the file suffix; anything else is a usage error."""
    suffix = Path(path).suffix.lower()
    if suffix in HDF5_SUFFIXES:
        return "hdf5"
    if suffix in CSV_SUFFIXES:
        return "csv"
    raise OutputPathError(f"{path}: a dataset is written as .h5/.hdf5 or .csv, not '{suffix}'")


class DatasetWriter:
    """Write a dataset artifact chunk by chunk; the file appears only when :meth:`close` succeeds.

    Use as a context manager: an exception inside the block removes the temporary file.

    Parameters
    ----------
    path : path-like
        Output file, ``.h5``/``.hdf5`` or ``.csv``.
    inputs, outputs : list of Channel
        Channel descriptions.
    ts : float
        Sample time in seconds.
    envelope : dict
        Artifact envelope (:func:`sysdiag.artifacts.envelope.make_envelope`).
    t0 : float
        Time of the first sample.
    chunk_samples : int
        HDF5 chunk length.
    """

    def __init__(
        self,
        path,
        inputs: list[Channel],
        outputs: list[Channel],
        ts: float,
        envelope: dict,
        t0: float = 0.0,
        chunk_samples: int = CHUNK_SAMPLES,
    ):
        self.path = Path(path)
        self.format = dataset_format(path)
        self.inputs, self.outputs = list(inputs), list(outputs)
        self.ts, self.t0 = float(ts), float(t0)
        self.envelope = envelope
        self.meta: dict = {}
        self.n_samples = 0
        self._chunk = chunk_samples
        self._atomic = atomic_output(path)
        self._tmp = self._atomic.__enter__()
        self._closed = False
        try:
            self._open()
        except BaseException:
            self.abort()
            raise

    def _channels_json(self) -> str:
        return dumps_compact([c.to_dict() for c in [*self.inputs, *self.outputs]])

    def _open(self):
        nu, ny = len(self.inputs), len(self.outputs)
        if self.format == "hdf5":
            import h5py

            self._h5 = h5py.File(self._tmp, "w")
            opts = dict(compression="gzip", compression_opts=1, shuffle=True)
            self._time = self._h5.create_dataset(
                "time", (0,), maxshape=(None,), chunks=(self._chunk,), dtype="f8", **opts
            )
            self._u = self._matrix("u", nu, opts)
            self._y = self._matrix("y", ny, opts)
        else:
            self._fh = open(self._tmp, "w", encoding="utf-8", newline="\n")
            self._fh.write(f"{CSV_MAGIC}\n# envelope: {dumps_compact(self.envelope)}\n")
            self._fh.write(f"# channels: {self._channels_json()}\n")
            self._fh.write(f"# ts: {self.ts!r}\n")
            cols = ["time_s", *(c.column for c in self.inputs), *(c.column for c in self.outputs)]
            self._csv_header = ",".join(cols) + "\n"

    def _matrix(self, name: str, width: int, opts: dict):
        # HDF5 cannot chunk a zero-width dataset; a record without inputs (or outputs) gets a
        # fixed-shape empty dataset at close instead.
        if width == 0:
            return None
        return self._h5.create_dataset(
            name,
            (0, width),
            maxshape=(None, width),
            chunks=(self._chunk, width),
            dtype="f8",
            **opts,
        )

    def append(self, t: np.ndarray, u: np.ndarray, y: np.ndarray) -> None:
        """Append a chunk of samples: ``t`` (n,), ``u`` (n, nu), ``y`` (n, ny)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        n = t.shape[0]
        u = np.asarray(u, dtype=float).reshape(n, len(self.inputs))
        y = np.asarray(y, dtype=float).reshape(n, len(self.outputs))
        if self.format == "hdf5":
            for ds, block in ((self._time, t), (self._u, u), (self._y, y)):
                if ds is None:
                    continue
                ds.resize(self.n_samples + n, axis=0)
                ds[self.n_samples : self.n_samples + n] = block
        else:
            self._flush_meta_if_needed()
            block = np.column_stack([t, u, y])
            np.savetxt(self._fh, block, delimiter=",", fmt="%.17g")
        self.n_samples += n

    def _flush_meta_if_needed(self):
        # The header row is written lazily so meta set before the first append goes on top;
        # meta that changes later is written again as a trailing comment line at close.
        if getattr(self, "_csv_header", None) is not None:
            self._meta_written = dumps_compact(self.meta)
            self._fh.write(f"# meta: {self._meta_written}\n")
            self._fh.write(self._csv_header)
            self._csv_header = None

    def close(self) -> Path:
        """Finish the file and move it into place."""
        if self._closed:
            return self.path
        try:
            if self.format == "hdf5":
                for name, ds, width in (
                    ("u", self._u, len(self.inputs)),
                    ("y", self._y, len(self.outputs)),
                ):
                    if ds is None:
                        self._h5.create_dataset(name, shape=(self.n_samples, width), dtype="f8")
                attrs = self._h5.attrs
                attrs["kind"] = "dataset"
                attrs["schema_version"] = self.envelope["schema_version"]
                attrs["envelope"] = dumps_compact(self.envelope)
                attrs["channels"] = self._channels_json()
                attrs["ts"] = self.ts
                attrs["t0"] = self.t0
                attrs["meta"] = dumps_compact(self.meta)
                self._h5.close()
            else:
                self._flush_meta_if_needed()
                if dumps_compact(self.meta) != self._meta_written:
                    self._fh.write(f"# meta: {dumps_compact(self.meta)}\n")
                self._fh.close()
            self._atomic.__exit__(None, None, None)
        except BaseException as exc:
            self.abort(exc)
            raise
        self._closed = True
        return self.path

    def abort(self, exc: BaseException | None = None) -> None:
        """Discard the temporary file."""
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(Exception):
            if self.format == "hdf5" and hasattr(self, "_h5"):
                self._h5.close()
            elif hasattr(self, "_fh"):
                self._fh.close()
        err = exc or RuntimeError("aborted")
        with contextlib.suppress(BaseException):
            self._atomic.__exit__(type(err), err, None)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc_type is None:
            self.close()
        else:
            self.abort(exc)
        return False


def write_dataset(path, data: IOData, envelope: dict) -> Path:
    """Write an in-memory :class:`IOData` as a dataset artifact."""
    with DatasetWriter(path, data.inputs, data.outputs, data.ts, envelope, data.t0) as w:
        w.meta = dict(data.meta)
        for start in range(0, max(data.n_samples, 1), CHUNK_SAMPLES):
            stop = min(start + CHUNK_SAMPLES, data.n_samples)
            if stop <= start:
                break
            w.append(data.time[start:stop], data.u[start:stop], data.y[start:stop])
    return Path(path)


class DatasetReader:
    """Open a dataset artifact, check its envelope, and read it whole or in chunks.

    Parameters
    ----------
    path : path-like
        A ``.h5``/``.hdf5`` or ``.csv`` dataset written by sysdiag.
    """

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise InputDataError(f"{path}: no such file")
        suffix = self.path.suffix.lower()
        if suffix in HDF5_SUFFIXES:
            self._open_hdf5()
        elif suffix in CSV_SUFFIXES:
            self._open_csv()
        else:
            kind = _json_artifact_kind(self.path)
            if kind:
                raise InputDataError(
                    f"{path}: is a {kind} artifact, expected a dataset",
                    hint="a dataset comes from `sysdiag acquire`",
                )
            raise InputDataError(f"{path}: not a dataset file (expected .h5, .hdf5 or .csv)")

    # -- HDF5 ---------------------------------------------------------------------------------
    def _open_hdf5(self):
        import h5py

        try:
            with h5py.File(self.path, "r") as f:
                attrs = dict(f.attrs)
                self._check(_json_attr(attrs, "envelope", self.path))
                channels = _json_attr(attrs, "channels", self.path)
                self.meta = _json_object(_json_attr(attrs, "meta", self.path), "meta", self.path)
                self.ts = float(attrs["ts"])
                self.t0 = float(attrs.get("t0", 0.0))
                for name in ("time", "u", "y"):
                    if name not in f:
                        raise InputDataError(f"{self.path}: dataset '{name}' is missing")
                self.n_samples = int(f["time"].shape[0])
                shapes = {name: tuple(f[name].shape) for name in ("time", "u", "y")}
        except InputDataError:
            raise
        except Exception as exc:  # h5py raises OSError/KeyError/ValueError on broken files
            raise InputDataError(
                f"{self.path}: not a readable HDF5 dataset (truncated or corrupt: {_short(exc)})"
            ) from exc
        self._set_channels(channels)
        n, nu, ny = self.n_samples, len(self.inputs), len(self.outputs)
        if shapes != {"time": (n,), "u": (n, nu), "y": (n, ny)}:
            raise InputDataError(
                f"{self.path}: arrays of shapes {shapes} do not match {nu} input and {ny} output "
                "channel(s) over the time column"
            )
        self.format = "hdf5"

    # -- CSV ----------------------------------------------------------------------------------
    def _open_csv(self):
        header: dict[str, str] = {}
        try:
            with open(self.path, encoding="utf-8") as fh:
                first = fh.readline().rstrip("\n")
                if first != CSV_MAGIC:
                    raise InputDataError(
                        f"{self.path}: not a sysdiag dataset (first line is not '{CSV_MAGIC}')",
                        hint="import raw files with `sysdiag acquire --from FILE`",
                    )
                self._header_lines = 1
                self._columns_line = None
                for line in fh:
                    if not line.startswith("#"):
                        self._columns_line = line.rstrip("\n")
                        break
                    self._header_lines += 1
                    key, _, value = line[1:].strip().partition(":")
                    header[key.strip()] = value.strip()
        except UnicodeDecodeError as exc:
            raise InputDataError(f"{self.path}: not a text file ({_short(exc)})") from exc
        envelope = _json_text(header.get("envelope"), "envelope", self.path)
        self._check(envelope)
        channels = _json_text(header.get("channels"), "channels", self.path)
        trailing = _trailing_meta_line(self.path)
        meta = _json_text(trailing or header.get("meta", "{}"), "meta", self.path)
        self.meta = _json_object(meta, "meta", self.path)
        try:
            self.ts = float(header["ts"])
        except (KeyError, ValueError) as exc:
            raise InputDataError(f"{self.path}: header line 'ts' missing or not a number") from exc
        self._set_channels(channels)
        self.format = "csv"
        self.n_samples = None
        self.t0 = 0.0

    def _check(self, envelope):
        if not isinstance(envelope, dict):
            raise InputDataError(f"{self.path}: envelope is not a JSON object")
        self.envelope = check_envelope(envelope, "dataset", self.path)

    def _set_channels(self, channels):
        try:
            chans = [Channel(**c) for c in channels]
        except TypeError as exc:
            raise InputDataError(f"{self.path}: channel list is malformed") from exc
        self.inputs = [c for c in chans if c.role == "input"]
        self.outputs = [c for c in chans if c.role != "input"]

    def iter_chunks(self, chunk_samples: int = CHUNK_SAMPLES) -> Iterator[tuple]:
        """Yield ``(t, u, y)`` blocks of at most ``chunk_samples`` samples, each checked.

        The checks of an import, on the file as it is now (it may have been edited): every
        value finite, time increasing by ``ts`` (within :data:`READ_STEP_TOLERANCE`), the
        channel counts of the header.

        Raises
        ------
        InputDataError
            Naming the file, the data row (1-based) and the column at fault.
        """
        row, last_t = 0, None
        for t, u, y in self._raw_chunks(chunk_samples):
            self._check_block(t, u, y, row, last_t)
            if t.size:
                row, last_t = row + t.size, float(t[-1])
            yield t, u, y

    def _check_block(self, t, u, y, row: int, last_t: float | None) -> None:
        columns = ["time_s", *(c.column for c in self.inputs), *(c.column for c in self.outputs)]
        block = np.column_stack([t, u, y]) if t.size else np.zeros((0, len(columns)))
        bad = ~np.isfinite(block)
        if TRAJECTORY_META_KEY in self.meta:
            bad[:, 1:] = False
        if bad.any():
            r, c = np.argwhere(bad)[0]
            raise InputDataError(
                f"{self.path}: data row {row + r + 1}, column '{columns[c]}': "
                f"{block[r, c]} is not a finite number"
            )
        steps = np.diff(np.concatenate([[last_t], t]) if last_t is not None else t)
        off = np.flatnonzero(np.abs(steps - self.ts) > READ_STEP_TOLERANCE * self.ts)
        if off.size:
            k = int(off[0]) + (0 if last_t is not None else 1)
            raise InputDataError(
                f"{self.path}: data row {row + k + 1}: time {t[k]:.10g} s does not follow the "
                f"previous row by ts = {self.ts:.10g} s (rows out of order, repeated or missing)"
            )

    def _raw_chunks(self, chunk_samples: int) -> Iterator[tuple]:
        if self.format == "hdf5":
            import h5py

            try:
                with h5py.File(self.path, "r") as f:
                    n = f["time"].shape[0]
                    for start in range(0, n, chunk_samples):
                        stop = min(start + chunk_samples, n)
                        yield f["time"][start:stop], f["u"][start:stop], f["y"][start:stop]
            except (OSError, KeyError, ValueError) as exc:
                raise InputDataError(f"{self.path}: unreadable data ({_short(exc)})") from exc
            return
        yield from self._iter_csv(chunk_samples)

    def _iter_csv(self, chunk_samples):
        import pandas as pd

        nu, ny = len(self.inputs), len(self.outputs)
        expected = ["time_s", *(c.column for c in self.inputs), *(c.column for c in self.outputs)]
        if self._columns_line is None:
            raise InputDataError(f"{self.path}: no column header row after the '#' lines")
        got = self._columns_line.split(",")
        if got != expected:
            raise InputDataError(
                f"{self.path}: columns {got} do not match the header's channels {expected}"
            )
        row = 0
        try:
            with pd.read_csv(
                self.path, comment="#", chunksize=chunk_samples, dtype=float, engine="c"
            ) as reader:
                for block in reader:
                    arr = block.to_numpy(dtype=float)
                    if arr.shape[1] != 1 + nu + ny:
                        raise InputDataError(
                            f"{self.path}: rows after data row {row} have "
                            f"{arr.shape[1]} columns, expected {1 + nu + ny}"
                        )
                    row += arr.shape[0]
                    yield arr[:, 0], arr[:, 1 : 1 + nu], arr[:, 1 + nu : 1 + nu + ny]
        except UnicodeDecodeError as exc:
            raise InputDataError(
                f"{self.path}: not UTF-8 text after data row {row} ({_short(exc)})"
            ) from exc
        except ValueError as exc:
            message = self._non_numeric(row, expected) or f"{self.path}: {_short(exc)}"
            raise InputDataError(message) from exc

    def _non_numeric(self, row: int, columns: list[str]) -> str | None:
        """The first non-numeric cell at or after data row ``row`` (0-based), as a message."""
        seen = 0
        with open(self.path, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith("#") or not line.strip():
                    continue
                if seen == 0:  # the column header row
                    seen = 1
                    continue
                if seen > row:
                    for name, cell in zip(columns, line.rstrip("\n").split(","), strict=False):
                        try:
                            float(cell)
                        except ValueError:
                            return (
                                f"{self.path}: data row {seen}, column '{name}': {cell.strip()!r} "
                                "is not a number"
                            )
                seen += 1
        return None

    def read(self) -> IOData:
        """Load the whole dataset as :class:`IOData`."""
        ts, us, ys = [], [], []
        for t, u, y in self.iter_chunks():
            ts.append(t)
            us.append(u)
            ys.append(y)
        nu, ny = len(self.inputs), len(self.outputs)
        t = np.concatenate(ts) if ts else np.zeros(0)
        u = np.concatenate(us) if us else np.zeros((0, nu))
        y = np.concatenate(ys) if ys else np.zeros((0, ny))
        if t.size == 0:
            raise InputDataError(f"{self.path}: the dataset holds no samples")
        t0 = float(t[0])
        return IOData(u, y, self.ts, self.inputs, self.outputs, t0, dict(self.meta))


def read_dataset(path) -> IOData:
    """Read a dataset artifact (CSV or HDF5) into memory, refusing other kinds."""
    return DatasetReader(path).read()


def _json_artifact_kind(path) -> str | None:
    """The ``kind`` of a JSON artifact's envelope, or None when the file is not one."""
    try:
        with open(path, encoding="utf-8") as fh:
            payload = json.loads(fh.read(1 << 22))
        return str(payload["envelope"]["kind"])
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        return None


def _trailing_meta_line(path, tail_bytes: int = 1 << 16) -> str | None:
    """The last ``# meta:`` line in the file's tail, if the writer appended one at close."""
    with open(path, "rb") as fh:
        fh.seek(0, os.SEEK_END)
        size = fh.tell()
        fh.seek(max(0, size - tail_bytes))
        tail = fh.read().decode("utf-8", "replace")
    lines = tail.rstrip("\n").split("\n")
    last = lines[-1] if lines else ""
    return last[len("# meta:") :].strip() if last.startswith("# meta:") else None


def _json_attr(attrs: dict, key: str, path) -> object:
    if key not in attrs:
        raise InputDataError(
            f"{path}: not a sysdiag dataset (attribute '{key}' missing)",
            hint="import raw files with `sysdiag acquire --from FILE`",
        )
    value = attrs[key]
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    return _json_text(str(value), key, path)


def _json_object(value: object, key: str, path) -> dict:
    if not isinstance(value, dict):
        raise InputDataError(f"{path}: header '{key}' must be a JSON object, not {value!r:.40}")
    return value


def _json_text(text: str | None, key: str, path) -> object:
    if text is None:
        raise InputDataError(f"{path}: header '{key}' is missing")
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputDataError(f"{path}: header '{key}' is not valid JSON ({exc.msg})") from exc


def _short(exc: BaseException) -> str:
    return " ".join(str(exc).split())[:120] or type(exc).__name__
