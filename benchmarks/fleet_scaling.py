"""Fleet diagnosis throughput: units per second against the number of Dask workers.

Not a test: it prints one markdown table and is run by hand (see ``benchmarks/README.md``)::

    $ python benchmarks/fleet_scaling.py [--units 200] [--faults 20] [--workers 0,1,2] [--repeat 3]

A fleet of ``--units`` simulated nozzle units (``configs/nozzle.yaml``, 20 s records at 500 Hz,
``sysdiag fleet simulate --seed 1``) is made once in a temporary folder; then for each worker
count ``fleet diagnose`` runs from scratch (fresh output folder: every unit identified and
diagnosed) and is timed end to end, local cluster start-up and each worker's warm-up (imports,
JIT, the detectors' Monte Carlo nulls) included. ``0`` is the run in this process without Dask
(its warm-up is paid once, before the timing, as a reference of the per-unit cost).
``ratio`` is the wall time over the one-worker time.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from sysdiag.pipeline.fleet import run_fleet_diagnose, run_fleet_simulate

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "nozzle.yaml"


def _time_diagnose(manifest: Path, out: Path, workers: int) -> float:
    shutil.rmtree(out, ignore_errors=True)
    start = time.perf_counter()
    result = run_fleet_diagnose(manifest, out, config_path=CONFIG, workers=workers)
    wall = time.perf_counter() - start
    assert result["run"]["diagnosed"] == result["run"]["units"], result["run"]
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--units", type=int, default=200)
    parser.add_argument("--faults", type=int, default=20)
    parser.add_argument("--workers", default="0,1,2", help="comma list; 0 = in this process")
    parser.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="runs per worker count, interleaved; the median is shown",
    )
    args = parser.parse_args()
    counts = [int(w) for w in args.workers.split(",")]
    with tempfile.TemporaryDirectory(prefix="fleet-bench-") as tmp:
        tmp = Path(tmp)
        start = time.perf_counter()
        run_fleet_simulate(
            CONFIG,
            tmp / "sim",
            n_units=args.units,
            n_faults=args.faults,
            seed=1,
            workers=max(counts) or 0,
        )
        simulate_s = time.perf_counter() - start
        manifest = tmp / "sim" / "manifest.csv"
        if 0 in counts:  # warm this process up once: the in-process row is the per-unit cost
            _time_diagnose(manifest, tmp / "warm", 0)
        runs: dict[int, list[float]] = {w: [] for w in counts}
        for r in range(max(1, args.repeat)):
            for w in counts:  # interleaved, so that a change of the machine's load hits all
                runs[w].append(_time_diagnose(manifest, tmp / f"out{w}-{r}", w))
        walls = {w: statistics.median(v) for w, v in runs.items()}
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"fleet of {args.units} units ({args.faults} faulty); simulated in {simulate_s:.1f} s; "
        f"{os.cpu_count()} CPU(s), {platform.python_version()}, load average {load:.1f}"
    )
    print()
    print("| workers | wall (s), median | units/s | ratio to 1 worker | every run (s) |")
    print("|---|---|---|---|---|")
    one = walls.get(1)
    for w, wall in walls.items():
        name = "0 (this process, warm)" if w == 0 else str(w)
        ratio = f"{wall / one:.2f}" if one else "-"
        every = ", ".join(f"{x:.1f}" for x in runs[w])
        print(f"| {name} | {wall:.1f} | {args.units / wall:.2f} | {ratio} | {every} |")


if __name__ == "__main__":
    main()
