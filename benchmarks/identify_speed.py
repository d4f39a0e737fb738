"""Speed, peak memory and accuracy of sysdiag's estimators against a numpy floor and peers.

Not a test: it prints one table and is run by hand (see ``benchmarks/README.md``)::

    $ python benchmarks/identify_speed.py [--sizes 1e4,1e5,1e6] [--peers] [--threads 1]
          [--cases arx,armax,oe,n4sid,rls,grid] [--quick]

Data: white Gaussian input (unit variance, seed 1) through fixed polynomial plants simulated with
``sysdiag.plants.simulate.simulate`` (noise seed 2); every tool of a case fits the same record.

* ``arx4``: 4th-order ARX, ``A`` with poles ``0.9 e^{+-0.3j}, 0.7 e^{+-1.2j}``,
  ``B = [0.5, 0.3, -0.2, 0.1]``, ``nk = 1``, equation noise ``e / A``, ``std(e) = 0.1``
  (ARX, N4SID, RLS and the order grid);
* ``oe4``: the same ``B / A`` as an output-error plant, white output noise 0.1 (RPEM);
* ``armax2``: ``A = [1, -1.5, 0.7]``, ``B = [1, 0.5]``, ``C = [1, -0.2, 0.3]``, ``std(e) = 0.2``;
* ``oe2``: ``B = [1, 0.5]``, ``F = [1, -1.5, 0.7]``, white output noise 0.2.

Each fitted structure contains its plant, so the accuracy is against the truth:
``theta`` = relative parameter error ``||theta - theta0|| / ||theta0||`` over all estimated
polynomial coefficients (truth zero-padded to the fitted orders); ``pole`` = largest distance of
an estimated pole to its matched true pole.

Each (case, N, tool) runs in a fresh subprocess with BLAS threads limited (threadpoolctl), after
a warm-up fit on the first 2,000 samples (imports, JIT, caches; not timed). Time: best of 3
when the first run takes under ``FAST_S``, else one run. Memory (:class:`PeakMemory`): the
kernel's RSS high-water mark of that subprocess (``VmHWM``, what ``getrusage`` reports as
``ru_maxrss``) is reset after the imports, data load and warm-up, and read after the timed
runs: ``+MB`` = that peak minus the RSS at the reset (what the fit itself adds), ``RSS MB`` = the
peak (the whole process: interpreter, libraries, data, fit). A peer whose fit passes
``PEER_LIMIT_S`` is stopped ("skipped (>60 s)"), as are its larger sizes (also when the last
size extrapolates linearly past twice the limit).
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import itertools
import json
import os
import platform
import resource
import signal
import subprocess
import sys
import tempfile
import time
import traceback
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

import peers  # noqa: E402

FAST_S = 2.0  # first run under this: best of 3
PEER_LIMIT_S = 60.0
SYSDIAG_LIMIT_S = 900.0
WARMUP_SAMPLES = 2_000
ADDRESS_SPACE_LIMIT = 16 * 2**30  # a child that asks for more fails with MemoryError
SEED_U, SEED_NOISE = 1, 2
BLOCK_ROWS = 10  # N4SID horizon for every tool (sysdiag's default)


# --------------------------------------------------------------------------- plants and cases


def _poly_from_poles(poles) -> list[float]:
    return [float(c) for c in np.real(np.poly(poles))]


A4 = _poly_from_poles(
    [0.9 * np.exp(s * 0.3j) for s in (1, -1)] + [0.7 * np.exp(s * 1.2j) for s in (1, -1)]
)
B4 = [0.5, 0.3, -0.2, 0.1]
A2, B2, C2 = [1.0, -1.5, 0.7], [1.0, 0.5], [1.0, -0.2, 0.3]

DATASETS = {
    "arx4": ({"A": A4, "B": B4, "nk": 1}, {"std": 0.1, "use_model": True}),
    "oe4": ({"B": B4, "F": A4, "nk": 1}, {"std": 0.1}),
    "armax2": ({"A": A2, "B": B2, "C": C2, "nk": 1}, {"std": 0.2, "use_model": True}),
    "oe2": ({"B": B2, "F": A2, "nk": 1}, {"std": 0.2}),
}

# case -> label, kind (the peers' runner key), dataset, orders, tools
CASES: dict[str, dict] = {
    "arx441": dict(label="ARX(4,4,1)", kind="arx", data="arx4", orders=dict(na=4, nb=4, nk=1)),
    "arx10": dict(label="ARX(10,10,1)", kind="arx", data="arx4", orders=dict(na=10, nb=10, nk=1)),
    "armax": dict(
        label="ARMAX(2,2,2,1)", kind="armax", data="armax2", orders=dict(na=2, nb=2, nc=2, nk=1)
    ),
    "oe": dict(label="OE(2,2,1)", kind="oe", data="oe2", orders=dict(nb=2, nf=2, nk=1)),
    "n4sid": dict(
        label="N4SID n=4", kind="n4sid", data="arx4", orders=dict(order=4, block_rows=BLOCK_ROWS)
    ),
    "rls": dict(label="RLS ARX(4,4,1)", kind="rls", data="arx4", orders=dict(na=4, nb=4, nk=1)),
    "rpem": dict(label="RPEM OE(4,4,1)", kind="rpem", data="oe4", orders=dict(nb=4, nf=4, nk=1)),
    "grid": dict(
        label="grid na,nb 1..10",
        kind="grid",
        data="arx4",
        orders=dict(na_range=(1, 10), nb_range=(1, 10), nk=1),
    ),
}
CASE_GROUPS = {
    "arx": ["arx441", "arx10"],
    "armax": ["armax"],
    "oe": ["oe"],
    "n4sid": ["n4sid"],
    "rls": ["rls", "rpem"],
    "grid": ["grid"],
}
# tools per kind: always first, then with --peers
BASE_TOOLS = {
    "arx": ["sysdiag", "numpy"],
    "armax": ["sysdiag"],
    "oe": ["sysdiag"],
    "n4sid": ["sysdiag"],
    "rls": ["sysdiag", "sysdiag-nojit"],
    "rpem": ["sysdiag", "sysdiag-nojit"],
    "grid": ["sysdiag", "numpy"],
}
PEER_TOOLS = {
    "arx": ["sippy", "sysidentpy", "statsmodels"],
    "armax": ["sippy"],
    "oe": ["sippy"],
    "n4sid": ["nfoursid", "sippy"],
}
GRID_MAX_N = 100_000  # the grid is benchmarked up to this size


def truth(case: dict) -> dict:
    """True parameters of the case's plant in the estimate's layout (or its poles)."""
    plant = DATASETS[case["data"]][0]
    if case["kind"] == "n4sid":
        return {"poles": np.roots(plant["A"])}
    out = {"b": np.asarray(plant["B"], float)}
    for key in ("A", "C", "F"):
        if key in plant:
            out[key.lower()] = np.asarray(plant[key][1:], float)
    return out


def accuracy(case: dict, est: dict) -> tuple[str, float]:
    """("theta" relative parameter error | "pole" matched pole error, value)."""
    true = truth(case)
    if "poles" in true:
        p_est = np.asarray(est["poles"], complex)
        p_true = np.asarray(true["poles"], complex)
        if p_est.size != p_true.size:
            return "pole", float("nan")
        err = min(
            np.max(np.abs(p_est[list(perm)] - p_true))
            for perm in itertools.permutations(range(p_true.size))
        )
        return "pole", float(err)
    num, den = [], []
    for key in ("a", "b", "c", "f"):
        if key not in est and key not in true:
            continue
        e = np.asarray(est.get(key, []), float)
        t = np.asarray(true.get(key, []), float)
        size = max(e.size, t.size)
        e, t = np.pad(e, (0, size - e.size)), np.pad(t, (0, size - t.size))
        num.append(e - t)
        den.append(t)
    return "theta", float(np.linalg.norm(np.concatenate(num)) / np.linalg.norm(np.concatenate(den)))


# --------------------------------------------------------------------------- sysdiag runners


def _poly_of(model) -> dict:
    blk = model.poly[0]
    return {
        "a": blk.A[1:],
        "b": blk.B[0],
        "c": blk.C[1:],
        "f": blk.F[0][1:],
        "orders": [len(blk.A) - 1, len(blk.B[0])],
    }


def sysdiag_runner(kind: str, orders: dict, jit: bool | None = None):
    """A function ``(u, y) -> estimate`` calling the sysdiag estimator of ``kind`` directly."""
    from sysdiag.data import IOData
    from sysdiag.identify.config import GridConfig, IdentifyConfig

    def data(u, y):
        return IOData(u=u[:, None], y=y[:, None], ts=1.0)

    if kind == "arx":
        from sysdiag.identify.arx import fit_arx

        cfg = IdentifyConfig(structure="arx", **orders)
        return lambda d: _poly_of(fit_arx(d, cfg)), data
    if kind in ("armax", "oe"):
        from sysdiag.identify.pem.estimator import fit_pem

        cfg = IdentifyConfig(structure=kind, **orders)
        return lambda d: _poly_of(fit_pem(d, cfg)), data
    if kind == "n4sid":
        from sysdiag.identify.subspace.estimators import fit_subspace

        cfg = IdentifyConfig(structure="n4sid", **orders)

        def run_ss(d):
            return {"poles": np.linalg.eigvals(fit_subspace(d, cfg).ss.A)}

        return run_ss, data
    if kind in ("rls", "rpem"):
        from sysdiag.identify.recursive.estimators import fit_recursive

        cfg = IdentifyConfig(structure="rls", rls_method=kind, **orders)
        return lambda d: _poly_of(fit_recursive(d, cfg, jit=jit)[0]), data
    if kind == "grid":
        from sysdiag.identify.order import select_order

        grid = GridConfig(
            na=orders["na_range"], nb=orders["nb_range"], nk=(orders["nk"],) * 2, criterion="aic"
        )
        cfg = IdentifyConfig(structure="arx", grid=grid)
        return lambda d: _poly_of(select_order(d, cfg)[0]), data
    raise ValueError(kind)


def make_runner(case: dict, tool: str):
    """``(fit, prepare)``: ``prepare(u, y)`` builds the tool's input (not timed), ``fit`` fits."""
    kind, orders = case["kind"], case["orders"]
    if tool == "sysdiag":
        return sysdiag_runner(kind, orders)
    if tool == "sysdiag-nojit":
        return sysdiag_runner(kind, orders, jit=False)
    fn = peers.RUNNERS[(kind, tool)]
    return (lambda d: fn(d[0], d[1], **orders)), (lambda u, y: (u, y))


# --------------------------------------------------------------------------- worker


class _Timeout(Exception):
    pass


def _on_alarm(signum, frame):
    raise _Timeout


def _status_kb(field: str) -> float | None:
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return float(line.split()[1])
    except OSError:
        pass
    return None


class PeakMemory:
    """Peak resident memory of this process over a stretch of code, in MB.

    Linux: ``/proc/self/clear_refs`` <- 5 resets the kernel's RSS high-water mark (``VmHWM``,
    the quantity ``getrusage`` reports as ``ru_maxrss``) to the current RSS at :meth:`start`;
    :meth:`stop` reads it back. ``ru_maxrss`` itself cannot be used as-is: Linux carries the
    parent's high-water mark into a child over fork + exec (a 180 MB parent made every child
    report at least 180 MB). Elsewhere: ``ru_maxrss`` minus its value at :meth:`start`.
    """

    def start(self) -> None:
        try:
            with open("/proc/self/clear_refs", "w") as f:
                f.write("5")
            self.method = "VmHWM"
            self.base = _status_kb("VmRSS") / 1024.0
        except (OSError, TypeError):
            self.method = "ru_maxrss"
            self.base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    def stop(self) -> tuple[float, float]:
        """(peak minus the RSS at start, peak) in MB."""
        if self.method == "VmHWM":
            peak = _status_kb("VmHWM") / 1024.0
        else:
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        return max(peak - self.base, 0.0), peak


def worker(spec: dict) -> dict:
    """Run one (case, N, tool) in this (fresh) process and return its measurements."""
    from threadpoolctl import threadpool_limits

    resource.setrlimit(resource.RLIMIT_AS, (ADDRESS_SPACE_LIMIT, ADDRESS_SPACE_LIMIT))
    threadpool_limits(limits=spec["threads"])
    case = CASES[spec["case"]]
    with np.load(spec["data"]) as f:
        u, y = f["u"].copy(), f["y"].copy()
    out: dict = {"status": "ok"}
    try:
        fit, prepare = make_runner(case, spec["tool"])
        warm = prepare(u[:WARMUP_SAMPLES].copy(), y[:WARMUP_SAMPLES].copy())
        try:
            fit(warm)
        except Exception:  # noqa: BLE001 - a warm-up failure shows again in the timed run
            pass
        del warm
        arg = prepare(u, y)
        mem = PeakMemory()
        mem.start()
        signal.signal(signal.SIGALRM, _on_alarm)
        signal.alarm(int(spec["limit"]))
        times, est = [], None
        for _ in range(spec["repeats"]):
            t0 = time.perf_counter()
            est = fit(arg)
            times.append(time.perf_counter() - t0)
            if times[0] >= FAST_S:
                break
        signal.alarm(0)
        add_mb, peak = mem.stop()
        metric, value = accuracy(case, est)
        out.update(
            time=min(times),
            first=times[0],
            runs=len(times),
            add_mb=add_mb,
            rss_mb=peak,
            base_mb=mem.base,
            mem_method=mem.method,
            metric=metric,
            acc=value,
            orders=list(est.get("orders", [])) if case["kind"] == "grid" else None,
        )
    except _Timeout:
        out = {"status": "timeout"}
    except MemoryError:
        out = {"status": "failed: MemoryError"}
    except Exception as exc:  # noqa: BLE001 - reported in the table
        out = {"status": f"failed: {type(exc).__name__}: {exc}"[:200]}
        out["traceback"] = traceback.format_exc()[-2000:]
    return out


# --------------------------------------------------------------------------- parent


def _fmt_n(n: int) -> str:
    e = int(round(np.log10(n)))
    return f"1e{e}" if 10**e == n else f"{n:,}"


def _fmt_s(t: float) -> str:
    return f"{t:.4f}" if t < 10 else f"{t:.1f}"


def parse_sizes(text: str) -> list[int]:
    return [int(float(s)) for s in text.split(",") if s.strip()]


def settings_lines(threads: int, use_peers: bool) -> list[str]:
    import scipy
    import scipy.linalg  # noqa: F401 - loads scipy's BLAS, so threadpool_info lists it
    from threadpoolctl import threadpool_info, threadpool_limits

    lines = [
        f"python {platform.python_version()} ({sys.executable})",
        f"numpy {np.__version__}, scipy {scipy.__version__}, "
        f"CPUs: {os.cpu_count()} logical"
        + (f", {_physical_cpus()} physical" if _physical_cpus() else "")
        + f", {platform.machine()} {platform.processor() or ''}".rstrip(),
    ]
    with threadpool_limits(limits=threads):
        for pool in threadpool_info():
            where = Path(pool.get("filepath", "")).parent.name
            lines.append(
                f"threadpool: {pool.get('internal_api')} {pool.get('version')} in {where} "
                f"({pool.get('user_api')}, {pool.get('threading_layer', '-')} threading): "
                f"num_threads={pool.get('num_threads')} (--threads {threads})"
            )
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    lines.append(f"load average at start (1, 5, 15 min): {load} (other processes skew timings)")
    numba = importlib.util.find_spec("numba") is not None
    lines.append(
        "numba: "
        + (f"{importlib.metadata.version('numba')} (sysdiag recursive kernels compiled)" if numba
           else "not installed (sysdiag recursive kernels run as plain Python)")
    )  # fmt: skip
    versions = []
    for name, module in peers.PEER_MODULES.items():
        if importlib.util.find_spec(module) is None:
            versions.append(f"{name} not installed")
        else:
            dist = {"sippy": "sippy_unipi"}.get(name, name)
            versions.append(f"{name} {importlib.metadata.version(dist)}")
    lines.append("peers: " + (", ".join(versions) if use_peers else "not run (add --peers)"))
    lines.append(
        f"time: best of 3 if the first run < {FAST_S:g} s, else 1 run (1st s: the first run, "
        "with the process's first touch of the memory the fit needs); peers stopped after "
        f"{PEER_LIMIT_S:g} s",
    )
    lines.append(
        "memory: fresh subprocess per row; its RSS high-water mark (VmHWM = getrusage ru_maxrss) "
        "reset after imports, data load and a 2,000-sample warm-up fit (/proc/self/clear_refs), "
        "read after the fit: +MB = peak - RSS at reset, RSS MB = peak of the whole process"
    )
    return lines


def _physical_cpus() -> int | None:
    try:
        import psutil

        return psutil.cpu_count(logical=False)
    except Exception:  # noqa: BLE001 - optional
        return None


def make_data(folder: Path, name: str, n: int) -> Path:
    from sysdiag.plants.simulate import simulate

    path = folder / f"{name}_{n}.npz"
    if not path.exists():
        plant, noise = DATASETS[name]
        u = np.random.default_rng(SEED_U).standard_normal(n)
        sim = simulate({"type": "polynomial", "ts": 1.0, **plant}, u, 1.0, noise, seed=SEED_NOISE)
        np.savez(path, u=sim.u_applied[:, 0], y=sim.y[:, 0])
    return path


def run_child(spec: dict, threads: int) -> dict:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = str(threads)
    env.setdefault("NUMBA_CACHE_DIR", str(Path(tempfile.gettempdir()) / "sysdiag-bench-numba"))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(spec)]
    try:
        proc = subprocess.run(
            cmd, capture_output=True, text=True, env=env, timeout=spec["limit"] + 180
        )
    except subprocess.TimeoutExpired:
        return {"status": "timeout"}
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith("@@RESULT "):
            return json.loads(line[len("@@RESULT ") :])
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
    return {"status": f"failed: exit {proc.returncode}: {tail[0][:150]}"}


def target_text(key: str, n: int, row: dict, rows: dict) -> str:
    """The target of a sysdiag row and whether it is met ('' when none applies)."""
    if row.get("status") != "ok":
        return ""
    t = row["time"]

    def verdict(ok: bool) -> str:
        return "ok" if ok else "MISSED"

    kind = CASES[key]["kind"]
    if kind == "arx":
        floor = rows.get((key, n, "numpy"), {})
        if floor.get("status") != "ok":
            return ""
        r = t / floor["time"]
        return f"<= 2x numpy: {r:.2f}x {verdict(r <= 2.0)}"
    if kind in ("armax", "oe") and n in (100_000, 1_000_000):
        limit = 0.3 if n == 100_000 else 3.0
        return f"< {limit:g} s {verdict(t < limit)}"
    if kind == "n4sid" and n == 1_000_000:
        return f"< 300 MB (+MB) {verdict(row['add_mb'] < 300)}"
    if kind in ("rls", "rpem"):
        rate = n / t
        if kind == "rls" and n == 1_000_000:
            return f"{rate:.2e}/s >= 1e6/s {verdict(rate >= 1e6)}"
        return f"{rate:.2e} samples/s"
    if kind == "grid" and n == 100_000:
        return f"< 1 s {verdict(t < 1.0)}"
    return ""


def print_table(results: list[tuple], rows: dict) -> list[str]:
    header = ["case", "N", "tool", "time s", "runs", "1st s", "+MB", "RSS MB", "accuracy",
              "x sysdiag", "target (sysdiag)"]  # fmt: skip
    table, verdicts = [], []
    for key, n, tool, res in results:
        status = res.get("status", "?")
        label, n_txt = CASES[key]["label"], _fmt_n(n)
        if status != "ok":
            table.append([label, n_txt, tool, status])
            continue
        acc = f"{res['metric']} {res['acc']:.1e}"
        if res.get("orders"):
            acc = f"({res['orders'][0]},{res['orders'][1]}) " + acc
        ref = rows.get((key, n, "sysdiag"), {})
        ratio = f"{res['time'] / ref['time']:.2f}x" if ref.get("status") == "ok" else ""
        tgt = target_text(key, n, res, rows) if tool == "sysdiag" else ""
        if tgt and ("ok" in tgt.split() or "MISSED" in tgt.split()):
            verdicts.append(f"{CASES[key]['label']} N={n_txt}: {tgt}")
        times = [_fmt_s(res["time"]), str(res["runs"]), _fmt_s(res["first"])]
        mem = [f"{res['add_mb']:.0f}", f"{res['rss_mb']:.0f}"]
        table.append([label, n_txt, tool, *times, *mem, acc, ratio, tgt])
    full = [r for r in table if len(r) == len(header)]
    widths = [max(len(r[i]) for r in [header, *full]) for i in range(len(header))]
    right = {3, 4, 5, 6, 7, 9}

    def fmt(r):
        if len(r) < len(header):  # a status row: the text runs on from the time column
            return "  ".join([*(c.ljust(widths[i]) for i, c in enumerate(r[:3])), r[3]])
        return "  ".join(
            c.rjust(widths[i]) if i in right else c.ljust(widths[i]) for i, c in enumerate(r)
        ).rstrip()

    print(fmt(header))
    print("  ".join("-" * w for w in widths))
    prev = None
    for r in table:
        if prev is not None and r[0] != prev:
            print()
        prev = r[0]
        print(fmt(r))
    return verdicts


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default=None, help="comma-separated N (default 1e4,1e5,1e6)")
    parser.add_argument(
        "--cases", default=",".join(CASE_GROUPS), help="of " + ",".join(CASE_GROUPS)
    )
    parser.add_argument("--peers", action="store_true", help="also run the peer toolboxes")
    parser.add_argument("--threads", type=int, default=1, help="BLAS threads (threadpoolctl)")
    parser.add_argument(
        "--quick", action="store_true", help="N = 1e4 only (unless --sizes), one run each"
    )
    parser.add_argument(
        "--profile",
        metavar="CASE:N",
        help="instead of the table, cProfile sysdiag on one case (e.g. rls:1e6, keys: "
        + ",".join(CASES)
        + ")",
    )
    parser.add_argument("--worker", help=argparse.SUPPRESS)
    parser.add_argument("--json", type=Path, help="also write the raw results to this file")
    args = parser.parse_args()
    if args.worker:
        res = worker(json.loads(args.worker))
        print("@@RESULT " + json.dumps(res))
        return 0

    if args.profile:
        return profile(args.profile, args.threads)
    sizes = parse_sizes(args.sizes or ("1e4" if args.quick else "1e4,1e5,1e6"))
    groups = [c.strip() for c in args.cases.split(",") if c.strip()]
    unknown = [g for g in groups if g not in CASE_GROUPS]
    if unknown:
        parser.error(f"unknown case(s) {unknown}; choose from {list(CASE_GROUPS)}")
    keys = [k for g in groups for k in CASE_GROUPS[g]]
    numba = importlib.util.find_spec("numba") is not None

    print("sysdiag identify benchmark: " + time.strftime("%Y-%m-%d %H:%M:%S"))
    for line in settings_lines(args.threads, args.peers):
        print("  " + line)
    print(flush=True)

    folder = Path(tempfile.mkdtemp(prefix="sysdiag-bench-id-"))
    results, rows, t_start = [], {}, time.perf_counter()
    for key in keys:
        case = CASES[key]
        tools = list(BASE_TOOLS[case["kind"]])
        if not numba:
            tools = [t for t in tools if t != "sysdiag-nojit"]
        if args.peers:
            tools += PEER_TOOLS.get(case["kind"], [])
        last: dict[str, tuple[int, dict]] = {}
        for n in sizes:
            if case["kind"] == "grid" and n > GRID_MAX_N:
                continue
            data = make_data(folder, case["data"], n)
            for tool in tools:
                module = peers.PEER_MODULES.get(tool)
                is_peer = module is not None
                if is_peer and importlib.util.find_spec(module) is None:
                    res = {"status": "not installed"}
                elif tool in last and _skip(last[tool], n, is_peer):
                    res = {"status": _skip(last[tool], n, is_peer)}
                else:
                    spec = {
                        "case": key,
                        "tool": tool,
                        "data": str(data),
                        "threads": args.threads,
                        "repeats": 1 if args.quick else 3,
                        "limit": PEER_LIMIT_S if is_peer else SYSDIAG_LIMIT_S,
                    }
                    res = run_child(spec, args.threads)
                    if res.get("status") == "timeout" and is_peer:
                        res["status"] = f"skipped (>{PEER_LIMIT_S:g} s)"
                last[tool] = (n, res)
                rows[(key, n, tool)] = res
                results.append((key, n, tool, res))
                shown = f"{res['time']:.3f} s" if res.get("status") == "ok" else res["status"]
                print(f"  .. {case['label']:<18} N={_fmt_n(n):<5} {tool:<13} {shown}",
                      file=sys.stderr, flush=True)  # fmt: skip

    verdicts = print_table(results, rows)
    if any(r.get("mem_method") == "ru_maxrss" for *_, r in results):
        print(
            "note: /proc/self/clear_refs unavailable: memory is ru_maxrss minus its value before"
            " the fit, which includes the parent's high-water mark inherited over fork + exec"
        )
    print()
    print("targets (sysdiag):")
    for v in verdicts or ["none applicable to this selection"]:
        print("  " + v)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    print(f"\ntotal wall time {time.perf_counter() - t_start:.0f} s; load average at end {load}")
    if args.json:
        args.json.write_text(json.dumps([[k, n, t, r] for k, n, t, r in results], indent=1))
    for key, n, tool, res in results:
        if "traceback" in res:
            print(
                f"\n{CASES[key]['label']} N={_fmt_n(n)} {tool}:\n{res['traceback']}",
                file=sys.stderr,
            )
    return 0


def profile(what: str, threads: int, top: int = 30) -> int:
    """cProfile one sysdiag fit (after a warm-up) and print the most expensive calls."""
    import cProfile
    import pstats

    from threadpoolctl import threadpool_limits

    key, _, n_txt = what.partition(":")
    if key not in CASES:
        raise SystemExit(f"unknown case {key!r}; choose from {list(CASES)}")
    n = parse_sizes(n_txt or "1e6")[0]
    threadpool_limits(limits=threads)
    case = CASES[key]
    data = make_data(Path(tempfile.mkdtemp(prefix="sysdiag-bench-prof-")), case["data"], n)
    with np.load(data) as f:
        u, y = f["u"].copy(), f["y"].copy()
    fit, prepare = make_runner(case, "sysdiag")
    fit(prepare(u[:WARMUP_SAMPLES].copy(), y[:WARMUP_SAMPLES].copy()))
    arg = prepare(u, y)
    t0 = time.perf_counter()
    fit(arg)
    print(f"{case['label']} N={_fmt_n(n)}: {time.perf_counter() - t0:.4f} s without the profiler")
    prof = cProfile.Profile()
    prof.enable()
    fit(arg)
    prof.disable()
    stats = pstats.Stats(prof)
    stats.sort_stats("cumulative").print_stats(top)
    stats.sort_stats("tottime").print_stats(top)
    return 0


def _skip(prev: tuple[int, dict], n: int, is_peer: bool) -> str | None:
    """Why a size is not run given the tool's result at the previous size (None: run it).

    sysdiag rows always run (unless the previous size ran out of time); a peer is not run past
    a time-out or a failure, nor when its last time scaled linearly to ``n`` exceeds twice the
    limit.
    """
    n_prev, res = prev
    status = res.get("status", "")
    if not is_peer:
        return "skipped (timed out at smaller N)" if status == "timeout" else None
    if status.startswith("skipped") or status == "timeout":
        return f"skipped (>{PEER_LIMIT_S:g} s)"
    if status.startswith("failed"):
        return "skipped (failed at smaller N)"
    if status == "ok" and res["time"] * n / n_prev > 2 * PEER_LIMIT_S:
        return f"skipped (>{PEER_LIMIT_S:g} s, ~{res['time'] * n / n_prev:.0f} s est.)"
    return None


if __name__ == "__main__":
    sys.exit(main())
