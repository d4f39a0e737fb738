"""Time-domain input/output data: the one data type every estimator takes."""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field

import lazy_loader

from sysdiag.errors import InputDataError

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

#: Relative tolerance within which two sample times are the same rate. One part per million
#: drifts by one sample in a million; time stamps rounded to ten significant digits (what a
#: spreadsheet export keeps) stay well inside it once the sample time is fitted to all of them.
TS_RTOL = 1e-6

QUANTITIES = (
    "force",
    "voltage",
    "current",
    "torque",
    "displacement",
    "velocity",
    "acceleration",
    "angle",
    "angular_velocity",
    "temperature",
    "pressure",
    "other",
)


@dataclass(frozen=True)
class Channel:
    """One recorded signal.

    Parameters
    ----------
    name : str
        Column name without unit, e.g. ``"force"``.
    unit : str
        Physical unit, e.g. ``"N"`` or ``"m/s^2"``.
    quantity : str
        What the channel measures (one of ``QUANTITIES``).
    role : {"input", "output"}
        Whether the channel excites the system or responds to it.
    """

    name: str
    unit: str = ""
    quantity: str = "other"
    role: str = "output"

    @property
    def column(self) -> str:
        """CSV column name carrying the unit, e.g. ``force_N`` or ``accel_m_s2``."""
        return column_name(self.name, self.unit)

    def to_dict(self) -> dict:
        """Plain-dict form for artifact headers."""
        return {"name": self.name, "unit": self.unit, "quantity": self.quantity, "role": self.role}


def column_name(name: str, unit: str) -> str:
    """Join a channel name and unit into a CSV-safe column name.

    ``("accel", "m/s^2")`` gives ``"accel_m_s2"``; an empty unit gives the name alone.
    """
    if not unit:
        return name
    safe = unit.replace("/", "_").replace("^", "").replace("*", "").replace(" ", "")
    safe = safe.replace("(", "").replace(")", "").replace("%", "pct")
    return f"{name}_{safe}"


@dataclass
class IOData:
    """Uniformly sampled input/output record, always MIMO-shaped.

    Parameters
    ----------
    u : ndarray, shape (n_samples, n_inputs)
        Input samples.
    y : ndarray, shape (n_samples, n_outputs)
        Output samples.
    ts : float
        Sample time in seconds.
    inputs, outputs : list of Channel
        Channel descriptions, one per column of ``u`` and ``y``.
    t0 : float
        Time of the first sample in seconds.
    meta : dict
        Free-form provenance (source file, signal summary, seed ...).
    """

    u: np.ndarray
    y: np.ndarray
    ts: float
    inputs: list[Channel] = field(default_factory=list)
    outputs: list[Channel] = field(default_factory=list)
    t0: float = 0.0
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        self.u = _as_2d(self.u, "u")
        self.y = _as_2d(self.y, "y")
        if self.u.shape[0] != self.y.shape[0]:
            raise InputDataError(
                f"input has {self.u.shape[0]} samples but output has {self.y.shape[0]}"
            )
        if not (self.ts > 0 and np.isfinite(self.ts)):
            raise InputDataError(f"sample time must be positive and finite, got {self.ts}")
        if not self.inputs:
            self.inputs = [Channel(f"u{i + 1}", role="input") for i in range(self.u.shape[1])]
        if not self.outputs:
            self.outputs = [Channel(f"y{i + 1}", role="output") for i in range(self.y.shape[1])]
        if len(self.inputs) != self.u.shape[1] or len(self.outputs) != self.y.shape[1]:
            raise InputDataError("channel descriptions do not match the number of data columns")

    @property
    def n_samples(self) -> int:
        """Number of samples."""
        return self.u.shape[0]

    @property
    def time(self) -> np.ndarray:
        """Time stamps in seconds, ``t0 + k * ts``."""
        return self.t0 + self.ts * np.arange(self.n_samples)

    @property
    def channels(self) -> list[Channel]:
        """Inputs then outputs."""
        return [*self.inputs, *self.outputs]

    def select(self, start: int = 0, stop: int | None = None) -> IOData:
        """Samples ``start:stop`` as a new record (views, not copies)."""
        stop = self.n_samples if stop is None else stop
        return IOData(
            self.u[start:stop],
            self.y[start:stop],
            self.ts,
            list(self.inputs),
            list(self.outputs),
            self.t0 + start * self.ts,
            dict(self.meta),
        )


def _as_2d(a, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=float)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise InputDataError(f"{name} must be 1-D or 2-D (n_samples, n_channels), got {arr.ndim}-D")
    return arr


def same_ts(a: float, b: float, rtol: float = TS_RTOL) -> bool:
    """Whether sample times ``a`` and ``b`` agree within the relative tolerance ``rtol``."""
    return abs(a - b) <= rtol * max(abs(a), abs(b))


def format_ts_pair(a: float, b: float) -> tuple[str, str]:
    """Two sample times with the fewest significant digits (at least 6) that tell them apart."""
    for digits in range(6, 18):
        sa, sb = f"{a:.{digits}g}", f"{b:.{digits}g}"
        if sa != sb:
            return sa, sb
    return repr(float(a)), repr(float(b))


def check_like(
    data: IOData, n_inputs: int, n_outputs: int, ts: float, label: str, other: str
) -> None:
    """Refuse a record whose channel counts or sample time differ from a reference.

    Parameters
    ----------
    data : IOData
        The record to check.
    n_inputs, n_outputs : int
        The reference's channel counts.
    ts : float
        The reference's sample time in s.
    label : str
        What the record is called in the message (a file name, ``"record 2"``).
    other : str
        What the reference is called (``"the model's"``, ``"record 1's"``).

    Raises
    ------
    InputDataError
        One line naming ``label``: the counts, or both sample times with enough digits to
        show how they differ (tolerance :data:`TS_RTOL`).
    """
    if data.u.shape[1] != n_inputs or data.y.shape[1] != n_outputs:
        raise InputDataError(
            f"{label}: has {data.u.shape[1]} input(s) and {data.y.shape[1]} output(s), "
            f"{other} {n_inputs} and {n_outputs}"
        )
    if not same_ts(data.ts, ts):
        mine, theirs = format_ts_pair(data.ts, ts)
        raise InputDataError(f"{label}: sample time {mine} s differs from {other} {theirs} s")


def check_channels(
    have: tuple[Sequence[Channel], Sequence[Channel]],
    want: tuple[Sequence[Channel], Sequence[Channel]],
    label: str,
    other: str,
) -> None:
    """Refuse channels that differ from a reference's in number, name or unit.

    Every command compares a record with a model (or a model with a baseline) this one way:
    the same count of inputs and outputs, and channel by channel the same name and unit (the
    quantity follows from them and is not compared).

    Parameters
    ----------
    have, want : (inputs, outputs)
        The record's channels and the reference's.
    label : str
        What the record is called in the message (a file name).
    other : str
        What the reference is called (``"the model's"``, ``"the baseline's"``).

    Raises
    ------
    InputDataError
        One line naming ``label``, the role and both channels.
    """
    if [len(c) for c in have] != [len(c) for c in want]:
        raise InputDataError(
            f"{label}: has {len(have[0])} input(s) and {len(have[1])} output(s), "
            f"{other} {len(want[0])} and {len(want[1])}"
        )
    for role, mine, theirs in zip(("input", "output"), have, want, strict=True):
        for h, w in zip(mine, theirs, strict=True):
            if (h.name, h.unit) != (w.name, w.unit):
                raise InputDataError(
                    f"{label}: {role} channel '{h.name}' ({h.unit or 'no unit'}) differs from "
                    f"{other} '{w.name}' ({w.unit or 'no unit'})",
                    hint="give records made on the same channels, or rename them on import",
                )


def check_records(records: Sequence[IOData], labels: Sequence[str] | None = None) -> None:
    """Refuse records whose channel counts or sample times differ from the first one's.

    Records are named by ``labels`` or, by default, ``record 1``, ``record 2``, ... (1-based).

    Raises
    ------
    InputDataError
        No record, or the first record that differs (see :func:`check_like`).
    """
    if not records:
        raise InputDataError("no record given")
    names = list(labels) if labels is not None else [f"record {k + 1}" for k in range(len(records))]
    first = records[0]
    for rec, name in zip(records[1:], names[1:], strict=True):
        check_like(rec, first.u.shape[1], first.y.shape[1], first.ts, name, f"{names[0]}'s")


def data_digest(data: IOData) -> str:
    """sha256 of a record's input and output arrays (what a model records of its data)."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(data.u).tobytes())
    h.update(np.ascontiguousarray(data.y).tobytes())
    return h.hexdigest()
