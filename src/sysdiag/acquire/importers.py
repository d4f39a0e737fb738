"""Import measured data: the chunked-source interface and :func:`open_source`.

A :class:`Source` describes a recording (file or port) and streams it as :class:`Chunk` blocks
of time stamps, inputs and outputs; nothing is loaded whole unless the format requires it
(MAT v4-v7 files are read into memory by scipy). Every problem with the input file is raised as
:class:`~sysdiag.errors.InputDataError` with one line naming the file, the column and the row.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Literal

import lazy_loader
from pydantic import AfterValidator, Field, field_validator, model_validator

from sysdiag.acquire.scaling import ScaleSpec, apply_scale, parse_scale
from sysdiag.acquire.units import QUANTITY_OF_UNIT, normalize_unit, unit_from_name
from sysdiag.config.base import StrictModel
from sysdiag.data import QUANTITIES, Channel, column_name
from sysdiag.errors import ConfigError, InputDataError, SysdiagError

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

FORMATS = ("csv", "hdf5", "mat", "tdms", "lvm", "npy", "uff")
SUFFIXES = {
    ".csv": "csv",
    ".txt": "csv",
    ".dat": "csv",
    ".h5": "hdf5",
    ".hdf5": "hdf5",
    ".mat": "mat",
    ".tdms": "tdms",
    ".lvm": "lvm",
    ".npy": "npy",
    ".uff": "uff",
    ".unv": "uff",
}


def _valid_scale(value: str | float) -> str | float:
    parse_scale(value)
    return value


class ImportConfig(StrictModel):
    """Where and how to read a measured recording (``acquire.import``).

    Attributes
    ----------
    header : bool or None
        Whether a text file starts with a row of column names; ``None`` (default) detects it:
        when the first non-comment row parses entirely as numbers there is no header. Columns
        of a headerless file are selected by 0-based index and named ``col0``, ``col1`` ...
    columns : list of str or None
        Names for the columns of a headerless text file or the signals of a ``.npy`` array
        (then usable as selectors and channel names).
    time_scale : float
        Seconds per unit of the time column (e.g. 1e-3 for ms, the sample time for a sample
        counter); multiplies the time stamps read from the file.
    units, quantities : dict of str to str
        Unit and quantity per column name or selector; they override the file's attributes
        and the name's unit suffix.
    scale : dict of str to str or float
        Sensor sensitivity or unit scaling per column name or selector, into SI units:
        ``{accel_raw: 100mV/g, disp: mm, force: 2.5N/V, u: 2.5}``
        (:mod:`sysdiag.acquire.scaling`).
    """

    path: str
    format: Literal["auto", "csv", "hdf5", "mat", "tdms", "lvm", "npy", "uff"] = "auto"
    time: str | int | None = None
    ts: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    header: bool | None = None
    columns: list[str] | None = None
    time_scale: float = Field(default=1.0, gt=0, allow_inf_nan=False)
    inputs: list[str | int] = Field(default_factory=list)
    outputs: list[str | int] = Field(default_factory=list)
    units: dict[str, str] = Field(default_factory=dict)
    quantities: dict[str, str] = Field(default_factory=dict)
    scale: dict[str, Annotated[str | float, AfterValidator(_valid_scale)]] = Field(
        default_factory=dict
    )
    delimiter: str | None = None
    comment: str = "#"
    chunk_size: int = Field(default=65536, ge=1)

    @field_validator("quantities")
    @classmethod
    def _known_quantities(cls, value: dict[str, str]) -> dict[str, str]:
        for key, q in value.items():
            if q not in QUANTITIES:
                known = ", ".join(QUANTITIES)
                raise ValueError(f"quantity of '{key}': '{q}' is not one of {known}")
        return value

    @field_validator("delimiter")
    @classmethod
    def _one_char(cls, value: str | None) -> str | None:
        named = ("tab", "\\t", "whitespace", "space", "comma")
        if value is not None and len(value) != 1 and value.lower() not in named:
            raise ValueError("delimiter must be one character, 'tab' or 'whitespace'")
        return value

    @field_validator("comment")
    @classmethod
    def _comment_char(cls, value: str) -> str:
        if len(value) > 1:
            raise ValueError("comment must be a single character (or empty for none)")
        return value

    @model_validator(mode="after")
    def _some_channel(self) -> ImportConfig:
        if not self.inputs and not self.outputs:
            raise ValueError("name at least one input or output column")
        if self.columns is not None and len(set(self.columns)) != len(self.columns):
            raise ValueError("columns: each name may appear once")
        return self


@dataclass
class Chunk:
    """A block of consecutive samples.

    Attributes
    ----------
    t : ndarray, shape (n,)
        Time stamps in seconds (float64).
    u : ndarray, shape (n, n_inputs)
    y : ndarray, shape (n, n_outputs)
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass
class Source:
    """A recording that can be streamed (any number of times) as :class:`Chunk` blocks.

    Attributes
    ----------
    path : str or None
        File or port it comes from (used in messages).
    inputs, outputs : list of Channel
        Channel descriptions, roles ``"input"`` and ``"output"``.
    ts : float or None
        Known sample time in s (from the config or the file), ``None`` if unknown.
    n_samples : int or None
        Number of samples if known in advance.
    reader : callable
        ``reader(chunk_size) -> iterator of Chunk``; use :meth:`iter_chunks` instead.
    chunk_size : int
        Default block length of :meth:`iter_chunks`.
    meta : dict
        Provenance: ``format``, ``columns`` (file labels of inputs then outputs),
        ``time_column``, for imported files ``import_channels`` (per channel its ``column``,
        ``name``, ``unit``, ``quantity``, ``unit_from``: where the column's unit came from,
        ``given`` (command line or config), ``file``, ``name`` (suffix), ``system`` or None,
        and any ``scale`` record of :mod:`sysdiag.acquire.scaling`), and for checked sources
        ``quality``.
    """

    path: str | None
    inputs: list[Channel]
    outputs: list[Channel]
    ts: float | None
    n_samples: int | None
    reader: Callable[[int], Iterator[Chunk]] | None = field(default=None, repr=False)
    chunk_size: int = 65536
    meta: dict = field(default_factory=dict)

    def iter_chunks(self, chunk_size: int | None = None) -> Iterator[Chunk]:
        """Stream the recording in blocks of at most ``chunk_size`` samples.

        Parameters
        ----------
        chunk_size : int, optional
            Block length; default :attr:`chunk_size` (65536 unless configured).

        Yields
        ------
        Chunk

        Raises
        ------
        InputDataError
            On any problem with the data, naming the file, column and row.
        """
        size = self.chunk_size if chunk_size is None else int(chunk_size)
        if size < 1:
            raise ConfigError(f"chunk size must be at least 1, got {size}")
        return _guarded(self.path, self.reader, size)

    @property
    def labels(self) -> list[str]:
        """Column labels of inputs then outputs, as in the file (for messages)."""
        cols = self.meta.get("columns")
        n = len(self.inputs) + len(self.outputs)
        if isinstance(cols, list) and len(cols) == n:
            return [str(c) for c in cols]
        return [c.column for c in [*self.inputs, *self.outputs]]

    @classmethod
    def from_arrays(
        cls,
        t,
        u,
        y,
        inputs: list[Channel],
        outputs: list[Channel],
        path: str | None = None,
        ts: float | None = None,
        meta: dict | None = None,
    ) -> Source:
        """An in-memory source (e.g. a streamed or generated record) with the same interface.

        Parameters
        ----------
        t : array_like, shape (n,)
            Time stamps in s.
        u, y : array_like, shape (n, n_inputs) and (n, n_outputs)
            Samples.
        inputs, outputs : list of Channel
            Channel descriptions.
        path : str, optional
            Name used in messages.
        ts : float, optional
            Known sample time.
        meta : dict, optional
            Provenance.
        """
        t = np.asarray(t, dtype=float).reshape(-1)
        u = np.asarray(u, dtype=float).reshape(len(t), len(inputs))
        y = np.asarray(y, dtype=float).reshape(len(t), len(outputs))

        def reader(size: int) -> Iterator[Chunk]:
            for s in range(0, len(t), size):
                yield Chunk(t[s : s + size], u[s : s + size], y[s : s + size])

        return cls(path, list(inputs), list(outputs), ts, len(t), reader, meta=dict(meta or {}))


def _guarded(path: str | None, reader, size: int) -> Iterator[Chunk]:
    """Run a chunk reader, turning any stray exception into an InputDataError on the file."""
    if reader is None:
        return
    try:
        yield from reader(size)
    except SysdiagError:
        raise
    except Exception as exc:
        from sysdiag.acquire.formats.common import short

        raise InputDataError(f"{path or '<source>'}: cannot be read ({short(exc)})") from exc


def detect_format(path: str, fmt: str = "auto") -> str:
    """The reader for ``path``: ``fmt`` unless ``"auto"``, else from the suffix.

    Raises
    ------
    InputDataError
        If the suffix is not one of the known ones.
    """
    if fmt != "auto":
        return fmt
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        raise InputDataError(
            f"{path}: unknown file type '{suffix}' (known: {', '.join(SUFFIXES)})",
            hint="set the format: csv, hdf5, mat, tdms, lvm, npy or uff",
        )
    return SUFFIXES[suffix]


def open_source(cfg: ImportConfig, channels: dict[str, Channel] | None = None) -> Source:
    """Open a measured recording for chunked reading.

    Parameters
    ----------
    cfg : ImportConfig
        File, format, time column, sample time, input and output columns.
    channels : dict of str to Channel, optional
        Channel metadata (name, unit, quantity) keyed by column name or selector, e.g. from
        the config's system block; overrides ``cfg.units``/``cfg.quantities`` and units found
        in the file. Roles are set from the position (inputs/outputs).

    Returns
    -------
    Source
        With ``ts`` from ``cfg.ts`` or the file (``Delta_X``, ``wf_increment``, a ``ts`` or
        ``Fs`` attribute or variable), ``n_samples`` when the format knows it; time stamps read
        from a time column are multiplied by ``cfg.time_scale``; channels in ``cfg.scale``
        scaled into SI units.

    Raises
    ------
    InputDataError
        Missing or unreadable file, unknown format, missing column (with the closest name),
        no time column and no sample time, and (during iteration) text in a numeric column.
    ConfigError
        A scale for no imported channel, or one that clashes with the channel's unit or
        quantity (a sensitivity for a channel not in volts).
    """
    label = str(cfg.path)
    p = Path(cfg.path)
    if not p.exists():
        raise InputDataError(f"{label}: no such file")
    if p.is_dir():
        raise InputDataError(f"{label}: is a directory, not a data file")
    try:
        with open(p, "rb"):
            pass
    except OSError as exc:
        raise InputDataError(f"{label}: cannot be opened ({exc.strerror or exc})") from exc
    fmt = detect_format(label, cfg.format)
    plan = _reader(fmt)(cfg, label)
    ts = cfg.ts if cfg.ts is not None else plan.ts
    if plan.time_label is None and ts is None:
        raise InputDataError(
            f"{label}: no sample time: {plan.time_note} and no ts is given",
            hint="pass --ts SECONDS or name the time column with --time",
        )
    nu = len(cfg.inputs)
    sels = [*cfg.inputs, *cfg.outputs]
    _check_scale_keys(cfg, sels, plan.labels)
    resolved = [
        _channel(sel, lab, "input" if i < nu else "output", cfg, plan, channels)
        for i, (sel, lab) in enumerate(zip(sels, plan.labels, strict=True))
    ]
    chans = [ch for ch, _, _ in resolved]
    factors = np.array([factor for _, factor, _ in resolved], dtype=float)
    scaled = bool(np.any(factors != 1.0))
    t0, blocks, scale = plan.t0, plan.blocks, cfg.time_scale

    def reader(size: int) -> Iterator[Chunk]:
        for row0, t, data in blocks(size):
            if t is None:
                t = t0 + ts * np.arange(row0, row0 + data.shape[0], dtype=float)
            elif scale != 1.0:
                t = np.asarray(t, dtype=float) * scale
            if scaled:
                # a new array: a reader may hand out views of data it keeps between passes
                data = data * factors
            yield Chunk(np.asarray(t, dtype=float), data[:, :nu], data[:, nu:])

    meta = {
        "format": fmt,
        "file": label,
        "columns": list(plan.labels),
        "time_column": plan.time_label,
        **plan.meta,
        "import_channels": [info for _, _, info in resolved],
    }
    return Source(label, chans[:nu], chans[nu:], ts, plan.n, reader, cfg.chunk_size, meta)


def _reader(fmt: str):
    if fmt == "csv":
        from sysdiag.acquire.formats.common import open_csv

        return open_csv
    if fmt == "lvm":
        from sysdiag.acquire.formats.lvm import open_lvm

        return open_lvm
    if fmt == "hdf5":
        from sysdiag.acquire.formats.hdf5 import open_hdf5

        return open_hdf5
    if fmt == "mat":
        from sysdiag.acquire.formats.hdf5 import open_mat

        return open_mat
    if fmt == "npy":
        from sysdiag.acquire.formats.npy import open_npy

        return open_npy
    if fmt == "uff":
        from sysdiag.acquire.formats.uff import open_uff

        return open_uff
    from sysdiag.acquire.formats.tdms import open_tdms

    return open_tdms


def _check_scale_keys(cfg: ImportConfig, sels: list, labels: list[str]) -> None:
    known = {str(k) for k in [*sels, *labels]}
    for key in cfg.scale:
        if key not in known:
            from sysdiag.acquire.formats.common import did_you_mean, listing

            raise ConfigError(
                f"--scale {key} (acquire.import.scale): '{key}' is not an imported channel "
                f"(inputs and outputs: {listing(labels)}{did_you_mean(key, labels)})"
            )


def _first(mapping: dict, keys: tuple[str, ...]):
    return next((mapping[k] for k in keys if k in mapping), None)


def _file_quantity(text) -> str | None:
    q = str(text or "").strip().lower().replace(" ", "_").replace("-", "_")
    return q if q in QUANTITIES and q != "other" else None


def _channel(sel, label: str, role: str, cfg: ImportConfig, plan, channels):
    """The channel of one selected column, its scale factor and its provenance.

    Unit precedence: the system block's channel, then ``cfg.units`` (command line or config),
    then the file's attributes, then the name's unit suffix. A scale then converts it to SI.
    """
    system = _first(channels or {}, (str(sel), label))
    given_unit = _first(cfg.units, (label, str(sel)))
    given_quantity = _first(cfg.quantities, (label, str(sel)))
    from_name = unit_from_name(label)
    if system is not None:
        name, unit, quantity, origin = system.name, system.unit, system.quantity, "system"
    else:
        file_unit = normalize_unit(plan.units.get(label, ""))
        name, unit, origin = label, "", None
        if given_unit:
            unit, origin = given_unit, "given"
        elif file_unit:
            unit, origin = file_unit, "file"
        elif from_name is not None:
            unit, origin = from_name[1], "name"
        if from_name is not None and from_name[1] == unit:
            name = from_name[0]
        else:
            suffix = column_name("", unit)
            if unit and name.endswith(suffix) and len(name) > len(suffix):
                name = name[: -len(suffix)]
        quantity = (
            given_quantity
            or (_file_quantity(plan.quantities.get(label)) if origin in ("file", None) else None)
            or QUANTITY_OF_UNIT.get(unit)
            or (from_name[2] if from_name is not None and origin == "name" else None)
            or "other"
        )
    info: dict = {"column": label, "name": name, "unit_from": origin}
    factor = 1.0
    spec_key = next((k for k in (label, str(sel)) if k in cfg.scale), None)
    if spec_key is not None:
        spec = parse_scale(cfg.scale[spec_key])
        unit, quantity, factor, info["scale"] = _scaled(
            spec, spec_key, unit, quantity, origin, given_unit, given_quantity
        )
    info |= {"unit": unit, "quantity": quantity}
    return Channel(name, unit, quantity, role), factor, info


def _scaled(spec: ScaleSpec, key: str, unit: str, quantity: str, origin, given_unit, given_q):
    """(unit, quantity, factor, record) of a channel after its scale; ConfigError if it clashes."""

    def clash(reason: str) -> ConfigError:
        return ConfigError(f"--scale {key}:{spec.text} (acquire.import.scale): {reason}")

    if spec.kind == "unit" and origin == "given" and normalize_unit(unit) != spec.unit:
        raise clash(f"the channel's unit is given as '{unit}', the scale says '{spec.unit}'")
    try:
        result = apply_scale(spec, "" if origin == "system" else unit)
    except ValueError as exc:
        raise clash(str(exc)) from None
    if result.quantity is None:
        return unit, quantity, result.factor, result.record
    if origin == "system":
        if unit and unit != result.unit:
            raise clash(f"it gives {result.unit} but the system channel is in '{unit}'")
        if quantity not in ("other", result.quantity):
            raise clash(f"it gives {result.quantity} but the system channel is a {quantity}")
    elif given_q and given_q not in (result.quantity, QUANTITY_OF_UNIT.get(unit)):
        raise clash(f"it gives {result.quantity} but the quantity is given as {given_q}")
    return result.unit, result.quantity, result.factor, result.record
