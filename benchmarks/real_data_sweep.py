"""Real-data sweep (issue 14, Done-when 1): ``sysdiag identify train.h5`` against a manual sweep.

Not a test. On each shared DaISy recording (``/work/shared/data``): train on the first half, test
on the second. The manual sweep fits, on the training half with its means removed, ARX
(``na, nb`` 1-10, ``nk`` 0-3), OE, ARMAX and BJ (order ``n`` 1-5 for every polynomial,
``nk`` 0-3), MOESP and N4SID (order 1-8). ``auto`` is ``sysdiag identify train.h5 -o
model.json`` with no structure flag, run through the command line in-process. Every model is
scored by the free-run RMS on the test half: simulated from a zero initial state, the training
half's means applied (the sweep's models: subtracted from the input, added to the output; the
automatic model: its own stored offsets, which are the training means when it removed them).
Several outputs: the RMS over all outputs' samples.

Run: ``.venv/bin/python benchmarks/real_data_sweep.py [--quick] [--only NAME]``. Prints one
table per data set (best of each family) and the summary table of benchmarks/README.md.
``--quick`` narrows the sweep (fewer orders, ``nk`` 1 only) for a smoke run. The sweep's rows
of each data set are saved in ``CACHE``; ``--reuse-sweep`` reads them instead of refitting (to
rerun the automatic mode alone after a change to it), ``--no-auto`` runs the sweep alone.
"""

from __future__ import annotations

import argparse
import json
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from sysdiag.data import Channel, IOData

DATA = Path("/work/shared/data")
CACHE = Path("/tmp/real_data_sweep")
#: name -> (file, input columns, output columns, sample time, note)
SETS = {
    "dryer": ("daisy_dryer/dryer.dat", [0], [1], 0.08, ""),
    "robot_arm": ("daisy_robot_arm/robot_arm.dat", [0], [1], 1.0, ""),
    "exchanger": ("daisy_exchanger/exchanger.dat", [1], [2], 1.0, ""),
    "cd_player_arm": ("daisy_cd_player_arm/CD_player_arm.dat", [0, 1], [2, 3], 1.0, "2x2 MIMO"),
    "flutter": ("daisy_flutter/flutter.dat", [0], [1], 1.0, ""),
    "ballbeam": (
        "daisy_ballbeam/ballbeam.dat", [0], [1], 0.1,
        "unstable open loop: reported, not part of the target",
    ),
}  # fmt: skip
#: The target of issue 14: auto within this fraction of the sweep's best.
TARGET = 0.05
ARX_ORDERS = range(1, 11)
PEM_ORDERS = range(1, 6)
SS_ORDERS = range(1, 9)
DELAYS = range(0, 4)


def load(name: str) -> tuple[IOData, IOData]:
    """The two halves of a recording as IOData (channels u1.., y1..)."""
    path, ins, outs, ts, _ = SETS[name]
    a = np.loadtxt(DATA / path)
    n = a.shape[0] // 2
    u_ch = [Channel(f"u{k + 1}", role="input") for k in range(len(ins))]
    y_ch = [Channel(f"y{k + 1}", role="output") for k in range(len(outs))]

    def part(rows):
        return IOData(a[rows][:, ins], a[rows][:, outs], ts, u_ch, y_ch)

    return part(slice(0, n)), part(slice(n, 2 * n))


def free_run_rms(model, test: IOData, u0=None, y0=None) -> float:
    """RMS of ``y - y_sim`` on the test half from a zero state (means given or the model's)."""
    from sysdiag.model.simulate import simulate

    u = test.u if u0 is None else test.u - u0
    with np.errstate(all="ignore"):
        y_sim = simulate(model, u)
        if y0 is not None:
            y_sim = y_sim + y0
        e = test.y - y_sim
        rms = float(np.sqrt(np.mean(e**2)))
    return rms if math.isfinite(rms) else math.inf


def _fit(structure: str, data: IOData, **orders):
    from sysdiag.identify.config import IdentifyConfig
    from sysdiag.identify.registry import fit

    cfg = IdentifyConfig(
        structure=structure, bootstrap=0, allow_unconverged=True, max_iter=100, **orders
    )
    return fit(data, cfg)


def _specs(nu: int, quick: bool):
    delays = [1] if quick else list(DELAYS)
    arx = ARX_ORDERS if not quick else range(1, 11, 3)
    if quick:
        yield "arx", {"na": 2, "nb": 2, "nk": 1}  # the reference, in the full grid anyway
    for nk in delays:
        for na in arx:
            for nb in arx:
                yield "arx", {"na": na, "nb": nb, "nk": nk}
    for nk in delays:
        for n in PEM_ORDERS if not quick else (2, 4):
            nb = n + 1 if nk == 0 else n
            yield "oe", {"nb": nb, "nf": n, "nk": nk}
            yield "armax", {"na": n, "nb": nb, "nc": n, "nk": nk}
            yield "bj", {"nb": nb, "nc": n, "nd": n, "nf": n, "nk": nk}
    for n in SS_ORDERS if not quick else (2, 4, 6):
        yield "moesp", {"order": n}
        yield "n4sid", {"order": n}


def sweep(train: IOData, test: IOData, quick: bool) -> list[dict]:
    """Every model of the manual sweep, fitted on the mean-removed training half, scored."""
    u0, y0 = train.u.mean(axis=0), train.y.mean(axis=0)
    centred = IOData(train.u - u0, train.y - y0, train.ts, train.inputs, train.outputs)
    rows = []
    for fam, orders in _specs(train.u.shape[1], quick):
        t = time.perf_counter()
        try:
            with np.errstate(all="ignore"):
                model = _result_model(_fit(fam, centred, **orders))
            rms = free_run_rms(model, test, u0, y0)
            note = "" if model.info.get("converged", True) else "not converged"
        except Exception as exc:  # noqa: BLE001 - a failing candidate is a row, not a stop
            rms, note = math.inf, f"{type(exc).__name__}: {str(exc).splitlines()[0][:60]}"
        rows.append(
            {"family": fam, "orders": orders, "rms": rms, "note": note,
             "time_s": time.perf_counter() - t}
        )  # fmt: skip
    return rows


def _result_model(res):
    return res.model if hasattr(res, "model") else res


def auto(train: IOData, test: IOData) -> dict:
    """``sysdiag identify train.h5 -o model.json`` (no structure flags), scored on the test half."""
    from sysdiag.artifacts.dataset import write_dataset
    from sysdiag.artifacts.envelope import make_envelope
    from sysdiag.artifacts.model_io import read_model
    from sysdiag.cli.main import run

    with tempfile.TemporaryDirectory() as tmp:
        data, out = Path(tmp) / "train.h5", Path(tmp) / "model.json"
        write_dataset(data, train, make_envelope("dataset"))
        t = time.perf_counter()
        code = run(["identify", str(data), "-o", str(out), "-q"])
        elapsed = time.perf_counter() - t
        if code != 0:
            return {"rms": math.inf, "label": f"exit {code}", "time_s": elapsed, "offsets": None}
        model, _ = read_model(out)
        raw = json.loads(out.read_text())
    chosen = (model.info.get("auto") or {}).get("chosen", model.orders_label())
    return {
        "rms": free_run_rms(model, test),
        "label": chosen,
        "time_s": elapsed,
        "offsets": raw.get("offsets"),
    }


def _sweep_rows(name: str, train: IOData, test: IOData, quick: bool, reuse: bool):
    """The sweep's rows and seconds, from ``CACHE`` when `reuse` and cached, else fitted."""
    path = CACHE / f"{name}{'_quick' if quick else ''}.json"
    if reuse and path.exists():
        cached = json.loads(path.read_text())
        return cached["rows"], cached["sweep_s"]
    t0 = time.perf_counter()
    rows = sweep(train, test, quick)
    sweep_s = time.perf_counter() - t0
    CACHE.mkdir(exist_ok=True)
    path.write_text(json.dumps({"rows": rows, "sweep_s": sweep_s}))
    return rows, sweep_s


def _label(row: dict) -> str:
    o = row["orders"]
    return row["family"].upper() + "(" + ",".join(f"{k}={v}" for k, v in o.items()) + ")"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--only", action="append")
    parser.add_argument("--reuse-sweep", action="store_true")
    parser.add_argument("--no-auto", action="store_true")
    args = parser.parse_args()
    summary = []
    for name in args.only or SETS:
        train, test = load(name)
        rows, sweep_s = _sweep_rows(name, train, test, args.quick, args.reuse_sweep)
        if args.no_auto:
            continue
        a = auto(train, test)
        ok = [r for r in rows if math.isfinite(r["rms"])]
        best = min(ok, key=lambda r: r["rms"])
        ref = next(
            (
                r
                for r in rows
                if r["family"] == "arx" and r["orders"] == {"na": 2, "nb": 2, "nk": 1}
            ),
            None,
        )
        print(f"\n== {name} ({train.n_samples} + {test.n_samples} samples) {SETS[name][4]}")
        for fam in ("arx", "oe", "armax", "bj", "moesp", "n4sid"):
            fam_rows = [r for r in ok if r["family"] == fam]
            if fam_rows:
                b = min(fam_rows, key=lambda r: r["rms"])
                print(f"  best {fam:6s} {_label(b):40s} {b['rms']:.5g}")
        print(f"  ARX(2,2,1) {ref['rms'] if ref else float('nan'):.5g}")
        print(
            f"  auto: {a['label']}  {a['rms']:.5g}  ({a['time_s']:.1f} s)  offsets {a['offsets']}"
        )
        ratio = a["rms"] / best["rms"]
        summary.append(
            {"name": name, "best": _label(best), "best_rms": best["rms"],
             "arx221": ref["rms"] if ref else math.nan, "auto": a["label"], "auto_rms": a["rms"],
             "ratio": ratio, "auto_s": a["time_s"], "sweep_s": sweep_s, "n_models": len(rows),
             "note": SETS[name][4]}
        )  # fmt: skip
    print(
        "\n| data set | sweep best (models) | best RMS | ARX(2,2,1) | auto choice | auto RMS "
        "| auto / best | within 5 % | <= ARX(2,2,1) | auto time |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for s in summary:
        within = "yes" if s["ratio"] <= 1 + TARGET else "no"
        beats = "yes" if s["auto_rms"] <= s["arx221"] else "no"
        print(
            f"| {s['name']} | {s['best']} ({s['n_models']}) | {s['best_rms']:.4g} | "
            f"{s['arx221']:.4g} | {s['auto']} | {s['auto_rms']:.4g} | {s['ratio']:.3f} | "
            f"{within} | {beats} | {s['auto_s']:.1f} s |"
        )
    Path("/tmp/real_data_sweep.json").write_text(json.dumps(summary, indent=1, default=str))


if __name__ == "__main__":
    main()
