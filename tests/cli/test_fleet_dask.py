"""Issue 16's acceptance run: 200 simulated nozzle units on Dask (slow).

* on the local cluster of 2 workers: every injected fault found with the right kind, the
  intervals that miss the truth and the false alarms of the healthy units each within their
  binomial bound at 1 % (for 95 % intervals and 20 faults: at most 4 misses; see
  :func:`sysdiag.fleet.design.score_fleet` for why not ">= 95 % of the units"), exit 1, the
  summary table printed;
* against a scheduler started here (``dask scheduler`` and two ``dask worker`` processes on
  127.0.0.1), one worker killed mid-run: the run completes with byte-identical artifacts.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from sysdiag.artifacts.fleet_io import read_fleet_table
from sysdiag.cli.main import run
from sysdiag.fleet.design import score_fleet
from sysdiag.pipeline.fleet import read_truth

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"
BIN = Path(sys.executable).parent
N_UNITS, N_FAULTS, SEED = 200, 20, 1
KILL_AFTER_UNITS = 20  # kill a worker once this many units are done (10 %)
START_TIMEOUT_S, RUN_TIMEOUT_S = 120, 1800


def _run(*args) -> SimpleNamespace:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = run([str(a) for a in args])
    return SimpleNamespace(code=code, out=out.getvalue(), err=err.getvalue())


@pytest.fixture(scope="module")
def fleet200(tmp_path_factory):
    root = tmp_path_factory.mktemp("fleet200")
    sim = _run("fleet", "simulate", "-c", CONFIG, "--units", N_UNITS, "--faults", N_FAULTS,
               "--seed", SEED, "-o", root / "sim", "--workers", 2)  # fmt: skip
    assert sim.code == 0, sim.err
    manifest = root / "sim" / "manifest.csv"
    local = _run("fleet", "diagnose", manifest, "-c", CONFIG, "-o", root / "local", "--workers", 2)
    return SimpleNamespace(root=root, manifest=manifest, local=local, out=root / "local",
                           truth=read_truth(root / "sim" / "truth.csv"))  # fmt: skip


def test_200_units_on_the_local_cluster(fleet200):
    assert fleet200.local.code == 1, fleet200.local.err
    assert "units ranked by the size of their change" in fleet200.local.out
    assert "false alarms expected by chance at 1 %" in fleet200.local.out
    rows, _ = read_fleet_table(fleet200.out / "fleet.h5")
    score = score_fleet(rows, fleet200.truth)
    assert score["faulty_records"] == N_FAULTS
    assert score["missed"] == [] and score["wrong"] == []
    assert score["interval_misses"] <= score["interval_miss_bound"], score
    assert score["false_alarms"] <= score["false_alarm_bound"], score
    assert score["errors"] == 0 and score["ok"]


def _wait_for(predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


def _done_units(out: Path) -> int:
    return len(list((out / "units").glob("*/diagnosis.json"))) if (out / "units").is_dir() else 0


def test_a_scheduler_with_two_workers_one_killed_mid_run(fleet200, tmp_path):
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "OPENBLAS_NUM_THREADS": "1",
        "MKL_NUM_THREADS": "1",
    }
    scheduler_file = tmp_path / "scheduler.json"
    logs = {name: open(tmp_path / f"{name}.log", "w") for name in ("scheduler", "w1", "w2")}
    procs = {}
    try:
        procs["scheduler"] = subprocess.Popen(
            [BIN / "dask", "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", scheduler_file],
            stdout=logs["scheduler"], stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
        _wait_for(scheduler_file.exists, START_TIMEOUT_S, "the scheduler")
        for name in ("w1", "w2"):
            procs[name] = subprocess.Popen(
                [BIN / "dask", "worker", "--scheduler-file", scheduler_file, "--nthreads", "1",
                 "--no-nanny", "--no-dashboard", "--name", name, "--host", "127.0.0.1"],
                stdout=logs[name], stderr=subprocess.STDOUT, env=env,
            )  # fmt: skip
        address = json.loads(scheduler_file.read_text())["address"]
        from dask.distributed import Client

        with Client(address, timeout=START_TIMEOUT_S) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        out = tmp_path / "out"
        fleet = subprocess.Popen(
            [BIN / "sysdiag", "fleet", "diagnose", fleet200.manifest, "-c", CONFIG, "-o", out,
             "--scheduler", address],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        )  # fmt: skip
        _wait_for(
            lambda: _done_units(out) >= KILL_AFTER_UNITS or fleet.poll() is not None,
            RUN_TIMEOUT_S,
            "the first units",
        )
        assert fleet.poll() is None, "the run ended before a worker could be killed"
        procs["w1"].send_signal(signal.SIGKILL)
        procs["w1"].wait(timeout=30)
        stdout, stderr = fleet.communicate(timeout=RUN_TIMEOUT_S)
        assert fleet.returncode == 1, stderr
        assert _done_units(out) == N_UNITS
        assert (out / "fleet.json").read_bytes() == (fleet200.out / "fleet.json").read_bytes()
        for unit in fleet200.truth:
            mine = out / "units" / unit / "diagnosis.json"
            assert (
                mine.read_bytes() == (fleet200.out / "units" / unit / "diagnosis.json").read_bytes()
            )
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.terminate()
                with contextlib.suppress(subprocess.TimeoutExpired):
                    proc.wait(timeout=30)
            if proc.poll() is None:
                proc.kill()
        for fh in logs.values():
            fh.close()
