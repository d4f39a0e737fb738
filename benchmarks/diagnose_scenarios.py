"""The diagnosis scenario suite at full size: false-alarm, detection, isolation, coverage, delay.

Not a test: it prints one table and is run by hand::

    $ python benchmarks/diagnose_scenarios.py [--runs 100] [--healthy-runs 200]
          [--online-runs 100] [--fixed-baseline] [--only nozzle,online,trms] [--seed 0]

Scenarios (see :mod:`sysdiag.testing.diagnosis_scenarios`): the nozzle at 30 dB with 20 s records
(healthy, stiffness -1 %, mass +1 %, damping +20 %, sensor gain -2 %, sensor bias 5 % of the
output RMS), the online case (stiffness -2 % at t = 10 s of 30 s, online detector on) and the
twin rotor (eq. 11) with 300-sample PRBS records (healthy, actuator gain -5 %) and healthy 30 s
3211 and doublet records (``--runs`` each; the baseline from a PRBS record). Each run has a
new input and noise realisation and, unless ``--fixed-baseline``, a new baseline identified on
its own healthy record. The targets column is the issue's "done when".

It also prints the precision that makes the targets reachable: the delta-method standard
deviations of one baseline's stiffness, mass and damping and the Cramer-Rao-type standard
deviation of the stiffness change (both estimates' covariances) against the 1 % change.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.param_change import physical
from sysdiag.testing.diagnosis_scenarios import (
    NOZZLE_SCENARIOS,
    TRMS_DESIGNED,
    baseline,
    run_online,
    run_scenario,
)

TARGETS = {
    "healthy": "FA <= 2 %",
    "fault": "det >= 99 %, iso >= 95 %, cov >= 90 %",
    "online": "alarm in (10, 11.5] s >= 95 %, none before >= 98 %",
    "trms healthy": "FA <= 2 %",
    "trms fault": "det >= 95 %",
}


def _pct(k: int, n: int) -> str:
    return f"{100.0 * k / max(n, 1):5.1f} % ({k}/{n})"


def _row(system, rates, target, seconds):
    det = _pct(rates.detected, rates.runs)
    healthy = rates.name.startswith("healthy")
    iso = "-" if healthy else _pct(rates.isolated, rates.runs)
    cov = "-" if healthy else _pct(rates.covered, rates.runs)
    alarms = ", ".join(f"{k} {v}" for k, v in sorted(rates.alarms.items())) or "-"
    print(f"| {system} | {rates.name} | {det} | {iso} | {cov} | {alarms} | {target} "
          f"| {seconds:.0f} |")  # fmt: skip


def _precision() -> None:
    b = baseline("nozzle", 0)
    p = physical(b, "acceleration")
    sd = np.sqrt(np.diag(p.log_cov))
    names = ("m", "k", "c", "fn_hz", "zeta")
    text = ", ".join(f"{n} {100 * s:.3f} %" for n, s in zip(names, sd, strict=True))
    print(f"\none 20 s nozzle baseline, delta-method relative std: {text}")
    print(f"stiffness change std (baseline + new): {100 * math.sqrt(2) * sd[1]:.3f} % "
          f"-> a -1 % change is {1 / (100 * math.sqrt(2) * sd[1]):.0f} std")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100)
    ap.add_argument("--healthy-runs", type=int, default=200)
    ap.add_argument("--online-runs", type=int, default=100)
    ap.add_argument("--fixed-baseline", action="store_true")
    ap.add_argument("--only", default="nozzle,online,trms")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    parts = set(args.only.split(","))
    cfg = DiagnoseConfig()
    print("| system | scenario | detected / false alarms | isolated | interval covers | "
          "alarms by detector | target | s |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    if "nozzle" in parts:
        for name in NOZZLE_SCENARIOS:
            runs = args.healthy_runs if name == "healthy" else args.runs
            t0 = time.perf_counter()
            r = run_scenario("nozzle", name, runs, cfg, args.seed, args.fixed_baseline)
            target = TARGETS["healthy" if name == "healthy" else "fault"]
            _row("nozzle", r, target, time.perf_counter() - t0)
    if "trms" in parts:
        for name, runs in (("healthy", args.healthy_runs), ("actuator gain -5 %", args.runs)):
            t0 = time.perf_counter()
            r = run_scenario("trms", name, runs, cfg, args.seed, args.fixed_baseline)
            target = TARGETS["trms healthy" if name == "healthy" else "trms fault"]
            _row("trms", r, target, time.perf_counter() - t0)
        for name in TRMS_DESIGNED:  # 3211 / doublet records, baseline from its own PRBS record
            t0 = time.perf_counter()
            r = run_scenario("trms", name, args.runs, cfg, args.seed, args.fixed_baseline)
            _row("trms", r, TARGETS["trms healthy"], time.perf_counter() - t0)
    if "online" in parts:
        t0 = time.perf_counter()
        o = run_online(args.online_runs, seed=args.seed)
        delays = [d for d in o.delays if d is not None and d >= 0]
        on = o.online_delays
        print(f"\nonline (stiffness -2 % at 10 s of 30 s, {o.runs} runs, "
              f"{time.perf_counter() - t0:.0f} s): alarm within 1.5 s {_pct(o.in_window, o.runs)}, "
              f"alarm before the change {_pct(o.early, o.runs)}; first-alarm delay median "
              f"{np.median(delays):.3f} s, max {max(delays):.3f} s; online detector delay "
              f"median {np.median(on):.3f} s, max {max(on):.3f} s; target "
              f"{TARGETS['online']}")  # fmt: skip
        sizes = [s[0] for s in o.sizes if s]
        if sizes:
            print(f"sized stiffness change after the change: mean {np.mean(sizes):.3f} %, "
                  f"std {np.std(sizes):.3f} % (true -2 %)")  # fmt: skip
    if "nozzle" in parts:
        _precision()


if __name__ == "__main__":
    main()
