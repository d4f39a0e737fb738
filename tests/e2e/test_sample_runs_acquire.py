"""End to end: the sample runs' acquire step through the command line, checked against
python-control simulations of the same plants on the recorded inputs."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from sysdiag.artifacts.dataset import read_dataset
from sysdiag.cli.main import run

SIM_RTOL = 1e-10  # ZOH simulation vs python-control, relative to the output's peak
SIM_RTOL_DISCRETE = 1e-12  # discrete polynomial model vs python-control
SNR_TOL_DB = 1e-6
INDEPENDENCE_TOL = 0.05  # |corr| of 10000 independent samples: std 0.01
M, K, C = 2.0, 6000.0, 5.0
TRMS_NUM = [0.0097, -0.0086, 0.006, 0.0284]
TRMS_DEN = [1.0, -3.0077, 3.5001, -1.8096, 0.3407]


def _acquire(capsys, *args):
    capsys.readouterr()
    code = run(["acquire", *map(str, args), "--json"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert captured.err == ""  # no progress bar or log when stderr is not a terminal
    return json.loads(captured.out)


def _control_sdof(u, ts, numerator):
    sys_d = control.c2d(control.tf(numerator, [M, C, K]), ts, "zoh")
    t = ts * np.arange(len(u))
    return control.forced_response(sys_d, t, u).outputs


@pytest.mark.parametrize(
    ("config", "numerator"),
    [("nozzle.yaml", [1.0, 0.0, 0.0]), ("nozzle-displacement.yaml", [1.0])],
)
def test_nozzle_noise_free_matches_python_control(capsys, tmp_path, configs_dir, config, numerator):
    out = tmp_path / "data.h5"
    payload = _acquire(
        capsys,
        "-c",
        configs_dir / config,
        "-e",
        "estimation",
        "--set",
        "acquire.noise=null",
        "-o",
        out,
    )
    assert payload["n_samples"] == 10000 and payload["ts"] == 0.002
    data = read_dataset(out)
    expected = _control_sdof(data.u[:, 0], data.ts, numerator)
    err = np.max(np.abs(data.y[:, 0] - expected)) / np.max(np.abs(expected))
    assert err < SIM_RTOL


def test_nozzle_noise_has_the_configured_snr(capsys, tmp_path, configs_dir):
    out = tmp_path / "data.csv"
    _acquire(capsys, "-c", configs_dir / "nozzle.yaml", "-e", "estimation", "-o", out)
    data = read_dataset(out)
    clean = _control_sdof(data.u[:, 0], data.ts, [1.0, 0.0, 0.0])
    noise = data.y[:, 0] - clean
    snr = 10 * np.log10(np.var(clean) / np.var(noise))
    assert snr == pytest.approx(30.0, abs=SNR_TOL_DB)
    assert data.outputs[0].column == "accel_m_s2" and data.inputs[0].column == "force_N"


def test_trms_estimation_record(capsys, tmp_path, configs_dir):
    out = tmp_path / "est.h5"
    payload = _acquire(
        capsys,
        "-c",
        configs_dir / "trms.yaml",
        "-e",
        "estimation",
        "--set",
        "acquire.noise=null",
        "-o",
        out,
    )
    assert payload["n_samples"] == 300
    data = read_dataset(out)
    assert set(np.unique(data.u[:, 0])) == {-0.2, 0.2}
    t = data.ts * np.arange(data.n_samples)
    expected = control.forced_response(control.tf(TRMS_NUM, TRMS_DEN, 0.2), t, data.u[:, 0])
    err = np.max(np.abs(data.y[:, 0] - expected.outputs)) / np.max(np.abs(expected.outputs))
    assert err < SIM_RTOL_DISCRETE


def test_trms_validation_inputs(capsys, tmp_path, configs_dir):
    m3211 = tmp_path / "v3211.h5"
    doublet = tmp_path / "vdoublet.h5"
    _acquire(capsys, "-c", configs_dir / "trms.yaml", "-e", "validation_3211", "-o", m3211)
    _acquire(capsys, "-c", configs_dir / "trms.yaml", "-e", "validation_doublet", "-o", doublet)
    u = read_dataset(m3211).u[:, 0]
    start, clock = 10, 5  # 2 s start and 1 s clock at 0.2 s
    expected = np.zeros_like(u)
    for level, (a, b) in zip([0.2, -0.2, 0.2, -0.2], [(0, 3), (3, 5), (5, 6), (6, 7)], strict=True):
        expected[start + a * clock : start + b * clock] = level
    assert np.array_equal(u, expected)
    ud = read_dataset(doublet).u[:, 0]
    assert ud[10:20].tolist() == [0.2] * 10 and ud[20:30].tolist() == [-0.2] * 10
    assert np.count_nonzero(ud) == 20


def test_same_config_gives_byte_identical_csv(capsys, tmp_path, configs_dir):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    _acquire(capsys, "-c", configs_dir / "trms.yaml", "-e", "estimation", "-o", a)
    _acquire(capsys, "-c", configs_dir / "trms.yaml", "-e", "estimation", "-o", b)
    assert a.read_bytes() == b.read_bytes()


def test_envelope_records_config_and_seed(capsys, tmp_path, configs_dir):
    from sysdiag.artifacts.dataset import DatasetReader

    out = tmp_path / "d.h5"
    _acquire(capsys, "-c", configs_dir / "nozzle.yaml", "-e", "validation", "-o", out)
    env = DatasetReader(out).envelope
    assert env["kind"] == "dataset" and env["seed"] == 2
    assert env["config"]["experiment"] == "validation"
    assert env["config"]["acquire"]["plant"] == {
        "type": "sdof",
        "m": 2.0,
        "k": 6000.0,
        "c": 5.0,
        "output": "acceleration",
    }
    assert env["inputs"][0]["path"].endswith("nozzle.yaml") and env["inputs"][0]["sha256"]


@pytest.mark.parametrize("suffix", [".csv", ".h5"])
def test_signal_only_prbs(capsys, tmp_path, suffix):
    out = tmp_path / f"prbs{suffix}"
    payload = _acquire(
        capsys,
        "--signal",
        "prbs",
        "--ts",
        "0.01",
        "--duration",
        "10.23",
        "--set",
        "acquire.excitation.0.order=10",
        "--set",
        "acquire.excitation.0.amplitude=0.5",
        "-o",
        out,
    )
    u = read_dataset(out).u[:, 0]
    assert payload["n_samples"] == 1023 and payload["outputs"] == []
    assert set(np.unique(u)) == {-0.5, 0.5}
    assert payload["summary"]["signals"][0]["pe_order"] == 100


def test_noise_is_independent_of_the_input(capsys, tmp_path, configs_dir):
    """The excitation and the noise are separate random streams of the run's seed."""
    out = tmp_path / "data.h5"
    _acquire(capsys, "-c", configs_dir / "nozzle-displacement.yaml", "-e", "estimation", "-o", out)
    data = read_dataset(out)
    clean = _control_sdof(data.u[:, 0], data.ts, [1.0])
    noise = data.y[:, 0] - clean
    corr = np.corrcoef(noise, data.u[:, 0])[0, 1]
    assert abs(corr) < INDEPENDENCE_TOL
