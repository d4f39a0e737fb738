"""``identify``: a prediction-error search that did not converge is exit 3, unless allowed.

Issue 11, item 7: a MIMO OE that reached max_iter at a poor fit exited 0 with a warning while
the README says 3. Now the model artifact carries ``converged`` and ``iterations``, an
unconverged estimate is exit 3 (nothing written) unless ``--allow-unconverged``, and the
multi-input output-error start lets such a plant converge to the noise-limited fit.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
EXIT_ESTIMATION = 3
#: Two unit masses in a chain (k1 = k2 = 100 N/m, c1 = c2 = 0.5 N s/m), a force at each mass,
#: both displacements measured: modes at 0.984 and 2.575 Hz.
CHAIN_K, CHAIN_C = (
    np.array([[200.0, -100.0], [-100.0, 100.0]]),
    np.array([[1.0, -0.5], [-0.5, 0.5]]),
)
CHAIN_TS, CHAIN_SNR_DB = 0.02, 30.0
#: An output-error model at the right orders simulates to the noise: fit = 100 (1 - 10^(-SNR/20))
#: = 96.84 % at 30 dB; the estimate may fall this many points below it.
FIT_MARGIN = 0.5
#: Continuous natural frequency and damping ratio of the modes from 5000 samples at 30 dB.
FREQ_REL_TOL, ZETA_REL_TOL = 0.002, 0.05
#: The trms ARMAX of the sample run needs 3 Gauss-Newton iterations: one cannot converge.
TOO_FEW_ITERATIONS = 1
#: The twin rotor's A (configs/trms.yaml, the paper's eq. 11), recovered from noise-free data
#: to rounding.
TRMS_A, EXACT_TOL = [1.0, -3.0077, 3.5001, -1.8096, 0.3407], 1e-9


def _chain_truth() -> tuple[np.ndarray, np.ndarray]:
    """(natural frequencies in Hz, damping ratios) of the chain's two modes, ascending."""
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-CHAIN_K, -CHAIN_C]])
    s = np.linalg.eigvals(a)
    s = np.sort_complex(s[s.imag > 0])
    return np.abs(s) / (2 * np.pi), -s.real / np.abs(s)


@pytest.fixture(scope="module")
def chain_data(tmp_path_factory):
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-CHAIN_K, -CHAIN_C]])
    b = np.vstack([np.zeros((2, 2)), np.eye(2)])
    cfg = {
        "schema_version": 1,
        "system": {
            "name": "chain",
            "ts": CHAIN_TS,
            "inputs": [{"name": f"f{i}", "unit": "N", "quantity": "force"} for i in (1, 2)],
            "outputs": [{"name": f"x{i}", "unit": "m", "quantity": "displacement"} for i in (1, 2)],
        },
        "acquire": {
            "source": "simulate",
            "duration": 100,
            "seed": 3,
            "excitation": [{"type": "gaussian", "amplitude": 1.0}] * 2,
            "plant": {
                "type": "ss",
                "A": a.tolist(),
                "B": b.tolist(),
                "C": np.hstack([np.eye(2), np.zeros((2, 2))]).tolist(),
            },
            "noise": {"snr_db": CHAIN_SNR_DB},
        },
        "identify": {"structure": "oe", "nb": [4, 4], "nf": [4, 4], "nk": [1, 1]},
    }
    tmp = tmp_path_factory.mktemp("chain")
    path = tmp / "chain.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path, tmp


def test_mimo_oe_converges_to_the_noise_limited_fit(sysdiag, chain_data, tmp_path):
    cfg, tmp = chain_data
    data, model = tmp_path / "d.h5", tmp_path / "m.json"
    assert sysdiag("acquire", "-c", cfg, "-o", data, "-q").code == 0
    r = sysdiag("identify", data, "-c", cfg, "-o", model, "-q")
    assert r.code == 0, r.err
    payload = json.loads(model.read_text())
    assert payload["converged"] is True and payload["iterations"] < payload["info"]["max_iter"]
    limit = 100 * (1 - 10 ** (-CHAIN_SNR_DB / 20))
    assert min(payload["fit"]["fit_percent"]) >= limit - FIT_MARGIN, payload["fit"]
    fn, zeta = _chain_truth()
    for pair in payload["channel_pairs"].values():
        z = np.array([complex(*p) for p in pair["poles"]])
        s = np.log(z[z.imag > 0]) / CHAIN_TS
        s = np.sort_complex(s)
        np.testing.assert_allclose(np.abs(s) / (2 * np.pi), fn, rtol=FREQ_REL_TOL)
        np.testing.assert_allclose(-s.real / np.abs(s), zeta, rtol=ZETA_REL_TOL)


@pytest.fixture(scope="module")
def trms_data(tmp_path_factory):
    from sysdiag.cli.main import run

    path = tmp_path_factory.mktemp("trms") / "estimation.h5"
    assert run(["acquire", "-c", str(CONFIGS / "trms.yaml"), "-o", str(path), "-q"]) == 0
    return path


def test_search_stopped_at_max_iter_is_exit_3(sysdiag, trms_data, tmp_path):
    out = tmp_path / "m.json"
    r = sysdiag(
        "identify",
        trms_data,
        "-c",
        CONFIGS / "trms.yaml",
        "--set",
        f"identify.max_iter={TOO_FEW_ITERATIONS}",
        "-o",
        out,
    )
    assert r.code == EXIT_ESTIMATION
    assert len(r.err_lines) == 1 and r.out == ""
    assert "PEM did not converge" in r.err and "max_iter = 1 reached" in r.err
    assert "--allow-unconverged" in r.err
    assert not out.exists()


def test_allow_unconverged_keeps_it_and_says_so(sysdiag, trms_data, tmp_path):
    out = tmp_path / "m.json"
    r = sysdiag(
        "identify",
        trms_data,
        "-c",
        CONFIGS / "trms.yaml",
        "--set",
        f"identify.max_iter={TOO_FEW_ITERATIONS}",
        "--allow-unconverged",
        "-o",
        out,
        "-q",
    )
    assert r.code == 0, r.err
    payload = json.loads(out.read_text())
    assert payload["converged"] is False and payload["iterations"] == TOO_FEW_ITERATIONS
    assert payload["info"]["allowed_unconverged"] is True
    assert payload["envelope"]["config"]["identify"]["allow_unconverged"] is True


@pytest.mark.parametrize(
    ("config", "experiment"),
    [
        ("nozzle.yaml", "estimation"),
        ("nozzle-displacement.yaml", "estimation"),
        ("trms.yaml", None),
    ],
)
def test_sample_run_models_converge(sysdiag, tmp_path, config, experiment):
    data, out = tmp_path / "d.h5", tmp_path / "m.json"
    extra = ["-e", experiment] if experiment else []
    assert sysdiag("acquire", "-c", CONFIGS / config, *extra, "-o", data, "-q").code == 0
    r = sysdiag("identify", data, "-c", CONFIGS / config, "-o", out, "-q")
    assert r.code == 0, r.err
    payload = json.loads(out.read_text())
    assert payload["converged"] is True
    assert payload["iterations"] == payload["info"]["iterations"]


def test_noise_free_data_converge_at_machine_precision(sysdiag, tmp_path):
    """An exact fit stalls at rounding-level loss: that is convergence, not a failure."""
    data, out = tmp_path / "d.h5", tmp_path / "m.json"
    cfg = CONFIGS / "trms.yaml"
    r = sysdiag("acquire", "-c", cfg, "--set", "acquire.noise=null", "-o", data, "-q")
    assert r.code == 0, r.err
    # the record starts at rest: removing its means (the default) would add a transient that
    # no ARMAX of the plant's orders fits exactly, and this test is about the exact fit
    keep_levels = ("--set", "identify.preprocess.remove_mean=false")
    r = sysdiag("identify", data, "-c", cfg, *keep_levels, "-o", out, "-q")
    assert r.code == 0, r.err
    payload = json.loads(out.read_text())
    assert payload["converged"] is True
    np.testing.assert_allclose(payload["polynomial"][0]["A"], TRMS_A, atol=EXACT_TOL)
