"""Shared fixtures."""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = ROOT.parent / "shared" / "data"
CONFIGS = ROOT / "configs"

# The detectors' disk cache of simulated nulls goes to a folder of this test run (shared by its
# xdist workers and the CLI subprocesses they start), not to the user's ~/.cache.
os.environ.setdefault(
    "SYSDIAG_CACHE_DIR",
    os.path.join(
        tempfile.gettempdir(),
        f"sysdiag-test-cache-{os.environ.get('PYTEST_XDIST_TESTRUNUID', os.getpid())}",
    ),
)


@pytest.fixture
def configs_dir() -> Path:
    """The repository's configs/ folder."""
    return CONFIGS


OPEN_WAIT = 5.0  # s the device side waits for the port to be opened
FLUSH_GRACE = 0.05  # s after the open: pyserial flushes the input buffer when it opens a port


def wait_until_opened(slave: int) -> None:
    """Block until pyserial has configured the port (its speed changes from B9600)."""
    import termios

    deadline = time.monotonic() + OPEN_WAIT
    while time.monotonic() < deadline:
        if termios.tcgetattr(slave)[4] != termios.B9600:
            time.sleep(FLUSH_GRACE)
            return
        time.sleep(0.005)


@pytest.fixture
def pty_port():
    """(port path, writer) where writer(lines) sends lines from the device side in a thread,
    starting once the port has been opened (as a device that is already streaming would)."""
    if sys.platform == "win32":
        pytest.skip("needs a POSIX pseudo-terminal")
    import termios
    import tty

    master, slave = os.openpty()
    tty.setraw(slave)
    attrs = termios.tcgetattr(slave)
    attrs[4] = attrs[5] = termios.B9600
    termios.tcsetattr(slave, termios.TCSANOW, attrs)
    threads: list[threading.Thread] = []

    def writer(lines: list[str], pause: float = 0.0) -> None:
        def run():
            wait_until_opened(slave)
            for line in lines:
                os.write(master, line.encode())
                if pause:
                    time.sleep(pause)

        th = threading.Thread(target=run, daemon=True)
        th.start()
        threads.append(th)

    yield os.ttyname(slave), writer
    for th in threads:
        th.join(timeout=5)
    os.close(slave)
    os.close(master)
