"""Wall time of plant simulation (``sysdiag.plants.simulate``) against scipy's ``dlsim``.

Prints one row per record length: sysdiag's chunked state-space engine on the nozzle's
spring-mass-damper (ZOH at 1 kHz) beside ``scipy.signal.dlsim`` on the same discrete system.
Run by hand on a quiet machine: ``python benchmarks/simulate_speed.py [--sizes 1e5,1e6]``.
The former test bound (1e6 samples in under 5 s) is the target of the 1e6 row.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.signal import cont2discrete, dlsim

from sysdiag.plants.simulate import simulate

M, K, C, TS = 2.0, 6000.0, 5.0, 1e-3
TARGET_SECONDS_1E6 = 5.0


def _best_of(fn, runs: int) -> float:
    best = np.inf
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1e5,1e6", help="record lengths, comma-separated")
    parser.add_argument("--runs", type=int, default=3, help="best of this many runs")
    args = parser.parse_args()
    a = np.array([[0.0, 1.0], [-K / M, -C / M]])
    b = np.array([[0.0], [1.0 / M]])
    c, d = np.array([[1.0, 0.0]]), np.zeros((1, 1))
    ad, bd, cd, dd, _ = cont2discrete((a, b, c, d), TS, method="zoh")
    print(f"{'samples':>12} {'sysdiag s':>10} {'dlsim s':>10} {'ratio':>7}")
    for n in (int(float(s)) for s in args.sizes.split(",")):
        u = np.random.default_rng(9).standard_normal((n, 1))
        plant = {"type": "sdof", "m": M, "k": K, "c": C, "output": "displacement"}
        t_ours = _best_of(lambda: simulate(plant, u, TS), args.runs)  # noqa: B023
        t_ref = _best_of(lambda: dlsim((ad, bd, cd, dd, TS), u), args.runs)  # noqa: B023
        print(f"{n:>12,} {t_ours:>10.3f} {t_ref:>10.3f} {t_ours / t_ref:>7.2f}")
    print(f"target: 1e6 samples in under {TARGET_SECONDS_1E6:g} s")


if __name__ == "__main__":
    main()
