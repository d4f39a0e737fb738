"""Traced memory of each command on a 2e6-sample record, and of the shaping spectra (issue 15).

Issue 15: "No estimator, test or plot allocates an array of size (runs x N) or (frequencies x N):
a test with tracemalloc on a 2e6-sample record bounds each command's traced peak." Each command
runs in-process through the command line (:func:`sysdiag.cli.main.run`) after a warm-up on a
short record (imports, compiled kernels, caches), with :mod:`tracemalloc` started just before
it: the traced peak is what the command itself allocated through Python and numpy at its
highest point, the record it reads included.

The bound, :data:`COMMAND_PEAK_BOUND`: six float64 columns of the record's length (96 MB at
N = 2e6): room for the record as read (time, u, y: three columns) and one working copy of it
(three more: a mean-removed copy, a simulated output, residuals), and nothing of size
(runs x N) or (frequencies x N) beside them: a single N x 8 float64 array (128 MB) is a third
over the bound on its own, the 600 x N Monte Carlo null of the CUSUM threshold 9.6 GB, the
2000 x N complex matrix of the shaping spectrum 64 GB. At this length (above
``LONG_RECORD_SAMPLES`` = 1e6) the commands stream the record (diagnose in windows of 2^18
samples): read whole, identify ARX took 144 MB, bode 117 MB and validate 200 MB here.
"""

from __future__ import annotations

import tracemalloc
from importlib import import_module

import numpy as np
import pytest
from scipy import signal

from sysdiag.artifacts.dataset import DatasetWriter
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.cli.main import run
from sysdiag.data import Channel

N = 2_000_000
FLOAT64 = 8
#: Six float64 columns of N (module docstring): 96 MB at N = 2e6.
COMMAND_PEAK_BOUND = 6 * N * FLOAT64
#: The shaping spectra of responses already in memory: two float64 columns of N (the first
#: difference of one response and slack); a (frequencies x N) array of two or more
#: frequencies reaches it (complex: one frequency).
SPECTRA_PEAK_BOUND = 2 * N * FLOAT64
#: The folded-FFT grid spectrum against the direct DTFT sum, relative to the largest value.
SPECTRUM_RTOL = 1e-9
SHORT = 100_000
TS = 1e-3
B_TRUE = [0.0, 0.05, 0.04]
POLE = 0.95 * np.exp(0.2j)
F_TRUE = np.real(np.poly([POLE, np.conj(POLE)]))
BLOCK = 1_000_000
MB = 1e6


def write_record(path, n: int, seed: int) -> None:
    """A SISO record of the second-order plant under white noise, written a slice at a time."""
    rng = np.random.default_rng(seed)
    zi = np.zeros(2)
    with DatasetWriter(
        path,
        [Channel("u", "", "other", "input")],
        [Channel("y", "", "other", "output")],
        TS,
        make_envelope("dataset", seed=seed),
    ) as w:
        for start in range(0, n, BLOCK):
            m = min(BLOCK, n - start)
            u = rng.standard_normal(m)
            x, zi = signal.lfilter(B_TRUE, F_TRUE, u, zi=zi)
            w.append(
                TS * np.arange(start, start + m),
                u[:, None],
                (x + 0.1 * rng.normal(size=m))[:, None],
            )


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The 2e6 record, two short healthy records and an OE(2,2,1) baseline from the first."""
    folder = tmp_path_factory.mktemp("perf")
    out = {
        "long": folder / "long.h5",
        "short": folder / "short.h5",
        "short_valid": folder / "short_valid.h5",
        "model": folder / "baseline.json",
        "out": folder,
    }
    write_record(out["long"], N, 1)
    write_record(out["short"], SHORT, 2)
    write_record(out["short_valid"], SHORT, 3)
    code = run(["identify", str(out["short"]), "--structure", "oe", "--nb", "2", "--nf", "2",
                "--nk", "1", "-o", str(out["model"]), "-q"])  # fmt: skip
    assert code == 0
    return out


def command(name: str, files: dict, record) -> list[str]:
    """The command line of ``name`` on ``record``."""
    o, model, rec = files["out"], str(files["model"]), str(record)
    return {
        "identify_arx": ["identify", rec, "--structure", "arx", "--na", "10", "--nb", "10",
                         "--nk", "1", "-o", str(o / "arx.json")],
        "bode_data": ["bode", model, "--data", rec, "-o", str(o / "frf.csv")],
        "validate": ["validate", model, rec, "-o", str(o / "validation.json")],
        "diagnose": ["diagnose", "--baseline", model, rec, "-o", str(o / "diagnosis.json")],
    }[name] + ["-q"]  # fmt: skip


def traced_peak(fn) -> tuple[int, object]:
    """(peak traced bytes, result) of ``fn()``, tracing only while it runs."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        result = fn()
        return tracemalloc.get_traced_memory()[1], result
    finally:
        tracemalloc.stop()


#: Exit codes that mean the command ran to the end (1: a verdict of validate/diagnose).
DONE = {"identify_arx": (0,), "bode_data": (0,), "validate": (0, 1), "diagnose": (0, 1)}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(DONE))
def test_a_command_on_a_2e6_record_stays_under_the_bound(files, name):
    assert run(command(name, files, files["short_valid"])) in DONE[name]  # warm-up
    peak, code = traced_peak(lambda: run(command(name, files, files["long"])))
    assert code in DONE[name]
    assert peak < COMMAND_PEAK_BOUND, (
        f"{name}: traced peak {peak / MB:.0f} MB on {N:.0e} samples, bound "
        f"{COMMAND_PEAK_BOUND / MB:.0f} MB ({peak / COMMAND_PEAK_BOUND:.2f}x)"
    )


def _runs(n: int):
    evaluate = import_module("sysdiag.shaping.evaluate")
    rng = np.random.default_rng(4)
    u = np.sign(rng.standard_normal(n))
    y = signal.lfilter(B_TRUE, F_TRUE, u)
    return [evaluate.Run("unshaped", u, y), evaluate.Run("shaped", u, 0.5 * y)]


def test_the_shaping_spectra_of_a_2e6_sample_response_stay_bounded():
    evaluate = import_module("sysdiag.shaping.evaluate")
    runs = _runs(N)
    peak, (f, spectra) = traced_peak(lambda: evaluate.response_spectra(runs, TS))
    assert f.size == evaluate.SPECTRUM_POINTS and len(spectra) == 2
    assert peak < SPECTRA_PEAK_BOUND, f"traced peak {peak / MB:.0f} MB"
    report_f = [31.8, 100.0, 250.0]  # the report frequencies' spectrum: a few, any values
    peak, _ = traced_peak(lambda: evaluate.spectrum(runs[0].y, report_f, TS))
    assert peak < SPECTRA_PEAK_BOUND, f"traced peak {peak / MB:.0f} MB"


def test_the_grid_spectrum_is_the_direct_dtft_sum():
    evaluate = import_module("sysdiag.shaping.evaluate")
    for n in (100, 3999, 4001):
        y = _runs(n)[0].y
        f = np.linspace(0.0, 0.5 / TS, evaluate.SPECTRUM_POINTS + 1)[1:]
        dy = np.diff(y, prepend=0.0)
        direct = np.abs(np.exp(-2j * np.pi * np.outer(f, np.arange(n)) * TS) @ dy)
        for got in (evaluate.response_spectra(_runs(n), TS)[1][0], evaluate.spectrum(y, f, TS)):
            np.testing.assert_allclose(got, direct, rtol=0, atol=SPECTRUM_RTOL * direct.max())
