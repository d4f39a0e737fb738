"""Start-up time of the ``sysdiag`` commands: wall time of a fresh process, and what it imports.

Each command runs as a child process (the console script next to this Python, or
``python -m sysdiag``) once untimed, then ``--runs`` times; the table shows the median and the
fastest wall time, then one ``python -X importtime`` run per command summed per top-level
package (self times of all its modules), largest first. The children keep compiled bytecode
(in a temporary ``PYTHONPYCACHEPREFIX``, whatever ``PYTHONDONTWRITEBYTECODE`` says), as an
installed sysdiag does: without it every run compiles sysdiag's sources again (~50 ms).
Run by hand on a quiet machine from the repository root:
``python benchmarks/startup.py [--runs 5] [--top 4]``. The targets (``sysdiag --help`` and
``sysdiag config check`` under 0.5 s) are rows of the table, not test asserts.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "nozzle.yaml"
TARGET_SECONDS = 0.5


def _commands(out_dir: Path) -> list[tuple[str, list[str], float | None]]:
    """(label, arguments after ``sysdiag``, target in s or None) for every measured command."""
    data = out_dir / "data.h5"
    return [
        ("sysdiag --help", ["--help"], TARGET_SECONDS),
        ("sysdiag config check nozzle.yaml", ["config", "check", str(CONFIG)], TARGET_SECONDS),
        ("sysdiag acquire --help", ["acquire", "--help"], None),
        ("sysdiag identify --help", ["identify", "--help"], None),
        (
            "sysdiag acquire nozzle, 1 s record",
            [
                "acquire",
                "-c",
                str(CONFIG),
                "-e",
                "estimation",
                "--set",
                "acquire.duration=1",
                "-o",
                str(data),
                "-q",
            ],
            None,
        ),  # fmt: skip
    ]


def _launcher() -> list[str]:
    """How a user starts sysdiag: the console script beside this interpreter if installed."""
    script = Path(sys.executable).with_name("sysdiag")
    if script.exists():
        return [str(script)]
    return [sys.executable, "-m", "sysdiag"]


def _child_env(cache: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env["PYTHONPYCACHEPREFIX"] = str(cache)
    return env


def _wall_times(cmd: list[str], runs: int, out_dir: Path, env: dict[str, str]) -> list[float]:
    times = []
    for k in range(runs + 1):  # the first run, untimed, writes the bytecode cache
        for leftover in out_dir.iterdir():  # every acquire run writes a new dataset
            leftover.unlink()
        start = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env)
        if k:
            times.append(time.perf_counter() - start)
        if proc.returncode != 0:
            raise SystemExit(f"{' '.join(cmd)} exited {proc.returncode}: {proc.stderr.strip()}")
    return times


def _import_times(args: list[str], out_dir: Path, env: dict[str, str]) -> dict[str, float]:
    """Seconds of import per top-level package (summed self times) in one ``-X importtime`` run."""
    for leftover in out_dir.iterdir():
        leftover.unlink()
    proc = subprocess.run(
        [sys.executable, "-X", "importtime", "-m", "sysdiag", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
    )
    per_package: dict[str, float] = defaultdict(float)
    for line in proc.stderr.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        self_us, _cumulative, name = line.split(":", 1)[1].split("|")
        package = name.strip().split(".")[0]
        per_package[package] += int(self_us) * 1e-6
    return dict(per_package)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="wall-time runs per command (median)")
    parser.add_argument("--top", type=int, default=4, help="packages listed per command")
    args = parser.parse_args()
    launcher = _launcher()
    load = os.getloadavg()[0]
    scratch = Path(tempfile.mkdtemp(prefix="sysdiag-startup-"))
    out_dir, cache = scratch / "out", scratch / "pycache"
    out_dir.mkdir()
    env = _child_env(cache)
    try:
        rows = []
        for label, cmd_args, target in _commands(out_dir):
            times = _wall_times([*launcher, *cmd_args], args.runs, out_dir, env)
            imports = _import_times(cmd_args, out_dir, env)
            top = sorted(imports.items(), key=lambda kv: -kv[1])[: args.top]
            rows.append((label, statistics.median(times), min(times), target, top))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print(
        f"launcher: {' '.join(launcher)}; median and fastest of {args.runs} runs after one "
        f"untimed; Python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average "
        f"{load:.2f} at the start"
    )
    print()
    print("| command | median wall [s] | fastest [s] | target | largest imports (self time, ms) |")
    print("| --- | --- | --- | --- | --- |")
    for label, median, fastest, target, top in rows:
        goal = ""
        if target is not None:
            goal = f"< {target:g} s " + ("ok" if median < target else "MISSED")
        listed = ", ".join(f"{name} {1e3 * t:.0f}" for name, t in top)
        print(f"| `{label}` | {median:.3f} | {fastest:.3f} | {goal} | {listed} |")


if __name__ == "__main__":
    main()
