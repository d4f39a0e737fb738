"""``bode`` draws confidence bands on subspace models (issue 14, item 6), through the command line.

``identify --structure n4sid`` (or moesp) writes the residual-bootstrap covariance into the model;
``bode`` then gives a delta band by default and a Monte Carlo band on request. The truth for the
band's width is the nozzle plant's own identification spread: 20 records of the estimation
experiment with other noise seeds, each identified, give the standard deviation of the peak
magnitude, which the bode band of one model must match within a factor.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sysdiag.artifacts.frf_io import read_frf
from sysdiag.artifacts.model_io import read_model
from sysdiag.model.ss_parameters import ss_parameter_count

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
CFG = str(CONFIGS / "nozzle.yaml")
#: Replicates asked of the bootstrap in these tests (the default is 100).
REPLICATES = 40
#: bode's band (std of |G| at the mode) over the spread of 12 re-identified records: a loose
#: factor, 12 records and 40 replicates each estimate a standard deviation to about 20 %.
N_RECORDS = 12
STD_FACTOR = 2.0
#: Above this frequency the accelerance is well determined and the band's limits are finite.
BAND_FINITE_ABOVE_HZ = 2.0


@pytest.fixture(scope="module")
def n4sid_model(tmp_path_factory):
    from sysdiag.cli.main import run

    tmp = tmp_path_factory.mktemp("ss_band")
    data, model = tmp / "data.h5", tmp / "model.json"
    assert run(["acquire", "-c", CFG, "-e", "estimation", "-o", str(data), "-q"]) == 0
    args = ["identify", str(data), "-c", CFG, "--structure", "n4sid", "-o", str(model), "-q"]
    assert run([*args, "--set", f"identify.bootstrap={REPLICATES}"]) == 0
    return data, model


def test_model_artifact_carries_the_bootstrap_covariance(n4sid_model):
    _, path = n4sid_model
    model, _ = read_model(path)
    ss = model.ss
    d = ss_parameter_count(ss.A.shape[0], ss.B.shape[1], ss.C.shape[0])
    assert model.covariance.shape == (d, d)
    assert np.all(np.diag(model.covariance) >= 0)
    info = json.loads(Path(path).read_text())["info"]["covariance"]
    assert info["replicates"] == REPLICATES and info["succeeded"] == REPLICATES
    assert info["seed"] == 0 and "bootstrap" in info["method"]


@pytest.mark.parametrize("band", ["auto", "montecarlo"])
def test_bode_draws_a_band_on_an_n4sid_model(sysdiag, n4sid_model, tmp_path, band):
    _, model = n4sid_model
    out = tmp_path / "frf.csv"
    r = sysdiag("bode", model, "-o", out, "--confidence-band", band)
    assert r.code == 0, r.err
    fr, _ = read_frf(out)
    assert fr.has_band and fr.band_method == ("delta" if band == "auto" else "montecarlo")
    low, high, mag = fr.mag_db_low[:, 0, 0], fr.mag_db_high[:, 0, 0], fr.magnitude_db()[:, 0, 0]
    assert np.all(low < mag) and np.all(mag < high)
    # an accelerance vanishes at DC: there the band may reach |G| = 0 (-inf dB), not above it
    above = fr.freq_hz > BAND_FINITE_ABOVE_HZ
    assert np.all(np.isfinite(low[above])) and np.all(np.isfinite(high))
    label = "delta 95 %" if band == "auto" else "montecarlo 95 %"
    assert label in r.out


def test_no_bootstrap_no_band(sysdiag, n4sid_model, tmp_path):
    data, _ = n4sid_model
    model = tmp_path / "m.json"
    r = sysdiag(
        "identify", data, "-c", CFG, "--structure", "moesp", "-o", model, "-q",
        "--set", "identify.bootstrap=0",
    )  # fmt: skip
    assert r.code == 0, r.err
    assert read_model(model)[0].covariance is None
    r = sysdiag("bode", model, "-o", tmp_path / "f.csv")
    assert r.code == 0 and not read_frf(tmp_path / "f.csv")[0].has_band
    r = sysdiag("bode", model, "-o", tmp_path / "g.csv", "--confidence-band", "delta")
    assert r.code == 3 and "no parameter covariance" in r.err


@pytest.mark.slow
def test_band_width_matches_the_spread_of_re_identified_records(sysdiag, n4sid_model, tmp_path):
    """The band's std of |G| at the mode against 12 records with other noise seeds."""
    _, model = n4sid_model
    r = sysdiag("bode", model, "-o", tmp_path / "f.csv", "--json")
    fr, _ = read_frf(tmp_path / "f.csv")
    k = int(np.argmax(np.abs(fr.response[:, 0, 0])))
    band_std = fr.std_mag[k, 0, 0]
    peaks = []
    for seed in range(N_RECORDS):
        data, m = tmp_path / f"d{seed}.h5", tmp_path / f"m{seed}.json"
        assert sysdiag(
            "acquire", "-c", CFG, "-o", data, "-q", "--set", f"acquire.seed={seed + 10}",
        ).code == 0  # fmt: skip
        assert sysdiag(
            "identify", data, "-c", CFG, "--structure", "n4sid", "-o", m, "-q",
            "--set", "identify.bootstrap=0",
        ).code == 0  # fmt: skip
        g = read_model(m)[0]
        from sysdiag.frequency.model import model_frequency_response

        peaks.append(
            abs(model_frequency_response(g, fr.freq_hz[k : k + 1], band=None).response[0, 0, 0])
        )
    spread = float(np.std(peaks, ddof=1))
    assert spread / STD_FACTOR < band_std < spread * STD_FACTOR, (band_std, spread)
    assert r.code == 0
