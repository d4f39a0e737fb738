"""``sysdiag identify`` through the command line: artifact content, exports, bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from sysdiag.artifacts.model_io import read_model

EXIT_USAGE, EXIT_ESTIMATION = 2, 3
TRMS_A = [1.0, -3.0077, 3.5001, -1.8096, 0.3407]
POLE_TOL = 0.01  # noise-free ARX on an ARX plant: poles essentially exact
TRACK_TOL = 0.01  # recursive OE natural frequency within 1 % in the second half at 40 dB


@pytest.fixture
def trms_clean(sysdiag, configs_dir, tmp_path):
    path = tmp_path / "trms.h5"
    r = sysdiag(
        "acquire",
        "-c",
        configs_dir / "trms.yaml",
        "-e",
        "estimation",
        "--set",
        "acquire.noise=null",
        "-o",
        path,
        "-q",
    )
    assert r.code == 0, r.err
    return path


def test_arx_on_noise_free_trms_recovers_poles(sysdiag, trms_clean, tmp_path):
    out = tmp_path / "model.json"
    r = sysdiag(
        "identify",
        trms_clean,
        "--structure",
        "arx",
        "--na",
        "4",
        "--nb",
        "4",
        "--nk",
        "1",
        "-o",
        out,
        "--json",
    )
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    poles = np.array([complex(*p) for p in payload["channel_pairs"]["pitch/main_rotor"]["poles"]])
    truth = np.roots(TRMS_A)
    assert max(min(abs(p - truth)) for p in poles) < POLE_TOL
    model, envelope = read_model(out)
    assert envelope["kind"] == "model" and model.structure == "arx"
    assert envelope["inputs"][0]["path"].endswith("trms.h5")
    assert envelope["config"]["identify"]["na"] == 4
    ctrl = model.to_control()
    assert ctrl.dt == pytest.approx(0.2)
    np.testing.assert_allclose(np.sort_complex(ctrl.poles()), np.sort_complex(poles), atol=1e-9)


def test_model_json_is_byte_identical_across_runs(sysdiag, trms_clean, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for out in (a, b):
        r = sysdiag("identify", trms_clean, "--na", "2", "--nb", "2", "--nk", "1", "-o", out, "-q")
        assert r.code == 0, r.err
    assert a.read_bytes() == b.read_bytes()


def test_export_mat(sysdiag, trms_clean, tmp_path):
    out, mat = tmp_path / "m.json", tmp_path / "m.mat"
    r = sysdiag(
        "identify",
        trms_clean,
        "--na",
        "4",
        "--nb",
        "4",
        "--nk",
        "1",
        "-o",
        out,
        "--export",
        mat,
        "-q",
    )
    assert r.code == 0, r.err
    content = scipy.io.loadmat(mat)
    model, _ = read_model(out)
    num, den = model.transfer(0, 0)
    np.testing.assert_allclose(content["den"][0, 0].ravel(), den, rtol=1e-12)
    np.testing.assert_allclose(content["num"][0, 0].ravel(), num, rtol=1e-12)
    assert content["Ts"].item() == pytest.approx(0.2)
    eig = np.linalg.eigvals(content["A"])
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(np.roots(den)), atol=1e-8)


def test_model_given_as_dataset_is_refused_by_kind(sysdiag, trms_clean, tmp_path):
    out = tmp_path / "m.json"
    assert sysdiag("identify", trms_clean, "-o", out, "-q").code == 0
    r = sysdiag("identify", out, "-o", tmp_path / "m2.json")
    assert r.code == EXIT_USAGE
    assert r.err_lines == [
        f"error: {out}: is a model artifact, expected a dataset "
        "(hint: a dataset comes from `sysdiag acquire`)"
    ]


def test_non_integer_order_is_usage_error(sysdiag, trms_clean, tmp_path):
    r = sysdiag("identify", trms_clean, "--na", "2.5", "-o", tmp_path / "m.json")
    assert r.code == EXIT_USAGE and len(r.err_lines) == 1 and "--na" in r.err
    r = sysdiag("identify", trms_clean, "--set", "identify.na=2.5", "-o", tmp_path / "m.json")
    assert r.code == EXIT_USAGE and "identify.na" in r.err


def test_too_few_samples_is_estimation_error(sysdiag, tmp_path):
    data = tmp_path / "short.csv"
    r = sysdiag("acquire", "--signal", "prbs", "--ts", "0.1", "--duration", "0.8", "-o", data, "-q")
    assert r.code == 0, r.err
    csv = tmp_path / "short_io.csv"
    t = 0.1 * np.arange(8)
    rng = np.random.default_rng(0)
    np.savetxt(
        csv,
        np.column_stack([t, rng.standard_normal(8), rng.standard_normal(8)]),
        delimiter=",",
        header="time_s,u,y",
        comments="",
    )
    ds = tmp_path / "short.h5"
    assert (
        sysdiag("acquire", "--from", csv, "--input", "u", "--output", "y", "-o", ds, "-q").code == 0
    )
    r = sysdiag("identify", ds, "--na", "4", "--nb", "4", "-o", tmp_path / "m.json")
    assert r.code == EXIT_ESTIMATION and len(r.err_lines) == 1
    assert "sample" in r.err
    assert not (tmp_path / "m.json").exists()


def test_constant_input_is_not_persistently_exciting(sysdiag, tmp_path):
    csv = tmp_path / "const.csv"
    n = 200
    t = 0.1 * np.arange(n)
    y = np.random.default_rng(1).standard_normal(n)
    np.savetxt(
        csv, np.column_stack([t, np.ones(n), y]), delimiter=",", header="time_s,u,y", comments=""
    )
    ds = tmp_path / "const.h5"
    r = sysdiag(
        "acquire",
        "--from",
        csv,
        "--input",
        "u",
        "--output",
        "y",
        "--set",
        "acquire.checks.constant=ignore",
        "-o",
        ds,
        "-q",
    )
    assert r.code == 0, r.err
    r = sysdiag("identify", ds, "--na", "2", "--nb", "3", "-o", tmp_path / "m.json")
    assert r.code == EXIT_ESTIMATION and len(r.err_lines) == 1
    assert "persistently exciting" in r.err


def test_dataset_without_output_channel(sysdiag, tmp_path):
    ds = tmp_path / "sig.h5"
    assert (
        sysdiag(
            "acquire", "--signal", "prbs", "--ts", "0.1", "--duration", "20", "-o", ds, "-q"
        ).code
        == 0
    )
    r = sysdiag("identify", ds, "-o", tmp_path / "m.json")
    assert r.code == EXIT_USAGE and "no output channel" in r.err


DRYER = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "daisy_dryer" / "dryer.dat"
DRYER_DELAY = 3  # DaISy/SLICOT: a 3-sample input delay


@pytest.mark.skipif(not DRYER.is_file(), reason="shared data not present")
def test_delay_estimated_on_the_dryer(sysdiag, tmp_path):
    ds = tmp_path / "dryer.h5"
    r = sysdiag(
        "acquire",
        "--from",
        DRYER,
        "--input",
        "0",
        "--output",
        "1",
        "--ts",
        "0.08",
        "--remove-mean",
        "-o",
        ds,
        "-q",
    )
    assert r.code == 0, r.err
    out = tmp_path / "m.json"
    r = sysdiag(
        "identify",
        ds,
        "--structure",
        "arx",
        "--na",
        "3",
        "--nb",
        "3",
        "--estimate-delay",
        "-o",
        out,
        "--json",
    )
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    assert payload["info"]["estimated_delays"] == [DRYER_DELAY]
    assert payload["orders"][0]["nk"] == [DRYER_DELAY]


def test_recursive_trajectory_dataset(sysdiag, configs_dir, tmp_path):
    from sysdiag.artifacts.dataset import read_dataset

    data = tmp_path / "d.h5"
    r = sysdiag(
        "acquire",
        "-c",
        configs_dir / "nozzle-displacement.yaml",
        "-e",
        "estimation",
        "--set",
        "acquire.noise.snr_db=40",
        "-o",
        data,
        "-q",
    )
    assert r.code == 0, r.err
    traj = tmp_path / "traj.h5"
    r = sysdiag(
        "identify",
        data,
        "--structure",
        "rls",
        "--nb",
        "2",
        "--nf",
        "2",
        "--nk",
        "1",
        "--set",
        "identify.rls_method=rpem",
        "--set",
        "identify.forgetting=0.995",
        "--set",
        "identify.na=0",
        "-o",
        tmp_path / "rls.json",
        "--trajectory",
        traj,
        "-q",
    )
    assert r.code == 0, r.err
    t = read_dataset(traj)
    names = [c.name for c in t.outputs]
    assert "wn_hz" in names and t.n_samples == 10000
    wn = t.y[:, names.index("wn_hz")]
    fn_true = np.sqrt(6000.0 / 2.0) / (2 * np.pi)
    assert np.max(np.abs(wn[t.n_samples // 2 :] / fn_true - 1)) < TRACK_TOL
