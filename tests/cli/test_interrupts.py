"""SIGINT and SIGTERM stop a command cleanly: exit 130 / 143, one line on stderr, no file left.

Each case starts a real ``sysdiag`` process on a record long enough to be mid-work when the signal
arrives (moments drawn from a fixed seed), then checks the folder holds only the inputs.
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"
#: A simulated record this long takes several seconds to write on this class of machine.
LONG_SECONDS = 2000
#: Signals are sent this long after the start (s): after the imports, before the end.
MOMENT_RANGE = (1.0, 2.5)
#: How long a stopped process may take to exit after the signal (s).
EXIT_WITHIN = 10.0
EXIT_CODES = {signal.SIGINT: 130, signal.SIGTERM: 143}


def _command(*args) -> list[str]:
    return [sys.executable, "-m", "sysdiag", *map(str, args)]


def _stop_at(cmd: list[str], cwd: Path, sig: int, moment: float) -> subprocess.CompletedProcess:
    proc = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(moment)
    if proc.poll() is not None:
        out, err = proc.communicate()
        pytest.fail(f"finished before the signal at {moment:.2f} s: {err[-300:]}")
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=EXIT_WITHIN)
    return subprocess.CompletedProcess(cmd, proc.returncode, out, err)


def _acquire_cmd(out: str) -> list[str]:
    return _command(
        "acquire", "-c", CONFIG, "-e", "estimation", "--set", f"acquire.duration={LONG_SECONDS}",
        "-o", out, "-q",
    )  # fmt: skip


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_acquire_stopped_mid_write_leaves_nothing(tmp_path, sig):
    moments = np.random.default_rng(int(sig)).uniform(*MOMENT_RANGE, size=1)
    for moment in moments:
        r = _stop_at(_acquire_cmd("long.h5"), tmp_path, sig, float(moment))
        assert r.returncode == EXIT_CODES[sig], r.stderr
        lines = [line for line in r.stderr.splitlines() if line.strip()]
        assert len(lines) == 1 and "interrupted by" in lines[0], r.stderr
        assert sorted(os.listdir(tmp_path)) == [], f"left behind at {moment:.2f} s"


@pytest.fixture(scope="module")
def long_record(tmp_path_factory):
    data = tmp_path_factory.mktemp("long") / "data.h5"
    subprocess.run(_acquire_cmd(str(data)), check=True, capture_output=True)
    return data


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_identify_stopped_leaves_only_its_input(tmp_path, long_record, sig):
    data = tmp_path / "data.h5"
    os.link(long_record, data)
    cmd = _command(
        "identify", data, "--structure", "oe", "--nb", "2", "--nf", "2", "--nk", "1",
        "-o", "model.json", "--export", "model.mat", "-q",
    )  # fmt: skip
    moment = float(np.random.default_rng(10 + int(sig)).uniform(*MOMENT_RANGE))
    r = _stop_at(cmd, tmp_path, sig, moment)
    assert r.returncode == EXIT_CODES[sig], r.stderr
    assert sorted(os.listdir(tmp_path)) == ["data.h5"]


#: The large case: 5 million samples (ts 2 ms), signals at 10 moments over the write.
LARGE_SECONDS = 10_000
LARGE_MOMENTS = 10


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_large_acquire_stopped_at_ten_moments(tmp_path, sig):
    cmd = _command(
        "acquire", "-c", CONFIG, "-e", "estimation", "--set", f"acquire.duration={LARGE_SECONDS}",
        "-o", "large.h5", "-q",
    )  # fmt: skip
    for moment in np.random.default_rng(100 + int(sig)).uniform(1.0, 12.0, size=LARGE_MOMENTS):
        r = _stop_at(cmd, tmp_path, sig, float(moment))
        assert r.returncode == EXIT_CODES[sig], r.stderr
        assert os.listdir(tmp_path) == [], f"left behind at {moment:.2f} s"


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_long_identify_stopped_at_ten_moments(tmp_path, long_record, sig):
    data = tmp_path / "data.h5"
    os.link(long_record, data)
    cmd = _command(
        "identify", data, "--structure", "oe", "--nb", "2", "--nf", "2", "--nk", "1",
        "-o", "model.json", "--export", "model.mat", "-q",
    )  # fmt: skip
    for moment in np.random.default_rng(200 + int(sig)).uniform(*MOMENT_RANGE, size=LARGE_MOMENTS):
        r = _stop_at(cmd, tmp_path, sig, float(moment))
        assert r.returncode == EXIT_CODES[sig], r.stderr
        assert sorted(os.listdir(tmp_path)) == ["data.h5"], f"left behind at {moment:.2f} s"


def test_a_failure_after_a_swallowed_signal_is_reported_as_the_interrupt(tmp_path, monkeypatch):
    """A stop signal whose exception a library swallowed (an HDF5 callback, an import it cut
    short) lets the run go on half-done until something fails: exit 130 and the interrupt
    line, not an internal error (the CI saw "module 'numpy' has no attribute 'column_stack'"
    after a SIGINT that landed in numpy's import)."""
    import sysdiag.pipeline.identify as pipeline_identify
    from sysdiag.artifacts.atomic import clear_interrupt, note_interrupt
    from sysdiag.cli.main import run

    def half_done(*args, **kwargs):
        note_interrupt(signal.SIGINT)  # what the handler records before its exception is lost
        raise AttributeError("module 'numpy' has no attribute 'column_stack'")

    monkeypatch.setattr(pipeline_identify, "run_identify", half_done)
    data = tmp_path / "data.csv"
    data.write_text("time,u,y\n0,1,2\n0.1,2,3\n0.2,3,4\n", encoding="utf-8")
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            code = run(["identify", str(data), "-o", str(tmp_path / "model.json")])
    finally:
        clear_interrupt()  # the recorded signal must not reach the tests that follow
    assert code == EXIT_CODES[signal.SIGINT], err.getvalue()
    assert err.getvalue().strip() == (
        "error: interrupted by SIGINT; unfinished outputs were discarded"
    )
    assert sorted(os.listdir(tmp_path)) == ["data.csv"]
