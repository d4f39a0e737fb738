"""Peak memory and wall time of every command on long HDF5 records (issue 15; not a test).

For each record length N (default 1e6, 1e7, 1e8 samples; ``--quick`` skips 1e8) the script
writes a SISO dataset artifact exactly as ``sysdiag acquire`` writes it (through
:class:`sysdiag.artifacts.dataset.DatasetWriter`, in slices of 1e6 samples so the writer stays
small), then runs each command as a whole ``sysdiag`` process and, beside it, a plain
numpy/scipy script doing the same work in one pass over the same file:

=========  ==========================================  ==========================================
row        sysdiag command                             plain script
=========  ==========================================  ==========================================
acquire    ``acquire --from rec.npy`` (a (2, N) array   memory-mapped .npy read in blocks, checked
           of u and y, ``--ts``)                       finite, written with h5py in the same
                                                       layout (time, u, y; chunked, gzip 1)
arx        ``identify --structure arx`` (10, 10, 1)    h5py blocks, the lagged regressor with an
                                                       intercept, its Gram accumulated, solved
oe         ``identify --structure oe`` (2, 2, 1)       ARX(2,2,1) start (one pass), an IV pass
                                                       on its simulation, ``OE_ITERATIONS``
                                                       Gauss-Newton passes (predictor and
                                                       gradients by ``lfilter``, carried state)
n4sid      ``identify --structure n4sid --order 4``    PO-MOESP: the block-Hankel Gram
                                                       (``2 * HORIZON`` rows of u and y) in one
                                                       pass, its Cholesky factor, the SVD, A and C
bode       ``bode MODEL --data rec.h5 --nperseg``      ``scipy.signal.csd`` and ``welch`` (u and
           ``NPERSEG``                                 y) on blocks aligned to the segments,
                                                       averaged; H1 and coherence from the sums
validate   ``validate MODEL rec.h5``                   ``lfilter`` simulation from the model's
                                                       offsets, RMS and fit, residual auto- and
                                                       cross-correlation to lag ``MAX_LAG``
diagnose   ``diagnose --baseline MODEL rec.h5``        ``lfilter`` residuals, their mean and
                                                       variance, a two-sided CUSUM by cumulative
                                                       sums (fixed threshold, no Monte Carlo)
=========  ==========================================  ==========================================

MODEL is an OE(2,2,1) baseline identified (not timed) from a short healthy record of the same
plant (``BASELINE_SAMPLES``, another seed). The plant: ``B = [0, 0.05, 0.04]``,
``F`` with poles ``0.95 e^{+-0.2j}`` (32.9 Hz, zeta 0.25 at ``ts = 1 ms``), driven by white
Gaussian noise (``--excitation prbs``: a random binary sequence) with white output noise of std
0.1.

Every command and script runs in a fresh child under ``/usr/bin/time`` (its ``%M``: the peak
resident set of the child, which forks from that small program, so no parent's high-water mark
is carried in), with single-threaded BLAS and numba (``OMP_NUM_THREADS=1`` and friends). Wall
time is the whole process: interpreter start, imports, reading, writing. A command that fails
(exit codes 2-4 and up; ``validate``/``diagnose`` exit 1 is a verdict, not a failure), passes
``--timeout`` or ``--mem-limit`` (a watchdog kills it, so a runaway allocation cannot take the
machine) gives a row "failed: <its last stderr line>".

    $ .venv/bin/python benchmarks/long_records.py [--quick] [--sizes 1e6,1e7] \\
          [--only arx,bode] [--dir /tmp/sysdiag-long] [--keep] [--json results.json]

Files go to ``--dir`` (default /tmp/sysdiag-long) and are removed at the end unless ``--keep``.
Progress goes to stderr, the table to stdout.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

COMMANDS = ("acquire", "arx", "oe", "n4sid", "bode", "validate", "diagnose")
SIZES = (1_000_000, 10_000_000, 100_000_000)
TS = 1e-3
SLICE = 1_000_000  # samples per write of the record generator
BASELINE_SAMPLES = 100_000
SEED_RECORD, SEED_BASELINE = 1, 2
NOISE_STD = 0.1
B_TRUE = [0.0, 0.05, 0.04]
POLE = 0.95 * np.exp(0.2j)
F_TRUE = [float(c) for c in np.real(np.poly([POLE, np.conj(POLE)]))]
NPERSEG = 8192
OE_ITERATIONS = 5
HORIZON = 10
MAX_LAG = 25
#: Exit codes that mean "ran to the end": 1 is a failed verdict of validate/diagnose.
DONE_CODES = {"validate": (0, 1), "diagnose": (0, 1)}
#: Issue 15's targets (Done when).
RSS_TARGET_1E8_MB = {"arx": 400.0, "oe": 400.0, "validate": 400.0, "diagnose": 400.0, "bode": 300.0}
ARX_RATIO_TARGET_1E7 = 2.0
LINEAR_TOLERANCE = 1.5
THREAD_VARS = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "VECLIB_MAXIMUM_THREADS",
    "NUMEXPR_NUM_THREADS",
    "NUMBA_NUM_THREADS",
)
TIME_BIN = "/usr/bin/time"


def log(msg: str) -> None:
    """Progress on stderr."""
    print(msg, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- records


def excitation(rng: np.random.Generator, n: int, kind: str) -> np.ndarray:
    """White Gaussian noise, or a random binary (PRBS-like) sequence of +-1."""
    if kind == "prbs":
        return rng.choice([-1.0, 1.0], size=n)
    return rng.standard_normal(n)


def write_record(path: Path, n: int, seed: int, kind: str = "white") -> None:
    """A SISO dataset artifact of ``n`` samples, simulated and written a slice at a time."""
    from scipy import signal as sps

    from sysdiag.artifacts.dataset import DatasetWriter
    from sysdiag.artifacts.envelope import make_envelope
    from sysdiag.data import Channel

    rng = np.random.default_rng(seed)
    zi = np.zeros(len(F_TRUE) - 1)
    inputs = [Channel("u", "", "other", "input")]
    outputs = [Channel("y", "", "other", "output")]
    with DatasetWriter(path, inputs, outputs, TS, make_envelope("dataset", seed=seed)) as w:
        for start in range(0, n, SLICE):
            m = min(SLICE, n - start)
            u = excitation(rng, m, kind)
            x, zi = sps.lfilter(B_TRUE, F_TRUE, u, zi=zi)
            y = x + NOISE_STD * rng.standard_normal(m)
            w.append(TS * np.arange(start, start + m), u[:, None], y[:, None])


def write_npy_source(record: Path, path: Path) -> None:
    """The record's u and y as a raw (2, N) ``.npy`` array (the ``acquire --from`` source)."""
    import h5py

    with h5py.File(record, "r") as f:
        n = f["u"].shape[0]
        out = np.lib.format.open_memmap(path, mode="w+", dtype="f8", shape=(2, n))
        for start in range(0, n, SLICE):
            stop = min(n, start + SLICE)
            out[0, start:stop] = f["u"][start:stop, 0]
            out[1, start:stop] = f["y"][start:stop, 0]
        out.flush()
        del out


# --------------------------------------------------------------------------- plain scripts

SCRIPT_HEAD = f'''
import json, sys
import numpy as np
import h5py
from scipy import linalg, signal

BLOCK = 1 << 17  # samples per block: two HDF5 chunks


def blocks(path, lead=0):
    """(start, lead used, u, y) blocks of the record, each with up to `lead` earlier samples."""
    with h5py.File(path, "r") as f:
        U, Y = f["u"], f["y"]
        n = U.shape[0]
        tu, ty = np.zeros(0), np.zeros(0)
        for s in range(0, n, BLOCK):
            u, y = U[s : s + BLOCK, 0], Y[s : s + BLOCK, 0]
            bu, by = np.concatenate([tu, u]), np.concatenate([ty, y])
            yield s, tu.size, bu, by
            if lead:
                tu, ty = bu[-lead:].copy(), by[-lead:].copy()


def model(path):
    m = json.load(open(path))
    p = m["polynomial"][0]
    num = np.concatenate([np.zeros(p["nk"][0]), p["B"][0]])
    return num, np.asarray(p["F"][0]), m["offsets"]["u"][0], m["offsets"]["y"][0], m


TS, NPERSEG, OE_ITERATIONS = {TS!r}, {NPERSEG}, {OE_ITERATIONS}
HORIZON, MAX_LAG = {HORIZON}, {MAX_LAG}
'''

SCRIPTS = {
    "acquire": """
src, out = sys.argv[1], sys.argv[2]
arr = np.load(src, mmap_mode="r")
n = arr.shape[1]
opts = dict(compression="gzip", compression_opts=1, shuffle=True)
with h5py.File(out, "w") as f:
    t = f.create_dataset("time", (n,), chunks=(65536,), dtype="f8", **opts)
    u = f.create_dataset("u", (n, 1), chunks=(65536, 1), dtype="f8", **opts)
    y = f.create_dataset("y", (n, 1), chunks=(65536, 1), dtype="f8", **opts)
    for s in range(0, n, BLOCK):
        e = min(n, s + BLOCK)
        bu, by = np.array(arr[0, s:e]), np.array(arr[1, s:e])
        if not (np.isfinite(bu).all() and np.isfinite(by).all()):
            sys.exit("non-finite")
        t[s:e] = TS * np.arange(s, e)
        u[s:e, 0] = bu
        y[s:e, 0] = by
    f.attrs["ts"] = TS
print(n)
""",
    "arx": """
na, nb, nk = 10, 10, 1
lead = max(na, nb + nk - 1)
d = na + nb
G = np.zeros((d + 2, d + 2))
for s, l, u, y in blocks(sys.argv[1], lead):
    t0 = lead if s == 0 else l
    m = y.size - t0
    cols = [-y[t0 - i : t0 - i + m] for i in range(1, na + 1)]
    cols += [u[t0 - nk - j : t0 - nk - j + m] for j in range(nb)]
    phi = np.column_stack([*cols, np.ones(m), y[t0:]])
    G += phi.T @ phi
theta = linalg.solve(G[: d + 1, : d + 1], G[: d + 1, d + 1], assume_a="pos")
print(json.dumps(theta[:d].tolist()))
""",
    "oe": """
path = sys.argv[1]
# ARX(2,2,1) with an intercept, and the means: one pass
G, su, sy, n = np.zeros((6, 6)), 0.0, 0.0, 0
for s, l, u, y in blocks(path, 2):
    t0 = 2 if s == 0 else l
    m = y.size - t0
    phi = np.column_stack([-y[t0 - 1 : t0 - 1 + m], -y[t0 - 2 : t0 - 2 + m],
                           u[t0 - 1 : t0 - 1 + m], u[t0 - 2 : t0 - 2 + m], np.ones(m), y[t0:]])
    G += phi.T @ phi
    su, sy, n = su + u[l:].sum(), sy + y[l:].sum(), n + y.size - l
th = linalg.solve(G[:5, :5], G[:5, 5], assume_a="pos")
mu, my = su / n, sy / n
# instrumental variables from the ARX model's simulation (consistent under output noise): a pass
num, den = np.array([0.0, th[2], th[3]]), np.array([1.0, th[0], th[1]])
Z, z_x, tail = np.zeros((4, 5)), np.zeros(2), np.zeros((2, 3))
for s, l, u, y in blocks(path):
    u, y = u - mu, y - my
    x, z_x = signal.lfilter(num, den, u, zi=z_x)
    w = np.concatenate([tail, np.column_stack([x, u, y])])
    m = y.size
    inst = np.column_stack([-w[1 : 1 + m, 0], -w[:m, 0], w[1 : 1 + m, 1], w[:m, 1]])
    reg = np.column_stack([-w[1 : 1 + m, 2], -w[:m, 2], w[1 : 1 + m, 1], w[:m, 1]])
    Z[:, :4] += inst.T @ reg
    Z[:, 4] += inst.T @ y
    tail = w[-2:]
th = linalg.solve(Z[:, :4], Z[:, 4])
theta = np.array([th[2], th[3], th[0], th[1]])  # b1, b2, f1, f2
for _ in range(OE_ITERATIONS):
    num, den = np.array([0.0, theta[0], theta[1]]), np.array([1.0, theta[2], theta[3]])
    z_s, z_w, z_v = np.zeros(2), np.zeros(2), np.zeros(2)
    tail_w, tail_v = np.zeros(2), np.zeros(2)
    H, g, sse = np.zeros((4, 4)), np.zeros(4), 0.0
    for s, l, u, y in blocks(path):
        u, y = u - mu, y - my
        yh, z_s = signal.lfilter(num, den, u, zi=z_s)
        w, z_w = signal.lfilter([1.0], den, u, zi=z_w)
        v, z_v = signal.lfilter([1.0], den, yh, zi=z_v)
        ww, vv = np.concatenate([tail_w, w]), np.concatenate([tail_v, v])
        m = y.size
        J = np.column_stack([ww[1 : 1 + m], ww[:m], -vv[1 : 1 + m], -vv[:m]])
        e = y - yh
        H += J.T @ J
        g += J.T @ e
        sse += e @ e
        tail_w, tail_v = w[-2:], v[-2:]
    step = linalg.solve(H, g, assume_a="pos")
    while np.abs(np.roots([1.0, *(theta + step)[2:]])).max() >= 1.0:
        step = step / 2
    theta = theta + step
print(json.dumps({"theta": theta.tolist(), "loss": sse / n}))
""",
    "n4sid": """
nu = 2 * HORIZON
G = np.zeros((2 * nu, 2 * nu))
n = 0
for s, l, u, y in blocks(sys.argv[1], nu - 1):
    m = y.size - nu + 1
    if m <= 0:
        continue
    # rows ordered [U_future, U_past, Y_past, Y_future], one column per time
    up = [u[k : k + m] for k in range(HORIZON)]
    uf = [u[k : k + m] for k in range(HORIZON, nu)]
    yp = [y[k : k + m] for k in range(HORIZON)]
    yf = [y[k : k + m] for k in range(HORIZON, nu)]
    Z = np.column_stack(uf + up + yp + yf)
    G += Z.T @ Z
    n += m
L = linalg.cholesky(G / n + 1e-12 * np.eye(2 * nu), lower=True)
i = HORIZON
Lproj = L[3 * i :, i : 3 * i]  # Y_future on the past, orthogonal to the future inputs
U1 = linalg.svd(Lproj, full_matrices=False)[0][:, :4]
A = linalg.lstsq(U1[:-1], U1[1:])[0]
print(json.dumps(sorted(np.abs(np.linalg.eigvals(A)).tolist())))
""",
    "bode": """
step = NPERSEG - NPERSEG // 2
lead = NPERSEG - step
new = (BLOCK // step) * step
kw = dict(fs=1.0 / TS, nperseg=NPERSEG, noverlap=NPERSEG - step, window="hann")
Suy = Suu = Syy = 0.0
nseg = 0
with h5py.File(sys.argv[1], "r") as f:
    U, Y = f["u"], f["y"]
    n = U.shape[0]
    s = 0
    while s + step <= n:
        lo = max(s - lead, 0)
        u, y = U[lo : s + new, 0], Y[lo : s + new, 0]
        k = (u.size - (NPERSEG - step)) // step
        if k <= 0:
            break
        fr, puy = signal.csd(u, y, **kw)
        puu = signal.welch(u, **kw)[1]
        pyy = signal.welch(y, **kw)[1]
        Suy, Suu, Syy, nseg = Suy + k * puy, Suu + k * puu, Syy + k * pyy, nseg + k
        s += new
H1 = Suy / Suu
coh = np.abs(Suy) ** 2 / (Suu * Syy)
print(json.dumps({"segments": nseg, "peak_hz": float(fr[np.argmax(np.abs(H1))])}))
""",
    "validate": """
num, den, mu, my, _ = model(sys.argv[2])
zi = np.zeros(den.size - 1)
sse = sy = syy = 0.0
n = 0
acf, ccf = np.zeros(MAX_LAG + 1), np.zeros(MAX_LAG + 1)
te, tu = np.zeros(0), np.zeros(0)
for s, l, u, y in blocks(sys.argv[1]):
    ys, zi = signal.lfilter(num, den, u - mu, zi=zi)
    e = y - my - ys
    sse, sy, syy, n = sse + e @ e, sy + y.sum(), syy + y @ y, n + y.size
    ee, uu = np.concatenate([te, e]), np.concatenate([tu, u - mu])
    k0 = te.size
    for lag in range(MAX_LAG + 1):
        j = max(k0, lag)
        acf[lag] += ee[j:] @ ee[j - lag : ee.size - lag]
        ccf[lag] += ee[j:] @ uu[j - lag : uu.size - lag]
    te, tu = ee[-MAX_LAG:], uu[-MAX_LAG:]
rms = np.sqrt(sse / n)
fit = 100 * (1 - np.sqrt(sse) / np.sqrt(syy - sy * sy / n))
print(json.dumps({"rms": rms, "fit": fit, "acf1": acf[1] / acf[0]}))
""",
    "diagnose": """
num, den, mu, my, m = model(sys.argv[2])
sigma = np.sqrt(m["noise_variance"][0])
zi = np.zeros(den.size - 1)
drift, h = 0.5, 12.0
S_hi = S_lo = 0.0
min_hi = min_lo = 0.0
se = see = 0.0
n = 0
alarm = None
for s, l, u, y in blocks(sys.argv[1]):
    ys, zi = signal.lfilter(num, den, u - mu, zi=zi)
    z = (y - my - ys) / sigma
    se, see, n = se + z.sum(), see + z @ z, n + z.size
    c_hi = S_hi + np.cumsum(z - drift)
    c_lo = S_lo + np.cumsum(-z - drift)
    g_hi = c_hi - np.minimum(np.minimum.accumulate(c_hi), min_hi)
    g_lo = c_lo - np.minimum(np.minimum.accumulate(c_lo), min_lo)
    hit = np.flatnonzero((g_hi > h) | (g_lo > h))
    if alarm is None and hit.size:
        alarm = int(s + hit[0])
    min_hi, min_lo = min(min_hi, c_hi.min()), min(min_lo, c_lo.min())
    S_hi, S_lo = c_hi[-1], c_lo[-1]
print(json.dumps({"mean_z": se / np.sqrt(n) / 1.0, "var_ratio": see / n, "alarm": alarm}))
""",
}


def write_scripts(folder: Path) -> dict[str, Path]:
    """The plain scripts as files in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    out = {}
    for name, body in SCRIPTS.items():
        path = folder / f"plain_{name}.py"
        path.write_text(SCRIPT_HEAD + textwrap.dedent(body), encoding="utf-8")
        out[name] = path
    return out


# --------------------------------------------------------------------------- measuring


def child_env() -> dict:
    """The environment of every child: single-threaded BLAS and numba."""
    env = dict(os.environ)
    for var in THREAD_VARS:
        env[var] = "1"
    return env


def _tree_rss_mb(pid: int) -> float:
    """Resident memory of a process and its descendants (MB), 0 when gone."""
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil is in the project venv
        return 0.0
    try:
        proc = psutil.Process(pid)
        procs = [proc, *proc.children(recursive=True)]
    except psutil.Error:
        return 0.0
    total = 0
    for p in procs:
        try:
            total += p.memory_info().rss
        except psutil.Error:
            pass
    return total / 1e6


def measure(cmd: list[str], folder: Path, timeout: float, mem_limit_mb: float, ok_codes) -> dict:
    """Run ``cmd`` in a fresh child; wall time, peak RSS (MB) and the outcome.

    The child runs under ``/usr/bin/time -f '%M'`` (peak RSS of the child in KB); without it,
    under a small Python launcher that reports ``getrusage(RUSAGE_CHILDREN)``. A watchdog
    kills the child's process group past ``timeout`` seconds or ``mem_limit_mb`` of RSS.
    """
    rss_file = folder / "rss.txt"
    rss_file.unlink(missing_ok=True)
    if Path(TIME_BIN).exists():
        wrapped = [TIME_BIN, "-f", "%M", "-o", str(rss_file), *cmd]
    else:
        launcher = (
            "import resource, subprocess, sys; rc = subprocess.call(sys.argv[2:]); "
            "open(sys.argv[1], 'w').write(str(resource.getrusage(resource.RUSAGE_CHILDREN)"
            ".ru_maxrss)); sys.exit(rc)"
        )
        wrapped = [sys.executable, "-c", launcher, str(rss_file), *cmd]
    err_path = folder / "stderr.txt"
    t0 = time.perf_counter()
    with open(err_path, "w") as err:
        proc = subprocess.Popen(
            wrapped,
            stdout=subprocess.DEVNULL,
            stderr=err,
            env=child_env(),
            start_new_session=True,
        )
        killed = None
        while proc.poll() is None:
            time.sleep(0.2)
            elapsed = time.perf_counter() - t0
            if elapsed > timeout:
                killed = f"timeout ({timeout:.0f} s)"
            elif mem_limit_mb and _tree_rss_mb(proc.pid) > mem_limit_mb:
                killed = f"over --mem-limit ({mem_limit_mb:.0f} MB RSS)"
            if killed:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
                break
    wall = time.perf_counter() - t0
    rc = proc.returncode
    peak = None
    try:
        text = rss_file.read_text().strip().splitlines()
        peak = float(text[-1]) / 1024.0 if text else None
    except (OSError, ValueError):
        pass
    lines = [ln for ln in err_path.read_text(errors="replace").splitlines() if ln.strip()]
    lines = [ln for ln in lines if not ln.startswith("Command exited with non-zero status")]
    if killed:
        failure = killed
    elif rc not in ok_codes:
        failure = (lines[-1] if lines else f"exit {rc}")[:100]
    else:
        failure = None
    return {"wall_s": wall, "rss_mb": peak, "rc": rc, "failure": failure}


def sysdiag_command(name: str, files: dict, out: Path) -> list[str]:
    """The ``sysdiag`` command line of a row."""
    py = [sys.executable, "-m", "sysdiag"]
    rec, base = str(files["record"]), str(files["baseline_model"])
    ident = [*py, "identify", rec, "-q"]
    return {
        "acquire": [*py, "acquire", "--from", str(files.get("npy")), "--input", "0",
                    "--output", "1", "--ts", repr(TS), "-o", str(out / "acquired.h5"), "-q"],
        "arx": [*ident, "--structure", "arx", "--na", "10", "--nb", "10", "--nk", "1",
                "-o", str(out / "arx.json")],
        "oe": [*ident, "--structure", "oe", "--nb", "2", "--nf", "2", "--nk", "1",
               "-o", str(out / "oe.json")],
        "n4sid": [*ident, "--structure", "n4sid", "--order", "4", "-o", str(out / "n4sid.json")],
        "bode": [*py, "bode", base, "--data", rec, "--nperseg", str(NPERSEG),
                 "-o", str(out / "frf.csv"), "-q"],
        "validate": [*py, "validate", base, rec, "-o", str(out / "validation.json"), "-q"],
        "diagnose": [*py, "diagnose", "--baseline", base, rec, "-o", str(out / "diagnosis.json"),
                     "-q"],
    }[name]  # fmt: skip


def script_command(name: str, files: dict, scripts: dict, out: Path) -> list[str]:
    """The plain script's command line of a row."""
    cmd = [sys.executable, str(scripts[name])]
    if name == "acquire":
        return [*cmd, str(files["npy"]), str(out / "plain_acquired.h5")]
    if name in ("validate", "diagnose"):
        return [*cmd, str(files["record"]), str(files["baseline_model"])]
    return [*cmd, str(files["record"])]


def clean_outputs(out: Path) -> None:
    """Remove a row's outputs (the acquired copies are as large as the record)."""
    for p in out.iterdir():
        if p.is_file():
            p.unlink()


# --------------------------------------------------------------------------- table


def fmt(x, spec=".1f") -> str:
    """A number or a dash."""
    return "-" if x is None else format(x, spec)


def table(rows: list[dict]) -> str:
    """The results as a fixed-width table (one line per command and N)."""
    head = ["command", "N", "wall s", "peak RSS MB", "script wall s", "script RSS MB", "ratio",
            "t / (10 t(N/10))"]  # fmt: skip
    body = []
    for r in rows:
        sd, sc = r["sysdiag"], r["script"]
        if sd["failure"]:
            cells = [f"failed: {sd['failure']}"]
        else:
            ratio = sd["wall_s"] / sc["wall_s"] if not sc["failure"] and sc["wall_s"] else None
            cells = [fmt(sd["wall_s"]), fmt(sd["rss_mb"], ".0f")]
            cells += [
                f"failed: {sc['failure']}" if sc["failure"] else fmt(sc["wall_s"]),
                "-" if sc["failure"] else fmt(sc["rss_mb"], ".0f"),
                fmt(ratio, ".2f"),
                fmt(r.get("scaling"), ".2f"),
            ]
        body.append([r["command"], f"{r['n']:.0e}", *cells])
    full = [b for b in body if len(b) == len(head)]
    widths = [max([len(h), *(len(b[i]) for b in full)]) for i, h in enumerate(head)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(head, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    for b in body:
        if len(b) == 3:  # a failed sysdiag row: its message spans the rest
            lines.append("  ".join([b[0].ljust(widths[0]), b[1].ljust(widths[1]), b[2]]))
        else:
            lines.append("  ".join(c.ljust(w) for c, w in zip(b, widths, strict=True)).rstrip())
    return "\n".join(lines)


def verdicts(rows: list[dict]) -> list[str]:
    """The issue's targets that these rows can judge."""
    by = {(r["command"], r["n"]): r for r in rows}
    out = []
    for cmd, target in RSS_TARGET_1E8_MB.items():
        r = by.get((cmd, 100_000_000))
        if r and not r["sysdiag"]["failure"]:
            rss = r["sysdiag"]["rss_mb"]
            ok = rss is not None and rss < target
            out.append(f"{cmd} 1e8 peak RSS {fmt(rss, '.0f')} MB < {target:.0f} MB: "
                       f"{'ok' if ok else 'NOT MET'}")  # fmt: skip
    r = by.get(("arx", 10_000_000))
    if r and not r["sysdiag"]["failure"] and not r["script"]["failure"]:
        ratio = r["sysdiag"]["wall_s"] / r["script"]["wall_s"]
        out.append(f"arx 1e7 within {ARX_RATIO_TARGET_1E7:.0f}x of the script: {ratio:.2f}x "
                   f"{'ok' if ratio <= ARX_RATIO_TARGET_1E7 else 'NOT MET'}")  # fmt: skip
    for r in rows:
        if r["n"] == 10_000_000 and r.get("scaling") is not None and r["command"] != "acquire":
            ok = r["scaling"] <= LINEAR_TOLERANCE
            out.append(f"{r['command']} 1e7 time / (10 x 1e6 time) = {r['scaling']:.2f} "
                       f"<= {LINEAR_TOLERANCE}: {'ok' if ok else 'NOT MET'}")  # fmt: skip
    return out


def settings() -> list[str]:
    """What the run ran with."""
    import h5py
    import scipy

    import sysdiag

    try:
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "?"
    return [
        f"python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}, "
        f"h5py {h5py.__version__}, sysdiag {sysdiag.__version__}, {os.cpu_count()} CPUs, "
        f"load average at the start {load}",
        f"children: {', '.join(f'{v}=1' for v in THREAD_VARS)}; peak RSS by "
        f"{TIME_BIN if Path(TIME_BIN).exists() else 'getrusage(RUSAGE_CHILDREN)'}",
    ]


# --------------------------------------------------------------------------- main


def parse_sizes(text: str) -> list[int]:
    """``"1e6,1e7"`` -> ``[1000000, 10000000]``."""
    return [int(float(s)) for s in text.split(",") if s.strip()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="skip 1e8 (unless --sizes)")
    parser.add_argument("--sizes", type=parse_sizes, help="record lengths, e.g. 1e6,1e7")
    parser.add_argument("--only", help=f"comma list of {','.join(COMMANDS)}")
    parser.add_argument("--dir", type=Path, default=Path("/tmp/sysdiag-long"))
    parser.add_argument("--keep", action="store_true", help="keep the files in --dir")
    parser.add_argument("--excitation", choices=("white", "prbs"), default="white")
    parser.add_argument("--timeout", type=float, default=1800.0, help="s per command")
    parser.add_argument("--mem-limit", type=float, default=6000.0, help="MB RSS per command")
    parser.add_argument("--no-script", action="store_true", help="sysdiag rows only")
    parser.add_argument("--json", type=Path, help="write the raw results here")
    args = parser.parse_args(argv)

    sizes = args.sizes or [n for n in SIZES if not (args.quick and n > 10_000_000)]
    only = COMMANDS if not args.only else tuple(c.strip() for c in args.only.split(","))
    unknown = sorted(set(only) - set(COMMANDS))
    if unknown:
        parser.error(f"--only: unknown {', '.join(unknown)} (choose from {', '.join(COMMANDS)})")
    folder = args.dir
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    out = folder / "out"
    out.mkdir(exist_ok=True)
    info = settings()
    rows: list[dict] = []
    try:
        scripts = write_scripts(folder / "scripts")
        base_rec = folder / "baseline.h5"
        base_model = folder / "baseline.json"
        log(f"baseline: {BASELINE_SAMPLES:.0e} samples, OE(2,2,1)")
        write_record(base_rec, BASELINE_SAMPLES, SEED_BASELINE, args.excitation)
        ident = [sys.executable, "-m", "sysdiag", "identify", str(base_rec), "--structure", "oe",
                 "--nb", "2", "--nf", "2", "--nk", "1", "-o", str(base_model), "-q"]  # fmt: skip
        subprocess.run(ident, check=True, env=child_env())
        for n in sizes:
            rec = folder / f"record_{n:.0e}.h5"
            t0 = time.perf_counter()
            write_record(rec, n, SEED_RECORD, args.excitation)
            log(f"N = {n:.0e}: record written in {time.perf_counter() - t0:.1f} s "
                f"({rec.stat().st_size / 1e6:.0f} MB)")  # fmt: skip
            files = {"record": rec, "baseline_model": base_model}
            if "acquire" in only:
                files["npy"] = folder / f"source_{n:.0e}.npy"
                write_npy_source(rec, files["npy"])
            for cmd in only:
                row = {"command": cmd, "n": n}
                ok = DONE_CODES.get(cmd, (0,))
                row["sysdiag"] = measure(
                    sysdiag_command(cmd, files, out), out, args.timeout, args.mem_limit, ok
                )
                clean_outputs(out)
                if args.no_script:
                    row["script"] = {"wall_s": None, "rss_mb": None, "failure": "not run"}
                else:
                    row["script"] = measure(
                        script_command(cmd, files, scripts, out), out, args.timeout,
                        args.mem_limit, (0,),
                    )  # fmt: skip
                clean_outputs(out)
                prev = next((r for r in rows if r["command"] == cmd and r["n"] * 10 == n), None)
                if prev and not prev["sysdiag"]["failure"] and not row["sysdiag"]["failure"]:
                    row["scaling"] = row["sysdiag"]["wall_s"] / (10 * prev["sysdiag"]["wall_s"])
                sd = row["sysdiag"]
                log(f"  {cmd:<9} {fmt(sd['wall_s'])} s {fmt(sd['rss_mb'], '.0f')} MB"
                    + (f"  failed: {sd['failure']}" if sd["failure"] else "")
                    + f" | script {fmt(row['script']['wall_s'])} s "
                    f"{fmt(row['script']['rss_mb'], '.0f')} MB")  # fmt: skip
                rows.append(row)
            if not args.keep:
                rec.unlink()
                if "npy" in files:
                    files["npy"].unlink()
    finally:
        if not args.keep:
            if created:
                shutil.rmtree(folder, ignore_errors=True)
            else:
                for p in folder.glob("*"):
                    if p.name in ("out", "scripts"):
                        shutil.rmtree(p, ignore_errors=True)
                    elif p.suffix in (".h5", ".npy", ".json") and p.is_file():
                        p.unlink()
    if args.json:
        args.json.write_text(json.dumps({"settings": info, "rows": rows}, indent=1))
    print("\n".join(info))
    print()
    print(table(rows))
    lines = verdicts(rows)
    if lines:
        print()
        print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
