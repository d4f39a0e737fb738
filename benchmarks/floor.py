"""How close sysdiag's hot paths are to the machine's floor (issue 19).

For each task, in the same process and run: the compiled **floor** (a minimal numba kernel doing
only the task's arithmetic, nothing else: no checks, no model, no covariance), the one-pass
**numpy** script, and **sysdiag**; then the ratios to the floor. Tasks (N = 1e6 unless said):

* ARX(4,4,1), ARX(10,10,1): floor = the lagged cross-products that form the normal equations
  (the ``|L_a| + |L_b| - 1`` dot products per channel pair, vectorised; the outer product of
  the regressor row costs several times more and is printed for reference); numpy =
  ``benchmarks/peers.py``'s column-stacked regressor and one ``np.linalg.lstsq``; sysdiag =
  ``fit_arx``. Target: sysdiag within 3x of the floor.
* OE(2,2,1), ARMAX(2,2,2,1): floor = one Gauss-Newton pass (predictor, its sensitivities and
  ``J^T J``, ``J^T e`` in one loop); sysdiag = ``fit_pem``. Target: sysdiag < 0.5 s.
* H1 + coherence of 2e6 samples (1 input, 1 output, sysdiag's default segments): floor = one
  FFT pass (the windowed segments and their real FFTs); numpy = the one-pass script (segments,
  detrend, window, FFT, the three spectra, H1 and coherence); scipy = ``csd`` + ``welch`` +
  ``coherence`` (for reference); sysdiag = ``spectral_estimate(..., "h1")``. Target: within
  2x of the floor.
* RLS ARX(4,4,1): floor = the bare RLS recursion (no trajectory); sysdiag =
  ``fit_recursive`` (stores the trajectory). Target: >= 5e6 samples/s.

Times are the best of ``--repeat`` runs of CPU time (``time.process_time``: on a shared
machine the wall clock measures the other processes too; every task here is single-threaded,
BLAS is limited to one thread), the wall time beside it. Run::

    .venv/bin/python benchmarks/floor.py [--samples 1000000] [--repeat 7] [--tasks arx,pem,h1,rls]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numba  # noqa: E402
import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import peers  # noqa: E402

SEED_U, SEED_NOISE = 1, 2
BLOCK = 4096  # samples per partial sum of the ARX floor (the blocks stay in cache)
A4 = [float(c) for c in np.real(np.poly([0.9 * np.exp(s * 0.3j) for s in (1, -1)]
                                        + [0.7 * np.exp(s * 1.2j) for s in (1, -1)]))]  # fmt: skip
B4 = [0.5, 0.3, -0.2, 0.1]
A2, B2, C2 = [1.0, -1.5, 0.7], [1.0, 0.5], [1.0, -0.2, 0.3]


# --------------------------------------------------------------------------- floor kernels


@numba.njit(fastmath=True, cache=True)
def _dot(a, b):
    s = 0.0
    for k in range(a.shape[0]):
        s += a[k] * b[k]
    return s


@numba.njit(fastmath=True, cache=True)
def floor_arx_products(y, u, na, nb, nk):
    """The lag products of ARX(na, nb, nk) normal equations: y-y (lags 0..na), u-u
    (0..nb-1), y-u (all relative lags), summed in cache-sized blocks; the shift identity gives
    the rest of the Gram matrix in O(d^2)."""
    n = y.shape[0]
    t0 = max(na, nk + nb - 1)
    out = np.zeros(3 * (na + nb + 2))
    for s0 in range(t0, n, BLOCK):
        m = min(BLOCK, n - s0)
        c = 0
        for lag in range(na + 1):
            out[c] += _dot(y[s0 : s0 + m], y[s0 - lag : s0 - lag + m])
            c += 1
        for lag in range(nb):
            out[c] += _dot(u[s0 - nk : s0 - nk + m], u[s0 - nk - lag : s0 - nk - lag + m])
            c += 1
        for lag in range(nk, nk + nb):  # y(t) against u(t - lag)
            out[c] += _dot(y[s0 : s0 + m], u[s0 - lag : s0 - lag + m])
            c += 1
        for lag in range(1, na + 1):  # u(t - nk) against y(t - lag)
            out[c] += _dot(u[s0 - nk : s0 - nk + m], y[s0 - lag : s0 - lag + m])
            c += 1
    return out


@numba.njit(fastmath=True, cache=True)
def floor_arx_outer(y, u, na, nb, nk):
    """Normal equations by the outer product of each regressor row (reference only)."""
    d = na + nb + 1
    g = np.zeros((d, d))
    phi = np.empty(d)
    for t in range(max(na, nk + nb - 1), y.shape[0]):
        for i in range(na):
            phi[i] = -y[t - 1 - i]
        for i in range(nb):
            phi[na + i] = u[t - nk - i]
        phi[d - 1] = y[t]
        for i in range(d):
            for j in range(i, d):
                g[i, j] += phi[i] * phi[j]
    return g


@numba.njit(cache=True)
def floor_oe_gn(y, u, b, f):
    """One Gauss-Newton pass of OE(2,2,1): x = B/F u, sensitivities u/F and x/F, J^T J, J^T e."""
    jtj = np.zeros((4, 4))
    jte = np.zeros(4)
    x1 = x2 = w1 = w2 = v1 = v2 = u1 = u2 = 0.0
    row = np.empty(4)
    for t in range(y.shape[0]):
        x = b[0] * u1 + b[1] * u2 - f[0] * x1 - f[1] * x2
        w = u[t] - f[0] * w1 - f[1] * w2
        v = x - f[0] * v1 - f[1] * v2
        row[0], row[1], row[2], row[3] = w1, w2, -v1, -v2
        e = y[t] - x
        for i in range(4):
            jte[i] += row[i] * e
            for j in range(i, 4):
                jtj[i, j] += row[i] * row[j]
        x2, x1, w2, w1, v2, v1, u2, u1 = x1, x, w1, w, v1, v, u1, u[t]
    return jtj, jte


@numba.njit(cache=True)
def floor_armax_gn(y, u, a, b, c):
    """One Gauss-Newton pass of ARMAX(2,2,2,1): e = (A y - B u) / C, gradient phi / C."""
    jtj = np.zeros((6, 6))
    jte = np.zeros(6)
    y1 = y2 = u1 = u2 = e1 = e2 = 0.0
    yf1 = yf2 = uf1 = uf2 = ef1 = ef2 = 0.0
    row = np.empty(6)
    for t in range(y.shape[0]):
        e = y[t] + a[0] * y1 + a[1] * y2 - b[0] * u1 - b[1] * u2 - c[0] * e1 - c[1] * e2
        yf = y[t] - c[0] * yf1 - c[1] * yf2
        uf = u[t] - c[0] * uf1 - c[1] * uf2
        ef = e - c[0] * ef1 - c[1] * ef2
        row[0], row[1], row[2], row[3], row[4], row[5] = -yf1, -yf2, uf1, uf2, ef1, ef2
        for i in range(6):
            jte[i] += row[i] * e
            for j in range(i, 6):
                jtj[i, j] += row[i] * row[j]
        y2, y1, u2, u1, e2, e1 = y1, y[t], u1, u[t], e1, e
        yf2, yf1, uf2, uf1, ef2, ef1 = yf1, yf, uf1, uf, ef1, ef
    return jtj, jte


@numba.njit(cache=True)
def floor_rls(y, u, na, nb, nk, lam):
    """The bare RLS recursion on the ARX regressor (no trajectory, no noise estimate)."""
    d = na + nb
    theta = np.zeros(d)
    p = np.eye(d) * 1e4
    phi = np.empty(d)
    pphi = np.empty(d)
    for t in range(max(na, nk + nb - 1), y.shape[0]):
        for i in range(na):
            phi[i] = -y[t - 1 - i]
        for i in range(nb):
            phi[na + i] = u[t - nk - i]
        den = lam
        eps = y[t]
        for i in range(d):
            s = 0.0
            for j in range(d):
                s += p[i, j] * phi[j]
            pphi[i] = s
            den += phi[i] * s
            eps -= phi[i] * theta[i]
        g = eps / den
        for i in range(d):
            theta[i] += g * pphi[i]
        for i in range(d):
            for j in range(d):
                p[i, j] = (p[i, j] - pphi[i] * pphi[j] / den) / lam
    return theta


# --------------------------------------------------------------------------- numpy scripts


def numpy_h1(u, y, nperseg, noverlap):
    """One-pass Welch H1 and coherence in numpy (segments, detrend, window, FFT, spectra)."""
    w = signal.get_window("hann", nperseg)
    step = nperseg - noverlap
    x = np.stack([u, y])
    seg = np.lib.stride_tricks.sliding_window_view(x, nperseg, axis=1)[:, ::step]
    seg = (seg - seg.mean(axis=-1, keepdims=True)) * w
    sp = np.fft.rfft(seg, axis=-1)
    suu = np.sum(np.abs(sp[0]) ** 2, axis=0)
    syy = np.sum(np.abs(sp[1]) ** 2, axis=0)
    syu = np.sum(sp[1] * np.conj(sp[0]), axis=0)
    return syu / suu, np.abs(syu) ** 2 / (suu * syy)


def fft_pass(u, y, nperseg, noverlap):
    """The floor of the spectra: the windowed segments of both channels and their real FFTs."""
    w = signal.get_window("hann", nperseg)
    x = np.stack([u, y])
    seg = np.lib.stride_tricks.sliding_window_view(x, nperseg, axis=1)[:, :: nperseg - noverlap]
    return np.fft.rfft(seg * w, axis=-1)


def scipy_h1(u, y, nperseg, noverlap):
    kw = dict(nperseg=nperseg, noverlap=noverlap)
    _, pyu = signal.csd(u, y, **kw)
    _, puu = signal.welch(u, **kw)
    _, coh = signal.coherence(u, y, **kw)
    return pyu / puu, coh


# --------------------------------------------------------------------------- harness


def best(fn, repeat: int) -> tuple[float, float]:
    """(best CPU time, best wall time) over ``repeat`` calls, after one untimed call."""
    fn()
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        fn()
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
    return min(cpu), min(wall)


def simulate(plant: dict, noise: dict, n: int):
    from sysdiag.plants.simulate import simulate as sim

    u = np.random.default_rng(SEED_U).standard_normal(n)
    out = sim({"type": "polynomial", "ts": 1.0, **plant}, u, 1.0, noise, seed=SEED_NOISE)
    return np.ascontiguousarray(out.u_applied[:, 0]), np.ascontiguousarray(out.y[:, 0])


def iodata(u, y, ts=1.0):
    from sysdiag.data import IOData

    return IOData(u[:, None], y[:, None], ts)


def run(tasks: list[str], n: int, repeat: int) -> list[dict]:
    from sysdiag.identify.config import IdentifyConfig

    rows = []
    if "arx" in tasks:
        from sysdiag.identify.arx import fit_arx

        u, y = simulate({"A": A4, "B": B4, "nk": 1}, {"std": 0.1, "use_model": True}, n)
        data = iodata(u, y)
        for na in (4, 10):
            cfg = IdentifyConfig(structure="arx", na=na, nb=na, nk=1)
            model = fit_arx(data, cfg)
            rows.append({
                "task": f"ARX({na},{na},1)", "n": n,
                "floor": best(lambda na=na: floor_arx_products(y, u, na, na, 1), repeat),
                "outer": best(lambda na=na: floor_arx_outer(y, u, na, na, 1), repeat),
                "numpy": best(lambda na=na: peers.numpy_arx(u, y, na, na, 1), repeat),
                "sysdiag": best(lambda cfg=cfg: fit_arx(data, cfg), repeat),
                "target": "sysdiag <= 3x floor", "limit_ratio": 3.0,
                "note": model.info["factorization"][0],
            })  # fmt: skip
    if "pem" in tasks:
        from sysdiag.identify.pem.estimator import fit_pem

        cases = [
            ("OE(2,2,1)", {"B": B2, "F": A2, "nk": 1}, {"std": 0.2}, dict(nb=2, nf=2, nk=1),
             lambda y, u: floor_oe_gn(y, u, np.array(B2), np.array(A2[1:]))),
            ("ARMAX(2,2,2,1)", {"A": A2, "B": B2, "C": C2, "nk": 1},
             {"std": 0.2, "use_model": True}, dict(na=2, nb=2, nc=2, nk=1),
             lambda y, u: floor_armax_gn(y, u, np.array(A2[1:]), np.array(B2),
                                         np.array(C2[1:]))),
        ]  # fmt: skip
        for label, plant, noise, orders, floor in cases:
            u, y = simulate(plant, noise, n)
            data = iodata(u, y)
            cfg = IdentifyConfig(structure=label.split("(")[0].lower(), **orders)
            model = fit_pem(data, cfg)
            rows.append({
                "task": label, "n": n,
                "floor": best(lambda floor=floor, y=y, u=u: floor(y, u), repeat),
                "sysdiag": best(lambda cfg=cfg, data=data: fit_pem(data, cfg), max(repeat // 2, 1)),
                "target": "sysdiag < 0.5 s", "limit_s": 0.5,
                "note": f"floor = 1 GN pass; sysdiag {model.info.get('iterations')} iterations",
            })  # fmt: skip
    if "h1" in tasks:
        from sysdiag.frequency.spectral import spectral_estimate

        m = 2 * n
        rng = np.random.default_rng(SEED_U)
        u = rng.standard_normal(m)
        y = signal.lfilter(B2, A2, u) + 0.1 * rng.standard_normal(m)
        data = iodata(u, y, 1e-3)
        fr = spectral_estimate(data, "h1")
        nper, nover = fr.info["nperseg"], fr.info["noverlap"]
        rows.append({
            "task": "H1 + coherence", "n": m,
            "floor": best(lambda: fft_pass(u, y, nper, nover), repeat),
            "numpy": best(lambda: numpy_h1(u, y, nper, nover), repeat),
            "scipy": best(lambda: scipy_h1(u, y, nper, nover), repeat),
            "sysdiag": best(lambda: spectral_estimate(data, "h1"), repeat),
            "target": "sysdiag <= 2x floor", "limit_ratio": 2.0,
            "note": f"nperseg {nper}, {fr.info['n_segments']} segments",
        })  # fmt: skip
    if "rls" in tasks:
        from sysdiag.identify.recursive.estimators import fit_recursive

        u, y = simulate({"A": A4, "B": B4, "nk": 1}, {"std": 0.1, "use_model": True}, n)
        data = iodata(u, y)
        cfg = IdentifyConfig(structure="rls", rls_method="rls", na=4, nb=4, nk=1)
        row = {
            "task": "RLS ARX(4,4,1)", "n": n,
            "floor": best(lambda: floor_rls(y, u, 4, 4, 1, 1.0), repeat),
            "sysdiag": best(lambda: fit_recursive(data, cfg), max(repeat // 2, 1)),
            "target": "sysdiag >= 5e6 samples/s", "limit_rate": 5e6,
        }  # fmt: skip
        row["note"] = f"sysdiag {n / row['sysdiag'][0] / 1e6:.1f}e6 samples/s (CPU)"
        rows.append(row)
    return rows


def _cell(t) -> str:
    return "" if t is None else f"{t[0] * 1e3:.1f} ({t[1] * 1e3:.1f})"


def print_table(rows: list[dict]) -> None:
    print("times in ms: best CPU time (best wall time); ratios on CPU times\n")
    print("| task | N | floor | numpy | sysdiag | sysdiag / floor | numpy / floor | target | met | "
          "notes |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for r in rows:
        f, s = r["floor"][0], r["sysdiag"][0]
        ratio = s / f
        if "limit_ratio" in r:
            met = ratio <= r["limit_ratio"]
        elif "limit_s" in r:
            met = s < r["limit_s"]
        else:
            met = r["n"] / s >= r["limit_rate"]
        extra = [r.get("note", "")]
        if "outer" in r:
            extra.append(f"outer-product floor {_cell(r['outer'])}")
        if "scipy" in r:
            extra.append(f"scipy csd+welch+coherence {_cell(r['scipy'])}")
        numpy_ratio = f"{r['numpy'][0] / f:.2f}" if "numpy" in r else ""
        print(f"| {r['task']} | {r['n']:.0e} | {_cell(r['floor'])} | {_cell(r.get('numpy'))} | "
              f"{_cell(r['sysdiag'])} | {ratio:.2f} | {numpy_ratio} | {r['target']} | "
              f"{'yes' if met else 'NO'} | {'; '.join(x for x in extra if x)} |")  # fmt: skip


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=float, default=1e6)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--tasks", default="arx,pem,h1,rls")
    args = ap.parse_args(argv)
    n = int(args.samples)
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, numba {numba.__version__}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f}")  # fmt: skip
    print_table(run(args.tasks.split(","), n, args.repeat))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
