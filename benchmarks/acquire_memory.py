"""Peak memory of ``sysdiag acquire`` importing a long HDF5 recording (not a test).

Writes a raw HDF5 recording of N samples (default 10 million: time, force, accel as separate
datasets, written in slices), runs ``sysdiag acquire --from`` on it in a child process, and prints
a table of the child's peak resident memory and wall time. Target: peak under 300 MB.

    $ python benchmarks/acquire_memory.py [--samples 10000000] [--keep DIR]
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

TARGET_MB = 300.0


def write_recording(path: Path, n: int, ts: float, block: int = 1_000_000) -> None:
    """A raw (non-sysdiag) HDF5 recording written a block at a time."""
    rng = np.random.default_rng(0)
    with h5py.File(path, "w") as f:
        opts = dict(chunks=(65536,), compression="gzip", compression_opts=1)
        t = f.create_dataset("time", (n,), dtype="f8", **opts)
        u = f.create_dataset("force", (n,), dtype="f8", **opts)
        y = f.create_dataset("accel", (n,), dtype="f8", **opts)
        for start in range(0, n, block):
            stop = min(n, start + block)
            k = np.arange(start, stop)
            t[start:stop] = k * ts
            u[start:stop] = rng.standard_normal(stop - start)
            y[start:stop] = np.sin(2 * np.pi * 5 * k * ts) + 0.1 * rng.standard_normal(stop - start)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10_000_000)
    parser.add_argument("--keep", type=Path, help="folder to keep the files in")
    args = parser.parse_args()
    folder = args.keep or Path(tempfile.mkdtemp(prefix="sysdiag-bench-"))
    folder.mkdir(parents=True, exist_ok=True)
    raw, out = folder / "raw.h5", folder / "dataset.h5"
    ts = 1e-4
    t0 = time.perf_counter()
    write_recording(raw, args.samples, ts)
    t_write = time.perf_counter() - t0
    cmd = [
        sys.executable,
        "-m",
        "sysdiag",
        "acquire",
        "--from",
        str(raw),
        "--time",
        "time",
        "--input",
        "force",
        "--output",
        "accel",
        "-o",
        str(out),
        "-q",
    ]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    if proc.returncode != 0:
        print(proc.stderr, file=sys.stderr)
        return proc.returncode
    data_mb = args.samples * 3 * 8 / 1e6
    rows = [
        ("samples", f"{args.samples:,}"),
        ("raw data in memory if loaded whole (MB)", f"{data_mb:.0f}"),
        ("write raw recording (s)", f"{t_write:.1f}"),
        ("acquire wall time (s)", f"{wall:.1f}"),
        ("acquire peak RSS (MB)", f"{peak_mb:.0f}"),
        ("target peak RSS (MB)", f"< {TARGET_MB:.0f}"),
        ("verdict", "ok" if peak_mb < TARGET_MB else "OVER TARGET"),
    ]
    width = max(len(r[0]) for r in rows)
    print(f"{'quantity':<{width}}  value")
    print(f"{'-' * width}  -----")
    for name, value in rows:
        print(f"{name:<{width}}  {value}")
    return 0 if peak_mb < TARGET_MB else 1


if __name__ == "__main__":
    sys.exit(main())
