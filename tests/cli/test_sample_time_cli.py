"""Sample time from rounded time stamps (issue 11, item 9): records whose time column keeps ten
significant digits import to the true sample time, so that a model identified on one validates
on another.

At ``ts = 0.0016384 s`` the stamps of a record starting at 0 are exact in ten digits, but those
of a record starting at 5000 s are rounded to 1 us: their steps are 1.638 or 1.639 ms, and the
median step (what the import took before) is 2.4e-4 off the truth, so ``validate`` refused the
second record against a model of the first.
"""

from __future__ import annotations

import numpy as np
import pytest

from sysdiag.acquire.importers import Source
from sysdiag.acquire.timebase import TimeFit, fit_sample_time
from sysdiag.artifacts.dataset import read_dataset
from sysdiag.data import Channel
from sysdiag.plants.simulate import simulate

EXIT_OK = 0
TS = 0.0016384
#: The imported sample time must equal the truth within this (relative).
TS_TRUTH_RTOL = 1e-9
#: What a spreadsheet export keeps.
DIGITS = 10
N_SAMPLES = 12_000
#: (name, start time in s, seed): the train record starts at 0, the test record an hour later.
RECORDS = (("train", 0.0, 1), ("test", 5000.0, 2))
PLANT = {"type": "sdof", "m": 2.0, "k": 6000.0, "c": 5.0, "output": "acceleration"}
FLAGS = ("--input", "force_N", "--output", "accel_m_s2")


def _rounded(t: np.ndarray) -> np.ndarray:
    return np.array([float(f"{v:.{DIGITS}g}") for v in t])


def _write_csv(path, t0: float, seed: int) -> None:
    u = 10.0 * np.random.default_rng(seed).standard_normal(N_SAMPLES)
    y = simulate(PLANT, u, TS, noise={"snr_db": 30.0}, seed=seed + 100).y[:, 0]
    t = t0 + TS * np.arange(N_SAMPLES)
    lines = [
        f"{a:.{DIGITS}g},{b:.{DIGITS}g},{c:.{DIGITS}g}" for a, b, c in zip(t, u, y, strict=True)
    ]
    path.write_text("time_s,force_N,accel_m_s2\n" + "\n".join(lines) + "\n")


def test_streamed_fit_of_rounded_stamps_recovers_the_sample_time():
    t = _rounded(5000.0 + TS * np.arange(N_SAMPLES))
    med = float(np.median(np.diff(t)))
    assert abs(med / TS - 1) > 1e-4  # the median step is one rounded step
    fit = TimeFit()
    for start in range(0, t.size, 777):  # chunks, as an import streams them
        fit.feed(t[start : start + 777])
    slope, intercept = np.polyfit(np.arange(t.size), t, 1)
    assert fit.ts == pytest.approx(slope, rel=1e-12)
    assert fit.t0 == pytest.approx(intercept, abs=1e-9)
    assert fit.ts == pytest.approx(TS, rel=TS_TRUTH_RTOL)
    assert fit_sample_time(t) == pytest.approx(TS, rel=TS_TRUTH_RTOL)
    # a gap (a dropped sample) would bias the slope: the median step is kept
    gap = np.delete(t, 5000)
    assert fit_sample_time(gap) == med


def test_checked_in_memory_source_reports_the_fitted_sample_time():
    from sysdiag.acquire.checks import check_and_repair

    t = _rounded(5000.0 + TS * np.arange(N_SAMPLES))
    x = np.random.default_rng(0).standard_normal((N_SAMPLES, 2))
    src = Source.from_arrays(
        t, x[:, :1], x[:, 1:], [Channel("u", role="input")], [Channel("y")], path="rec"
    )
    src.chunk_size = 1000
    _, report = check_and_repair(src)
    assert report.ts == pytest.approx(TS, rel=TS_TRUTH_RTOL)


def test_rounded_records_import_identify_and_validate(sysdiag, tmp_path):
    paths = {}
    for name, t0, seed in RECORDS:
        csv, h5 = tmp_path / f"{name}.csv", tmp_path / f"{name}.h5"
        _write_csv(csv, t0, seed)
        r = sysdiag("acquire", "--from", csv, *FLAGS, "-o", h5, "-q")
        assert r.code == EXIT_OK, r.err
        data = read_dataset(h5)
        assert data.ts == pytest.approx(TS, rel=TS_TRUTH_RTOL), (name, data.ts)
        assert data.t0 == pytest.approx(t0)
        paths[name] = h5
    model = tmp_path / "model.json"
    oe = ("--structure", "oe", "--nb", "3", "--nf", "2", "--nk", "0")
    r = sysdiag("identify", paths["train"], *oe, "-o", model, "-q")
    assert r.code == EXIT_OK, r.err
    r = sysdiag("validate", model, paths["test"], paths["train"], "-o", tmp_path / "v.json", "-q")
    assert r.code == EXIT_OK, r.err
