"""``sysdiag acquire --serial`` against a pseudo-terminal: a microcontroller's 't,u,y' lines."""

from __future__ import annotations

import numpy as np
import pytest

from sysdiag.artifacts.dataset import read_dataset

TS = 0.005
N = 300
EXACT = 1e-12


def test_serial_stream_to_dataset(sysdiag, pty_port, tmp_path):
    port, write = pty_port
    t = TS * np.arange(N + 5)
    u = np.round(np.sign(np.sin(2 * np.pi * 3 * t)), 6)
    y = np.round(np.cos(2 * np.pi * 3 * t), 6)
    write(["7,0.1\r\n"] + [f"{a:.4f},{b:.6f},{c:.6f}\r\n" for a, b, c in zip(t, u, y, strict=True)])
    out = tmp_path / "live.h5"
    r = sysdiag("acquire", "--serial", port, "--samples", N, "-o", out, "-q")
    assert r.code == 0, r.err
    data = read_dataset(out)
    assert data.n_samples == N
    assert data.ts == pytest.approx(TS, rel=1e-9)
    np.testing.assert_allclose(data.y[:, 0], y[:N], atol=EXACT)
    np.testing.assert_allclose(data.u[:, 0], u[:N], atol=EXACT)


def test_serial_silent_port_is_exit_2(sysdiag, pty_port, tmp_path):
    port, _ = pty_port
    r = sysdiag(
        "acquire",
        "--serial",
        port,
        "--samples",
        10,
        "--set",
        "acquire.serial.timeout=0.3",
        "-o",
        tmp_path / "live.h5",
    )
    assert r.code == 2 and len(r.err_lines) == 1 and port in r.err
    assert list(tmp_path.iterdir()) == []
