"""Stream ``t,u,y`` lines from a serial port (pyserial) into an in-memory :class:`Source`.

A microcontroller prints one comma-separated line per sample: its time stamp, then the inputs,
then the outputs. Reading stops after ``duration`` seconds of the sender's clock (relative to
the first time stamp) or after ``samples`` samples, whichever comes first. A partial or garbled
first line (normal when attaching to a running stream) is skipped and counted.
"""

from __future__ import annotations

import time
from typing import Literal

import lazy_loader
from pydantic import Field, model_validator

from sysdiag.acquire.importers import Source
from sysdiag.acquire.timebase import fit_sample_time
from sysdiag.config.base import StrictModel
from sysdiag.data import Channel
from sysdiag.errors import ConfigError, InputDataError

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

_MAX_LINE = 4096
_MAX_BAD_RUN = 100
_TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6}


class SerialConfig(StrictModel):
    """Serial port streaming (``acquire.serial``)."""

    port: str
    baudrate: int = Field(default=115200, gt=0)
    duration: float | None = Field(default=None, gt=0, allow_inf_nan=False)
    samples: int | None = Field(default=None, ge=2)
    timeout: float = Field(default=2.0, gt=0, allow_inf_nan=False)
    columns: int = Field(default=3, ge=2)
    n_inputs: int = Field(default=1, ge=0)
    skip_bad_lines: bool = True
    time_unit: Literal["s", "ms", "us"] = "s"

    @model_validator(mode="after")
    def _stop_and_columns(self) -> SerialConfig:
        if self.duration is None and self.samples is None:
            raise ValueError("give duration (s) or samples")
        if self.n_inputs > self.columns - 2:
            raise ValueError(
                f"n_inputs {self.n_inputs} leaves no output in {self.columns} columns (t first)"
            )
        return self


class _Reader:
    """Line assembly, parsing and the stop rules."""

    def __init__(self, cfg: SerialConfig):
        self.cfg = cfg
        self.scale = _TIME_UNITS[cfg.time_unit]
        self.rows: list[list[float]] = []
        self.received = 0
        self.skipped = 0
        self.bad_run = 0
        self.first_checked = False

    def err(self, message: str, hint: str | None = None) -> InputDataError:
        return InputDataError(f"{self.cfg.port}: {message}", hint)

    def bad(self, line: bytes, why: str) -> None:
        """Count a bad line, or raise when bad lines are not skipped (the first is always)."""
        if not self.cfg.skip_bad_lines and self.received > 1:
            raise self.err(f"line {self.received}: {line[:60]!r} {why}")
        self.skipped += 1
        self.bad_run += 1
        if self.bad_run >= _MAX_BAD_RUN:
            raise self.err(
                f"{self.bad_run} consecutive lines are not {self.cfg.columns} comma-separated "
                f"numbers (last: {line[:60]!r})",
                hint="check the baud rate and the columns setting",
            )

    def line(self, raw: bytes) -> bool:
        """Handle one line; True when the stop condition is met."""
        self.received += 1
        raw = raw.rstrip(b"\r")
        if not raw.strip():
            self.received -= 1
            return False
        try:
            cells = raw.decode("ascii").split(",")
            if len(cells) != self.cfg.columns:
                raise ValueError
            row = [float(c) for c in cells]
        except (UnicodeDecodeError, ValueError):
            self.bad(raw, f"is not {self.cfg.columns} comma-separated numbers")
            return False
        row[0] *= self.scale
        if not np.isfinite(row[0]):
            self.bad(raw, "has a non-finite time stamp")
            return False
        self.bad_run = 0
        return self._accept(row)

    def _accept(self, row: list[float]) -> bool:
        rows = self.rows
        if rows and row[0] <= rows[-1][0]:
            if len(rows) == 1:  # the first line was garbled into a larger time stamp
                rows.pop()
                self.skipped += 1
            else:
                word = "decrease" if row[0] < rows[-1][0] else "repeat"
                raise self.err(
                    f"time stamps {word} at sample {len(rows) + 1} ({row[0]:.10g} after "
                    f"{rows[-1][0]:.10g})",
                    hint="did the sender restart?",
                )
        rows.append(row)
        if len(rows) == 3 and not self.first_checked:
            self.first_checked = True
            d1, d2 = rows[1][0] - rows[0][0], rows[2][0] - rows[1][0]
            if abs(d1 - d2) > 0.5 * d2:  # a cut-off first line gave a wrong time stamp
                rows.pop(0)
                self.skipped += 1
        cfg = self.cfg
        if cfg.duration is not None and rows[-1][0] - rows[0][0] >= cfg.duration - 1e-12:
            rows.pop()
            return True
        return cfg.samples is not None and len(rows) >= cfg.samples


def _channels(items, role: str, n: int, prefix: str) -> list[Channel]:
    if items is None:
        return [Channel(f"{prefix}{i + 1}", role=role) for i in range(n)]
    if len(items) != n:
        raise ConfigError(f"serial: {len(items)} {role} channels named but the lines carry {n}")
    if n < 1 and role == "output":
        raise ConfigError("serial: the lines carry no output column")
    return [
        Channel(c, role=role) if isinstance(c, str) else Channel(c.name, c.unit, c.quantity, role)
        for c in items
    ]


def open_serial_source(
    cfg: SerialConfig,
    inputs: list[Channel | str] | None = None,
    outputs: list[Channel | str] | None = None,
) -> Source:
    """Read ``t,u...,y...`` lines from a serial port until the duration or sample count.

    Parameters
    ----------
    cfg : SerialConfig
        Port (a device path or a pyserial URL), baud rate, stop rule, timeout, columns.
    inputs, outputs : list of Channel or str, optional
        Channel descriptions (roles are set here); the number of inputs is ``len(inputs)``
        (default ``cfg.n_inputs``) and the outputs fill the remaining ``cfg.columns - 1``
        columns. Default names ``u1...``, ``y1...``.

    Returns
    -------
    Source
        In memory; ``ts`` is fitted to the received time stamps
        (:func:`sysdiag.acquire.timebase.fit_sample_time`), ``meta`` holds
        ``received_lines`` and ``skipped_lines``.

    Raises
    ------
    InputDataError
        The port cannot be opened, no line arrives within ``cfg.timeout`` s, lines are garbage,
        time stamps decrease; each names the port.
    """
    import serial

    n_in = cfg.n_inputs if inputs is None else len(inputs)
    n_out = cfg.columns - 1 - n_in
    ins = _channels(inputs, "input", n_in, "u")
    outs = _channels(outputs, "output", n_out, "y")
    try:
        port = serial.serial_for_url(
            cfg.port, baudrate=cfg.baudrate, timeout=min(0.05, cfg.timeout)
        )
    except (serial.SerialException, OSError, ValueError) as exc:
        raise InputDataError(
            f"{cfg.port}: cannot open the serial port ({' '.join(str(exc).split())})",
            hint="check the port name and that no other program holds it",
        ) from exc
    reader = _Reader(cfg)
    try:
        _pump(port, reader)
    finally:
        port.close()
    arr = np.array(reader.rows, dtype=float).reshape(-1, cfg.columns)
    if len(arr) < 2:
        raise reader.err(f"only {len(arr)} sample received; at least 2 are needed")
    t = arr[:, 0]
    ts = fit_sample_time(t)
    meta = {
        "format": "serial",
        "port": cfg.port,
        "received_lines": reader.received,
        "skipped_lines": reader.skipped,
        "columns": [c.column for c in [*ins, *outs]],
    }
    u, y = arr[:, 1 : 1 + n_in], arr[:, 1 + n_in :]
    return Source.from_arrays(t, u, y, ins, outs, path=cfg.port, ts=ts, meta=meta)


def _pump(port, reader: _Reader) -> None:
    import serial

    cfg = reader.cfg
    buf = bytearray()
    last = time.monotonic()
    while True:
        try:
            data = port.read(port.in_waiting or 1)
        except (serial.SerialException, OSError) as exc:
            raise reader.err(f"read failed ({' '.join(str(exc).split())})") from exc
        now = time.monotonic()
        if data:
            buf += data
            while (i := buf.find(b"\n")) >= 0:
                line = bytes(buf[:i])
                del buf[: i + 1]
                last = now
                if reader.line(line):
                    return
            if len(buf) > _MAX_LINE:
                reader.received += 1
                reader.bad(bytes(buf[:60]), f"is longer than {_MAX_LINE} bytes")
                buf.clear()
        if now - last > cfg.timeout:
            raise reader.err(
                f"no line received for {cfg.timeout:g} s (after {len(reader.rows)} samples)",
                hint="check the cable, the baud rate and that the device is sending",
            )
