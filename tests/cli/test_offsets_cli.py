"""Offsets through the command line on real data: the DaISy dryer (input mean 5.0, output mean
4.9), trained on its first half and tested on its second.

Measured (OE nb=2 nf=2 nk=3, free-run RMS on the test half from a zero initial state after the
transient): 0.1186 with the default mean removal, 0.1575 without it; with each test record's
own means removed (``--offsets record``, which uses the test data's levels) 0.068.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from sysdiag.artifacts.dataset import read_dataset, write_dataset
from sysdiag.artifacts.envelope import make_envelope

DRYER = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "daisy_dryer" / "dryer.dat"
EXIT_OK, EXIT_FAIL = 0, 1
OE_FLAGS = ("--structure", "oe", "--nb", "2", "--nf", "2", "--nk", "3")
#: The benchmark RMS with mean removal must be at least this much below the one without.
MIN_IMPROVEMENT = 0.2
#: Measured benchmark RMS with the default mean removal (0.1186), and its tolerance.
DEFAULT_RMS, RMS_TOL = 0.1186, 0.005

pytestmark = pytest.mark.skipif(not DRYER.is_file(), reason="the shared DaISy data are missing")


@pytest.fixture(scope="module")
def halves(tmp_path_factory):
    from sysdiag.cli.main import run

    d = tmp_path_factory.mktemp("dryer")
    args = ["acquire", "--from", str(DRYER), "--input", "0", "--output", "1", "--ts", "0.08"]
    assert run([*args, "-o", str(d / "dryer.h5"), "-q"]) == EXIT_OK
    data = read_dataset(d / "dryer.h5")
    half = data.n_samples // 2
    write_dataset(d / "train.h5", data.select(0, half), make_envelope("dataset"))
    write_dataset(d / "test.h5", data.select(half, data.n_samples), make_envelope("dataset"))
    return d


def _identify(sysdiag, d, name, *extra):
    model = d / f"{name}.json"
    r = sysdiag("identify", d / "train.h5", *OE_FLAGS, *extra, "-o", model, "-q")
    assert r.code == EXIT_OK, r.err  # an unconverged OE would be exit 3
    return model


def _validate(sysdiag, d, model, name, *extra):
    out = d / f"{name}.json"
    r = sysdiag("validate", model, d / "test.h5", *extra, "-o", out)
    assert r.code in (EXIT_OK, EXIT_FAIL), r.err  # the dryer's OE residuals are not white
    return r, json.loads(out.read_text())


def test_dryer_oe_converges_and_mean_removal_improves_the_free_run(sysdiag, halves):
    d = halves
    model = json.loads(_identify(sysdiag, d, "oe").read_text())
    assert model["converged"] is True
    assert model["offsets"]["u"][0] == pytest.approx(read_dataset(d / "train.h5").u.mean())
    assert model["offsets"]["y"][0] == pytest.approx(read_dataset(d / "train.h5").y.mean())
    raw = _identify(sysdiag, d, "oe_raw", "--set", "identify.preprocess.remove_mean=false")
    r, with_means = _validate(sysdiag, d, d / "oe.json", "v")
    _, without = _validate(sysdiag, d, raw, "v_raw")
    bench = with_means["datasets"][0]["fit"]["benchmark"]["rms_simulation"][0]
    bench_raw = without["datasets"][0]["fit"]["benchmark"]["rms_simulation"][0]
    assert bench == pytest.approx(DEFAULT_RMS, abs=RMS_TOL)
    assert bench < (1 - MIN_IMPROVEMENT) * bench_raw
    assert with_means["offsets"]["mode"] == "model"
    assert json.loads(raw.read_text())["offsets"] == {"u": [0.0], "y": [0.0]}
    # Both figures are labelled, in the table and in the artifact.
    assert "(x0 fitted)" in r.out and "(benchmark)" in r.out
    fit = with_means["datasets"][0]["fit"]
    assert fit["simulation_label"] == "initial state estimated from the output"
    assert fit["benchmark"]["label"].startswith("benchmark: zero initial state")
    assert with_means["tests"]["fit"]["benchmark"]["rms_simulation"]["test"] == [bench]


def test_validate_offsets_record_removes_each_records_means(sysdiag, halves):
    d = halves
    model = d / "oe.json" if (d / "oe.json").is_file() else _identify(sysdiag, d, "oe")
    _, payload = _validate(sysdiag, d, model, "v_rec", "--offsets", "record")
    assert payload["offsets"]["mode"] == "record"
    test = read_dataset(d / "test.h5")
    removed = payload["offsets"]["record_means_removed"]["test"]
    assert removed["y"][0] == pytest.approx(test.y.mean())
    assert payload["envelope"]["config"]["validate"]["offsets"] == "record"


def test_diagnose_has_the_offsets_option(sysdiag):
    r = sysdiag("diagnose", "--help")
    assert r.code == EXIT_OK and "--offsets" in r.out and "model|record|none" in r.out
