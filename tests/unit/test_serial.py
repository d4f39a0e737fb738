"""Serial streaming against a pseudo-terminal pair (no hardware)."""

from __future__ import annotations

import sys
import time

import numpy as np
import pytest

from sysdiag.acquire.checks import ChecksConfig, check_and_repair
from sysdiag.acquire.serial_stream import SerialConfig, open_serial_source
from sysdiag.data import Channel
from sysdiag.errors import ConfigError, InputDataError

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="needs a POSIX pseudo-terminal")

TS = 0.01
TIMEOUT = 0.3  # s without a line before the stream gives up
EXACT = 1e-12


def lines_for(n: int, t0: float = 0.0) -> tuple[list[str], np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(2)
    t = t0 + TS * np.arange(n)
    u = np.round(np.sin(2 * np.pi * t), 6)
    y = np.round(rng.standard_normal(n), 6)
    text = [f"{a:.3f},{b:.6f},{c:.6f}\r\n" for a, b, c in zip(t, u, y, strict=True)]
    return text, t, u, y


def read_all(src):
    chunks = list(src.iter_chunks(37))
    return (
        np.concatenate([c.t for c in chunks]),
        np.concatenate([c.u for c in chunks]),
        np.concatenate([c.y for c in chunks]),
    )


def test_all_samples_arrive_exactly(pty_port):
    port, write = pty_port
    text, t, u, y = lines_for(500)
    write(text + text[:1])  # one more line than needed
    cfg = SerialConfig(port=port, samples=500, timeout=2.0)
    src = open_serial_source(cfg, [Channel("force", "N")], [Channel("accel", "m/s^2")])
    tt, uu, yy = read_all(src)
    np.testing.assert_allclose(tt, t, atol=EXACT)
    np.testing.assert_array_equal(uu[:, 0], u)
    np.testing.assert_array_equal(yy[:, 0], y)
    assert src.ts == pytest.approx(TS, rel=1e-6) and src.n_samples == 500
    assert src.inputs[0].role == "input" and src.outputs[0].name == "accel"
    assert src.meta["skipped_lines"] == 0
    checked, report = check_and_repair(src, ChecksConfig(), None)
    assert report.n_samples == 500 and checked.n_samples == 500


def test_garbled_first_line_is_skipped_and_duration_stops(pty_port):
    port, write = pty_port
    text, t, u, y = lines_for(300, t0=12.0)
    garbled = ["3.990,0.1", text[0][3:]]  # a cut-off line, then the end of a real one
    write(["99,0.5\r\n", *garbled, *text], pause=0.0)
    src = open_serial_source(SerialConfig(port=port, duration=2.0, timeout=2.0))
    tt, uu, yy = read_all(src)
    np.testing.assert_allclose(tt, t[:200], atol=EXACT)
    np.testing.assert_array_equal(uu[:, 0], u[:200])
    np.testing.assert_array_equal(yy[:, 0], y[:200])
    assert src.meta["skipped_lines"] >= 2
    _, report = check_and_repair(src, ChecksConfig(), None)
    assert any("malformed lines" in w for w in report.warnings)
    assert [c.name for c in src.inputs + src.outputs] == ["u1", "y1"]


@pytest.mark.parametrize("cut", ["2.000,0.5,0.7\r\n", "92.000,0.5,0.7\r\n"])
def test_first_line_cut_into_a_valid_looking_sample_is_dropped(pty_port, cut):
    port, write = pty_port
    text, t, u, y = lines_for(50, t0=12.0)
    write([cut, *text])
    src = open_serial_source(SerialConfig(port=port, samples=50, timeout=2.0))
    tt, uu, _ = read_all(src)
    np.testing.assert_allclose(tt, t, atol=EXACT)
    np.testing.assert_array_equal(uu[:, 0], u)
    assert src.meta["skipped_lines"] == 1


def test_timeout_names_the_port(pty_port):
    port, write = pty_port
    text, *_ = lines_for(5)
    write(text)
    start = time.monotonic()
    with pytest.raises(InputDataError) as info:
        open_serial_source(SerialConfig(port=port, samples=100, timeout=TIMEOUT))
    assert time.monotonic() - start < 10 * TIMEOUT + 1.0
    assert info.value.message.startswith(f"{port}: no line received for 0.3 s (after 5 samples)")


def test_decreasing_time_stamps_are_an_error(pty_port):
    port, write = pty_port
    text, *_ = lines_for(10)
    write(text[:6] + text[2:])
    with pytest.raises(InputDataError, match=r"time stamps decrease at sample 7"):
        open_serial_source(SerialConfig(port=port, samples=50, timeout=TIMEOUT))


def test_bad_lines_not_skipped_when_asked(pty_port):
    port, write = pty_port
    text, *_ = lines_for(10)
    write(text[:4] + ["hello world\n"] + text[4:])
    with pytest.raises(InputDataError, match=r"line 5: b'hello world' is not 3 comma-separated"):
        open_serial_source(SerialConfig(port=port, samples=9, skip_bad_lines=False))


def test_missing_port_and_config_errors(tmp_path):
    with pytest.raises(InputDataError, match=r"nonexistent: cannot open the serial port"):
        open_serial_source(SerialConfig(port=str(tmp_path / "nonexistent"), samples=10))
    with pytest.raises(ConfigError, match="1 output channels named but the lines carry 0"):
        open_serial_source(SerialConfig(port="loop://", samples=10), ["a", "b"], ["c"])
    with pytest.raises(ValueError, match="duration"):
        SerialConfig(port="loop://")
