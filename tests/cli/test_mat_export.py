"""``identify --export model.mat`` of MIMO models, and the .mat read back by every command.

Issue 12, item 5: a 2x2 ARX exported to .mat exited 4 (python-control's tf -> ss needs Slycot
for MIMO). The state space is now sysdiag's own realisation, the .mat carries the model JSON and
its envelope, and ``bode``, ``validate`` and ``diagnose`` take the .mat in place of the .json
with the same results.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.io
import yaml

from sysdiag.artifacts.model_io import read_model, read_model_mat
from sysdiag.frequency.model import model_frequency_response, state_space_response

EXIT_USAGE = 2
#: The exported A, B, C, D and num/den reproduce the model's frequency response to rounding.
RESPONSE_RTOL = 1e-10
#: num/den of a state-space model come from scipy's ss2tf: the polynomial form of lightly damped
#: poles near z = 1 loses digits at low frequency (1.5e-9 observed for the chain's n4sid model).
SS_TF_RTOL = 1e-7
#: Parameters read back from the .mat equal those of the model JSON (both rounded alike).
PARAM_RTOL = 1e-10
TS = 0.02
#: Two unit masses in a chain, a force at each, both displacements measured (2 x 2).
CHAIN_A = [[0, 0, 1, 0], [0, 0, 0, 1], [-200, 100, -1, 0.5], [100, -100, 0.5, -0.5]]
STRUCTURES = {
    "arx": ["--structure", "arx", "--na", "4", "--nb", "4", "--nk", "1"],
    "n4sid": ["--structure", "n4sid", "--set", "identify.order=4"],
}


@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    """(folder, config, estimation data, validation data, {structure: (json, mat)})."""
    from sysdiag.cli.main import run

    cfg = {
        "schema_version": 1,
        "system": {
            "name": "chain",
            "ts": TS,
            "inputs": [{"name": f"f{i}", "unit": "N", "quantity": "force"} for i in (1, 2)],
            "outputs": [{"name": f"x{i}", "unit": "m", "quantity": "displacement"} for i in (1, 2)],
        },
        "acquire": {
            "source": "simulate",
            "duration": 60,
            "seed": 3,
            "excitation": [{"type": "gaussian", "amplitude": 1.0}] * 2,
            "plant": {
                "type": "ss",
                "A": CHAIN_A,
                "B": [[0, 0], [0, 0], [1, 0], [0, 1]],
                "C": [[1, 0, 0, 0], [0, 1, 0, 0]],
            },
            "noise": {"snr_db": 30.0},
        },
    }
    folder = tmp_path_factory.mktemp("chain")
    config = folder / "chain.yaml"
    config.write_text(yaml.safe_dump(cfg))
    data, val = folder / "d.h5", folder / "v.h5"
    assert run(["acquire", "-c", str(config), "-o", str(data), "-q"]) == 0
    assert run(["acquire", "-c", str(config), "--set", "acquire.seed=4", "-o", str(val), "-q"]) == 0
    models = {}
    for name, args in STRUCTURES.items():
        out, mat = folder / f"{name}.json", folder / f"{name}.mat"
        code = run(
            ["identify", str(data), "-c", str(config), *args, "-o", str(out)]
            + ["--export", str(mat), "-q"]
        )
        assert code == 0, name
        models[name] = (out, mat)
    return folder, config, data, val, models


def _rel(got: np.ndarray, want: np.ndarray) -> float:
    return float(np.max(np.abs(got - want) / np.abs(want)))


@pytest.mark.parametrize("structure", sorted(STRUCTURES))
def test_mimo_export_reproduces_the_model(chain, structure):
    out, mat = chain[4][structure]
    model, envelope = read_model(out)
    assert (model.n_outputs, model.n_inputs) == (2, 2)
    content = scipy.io.loadmat(mat)
    freq = np.geomspace(0.01, 0.5 / TS, 200)
    z = np.exp(2j * np.pi * freq * TS)
    want = model_frequency_response(model, freq, band=None).response
    g = state_space_response(content["A"], content["B"], content["C"], content["D"], z)
    assert _rel(g, want) < RESPONSE_RTOL
    tf_rtol = RESPONSE_RTOL if model.poly is not None else SS_TF_RTOL
    for i in range(2):
        for j in range(2):
            num, den = content["num"][i, j].ravel(), content["den"][i, j].ravel()
            assert _rel(np.polyval(num, z) / np.polyval(den, z), want[:, i, j]) < tf_rtol
    assert content["Ts"].item() == pytest.approx(TS, rel=0, abs=0)
    assert [c[0].item() for c in content["InputName"]] == ["f1", "f2"]
    assert [c[0].item() for c in content["OutputUnit"]] == ["m", "m"]
    assert content["NoiseVariance"].shape == (2, 2)
    back, back_envelope = read_model_mat(mat)
    assert back_envelope == envelope
    np.testing.assert_allclose(back.parameter_vector(), model.parameter_vector(), rtol=PARAM_RTOL)
    np.testing.assert_allclose(back.noise_variance, model.noise_variance, rtol=PARAM_RTOL)
    if model.ss is not None:
        for name in "ABCDK":
            np.testing.assert_allclose(
                getattr(back.ss, name), getattr(model.ss, name), rtol=PARAM_RTOL
            )


def test_mimo_export_is_byte_identical_across_runs(sysdiag, chain, tmp_path):
    _, config, data, _, models = chain
    again = tmp_path / "arx.mat"
    r = sysdiag(
        "identify",
        data,
        "-c",
        config,
        *STRUCTURES["arx"],
        "-o",
        tmp_path / "arx.json",
        "--export",
        again,
        "-q",
    )
    assert r.code == 0, r.err
    assert again.read_bytes() == models["arx"][1].read_bytes()


def _without_model_file(payload: dict) -> dict:
    """The artifact's content less what names the model file (its name and hash)."""
    payload = dict(payload)
    env = dict(payload["envelope"])
    env["inputs"] = [i for i in env["inputs"] if not i["path"].startswith("arx.")]
    payload["envelope"] = env
    payload.pop("model_path", None)
    return payload


def test_bode_validate_diagnose_take_the_mat_like_the_json(sysdiag, chain, tmp_path):
    _, config, _, val, models = chain
    results = {}
    for kind, model in zip(("json", "mat"), models["arx"], strict=True):
        frf, vout, dout = (
            tmp_path / f"frf_{kind}.csv",
            tmp_path / f"v_{kind}.json",
            tmp_path / f"d_{kind}.json",
        )
        codes = [
            sysdiag("bode", model, "-o", frf, "-q").code,
            sysdiag("validate", model, val, "-c", config, "-o", vout, "-q").code,
            sysdiag("diagnose", "--baseline", model, val, "-c", config, "-o", dout, "-q").code,
        ]
        frf_rows = [line for line in frf.read_text().splitlines() if not line.startswith("#")]
        results[kind] = (
            codes,
            frf_rows,
            _without_model_file(json.loads(vout.read_text())),
            _without_model_file(json.loads(dout.read_text())),
        )
    # bode 0; validate and diagnose may judge the biased ARX (exit 1), the same either way
    assert results["mat"][0][0] == 0 and results["mat"][0] == results["json"][0]
    assert results["mat"][1] == results["json"][1]
    assert results["mat"][2] == results["json"][2]
    assert results["mat"][3] == results["json"][3]


def test_a_mat_not_written_by_sysdiag_is_refused_in_one_line(sysdiag, tmp_path):
    foreign = tmp_path / "plant.mat"
    scipy.io.savemat(foreign, {"A": np.eye(2), "B": np.ones((2, 1)), "Ts": TS})
    r = sysdiag("bode", foreign, "-o", tmp_path / "frf.csv")
    assert r.code == EXIT_USAGE and len(r.err_lines) == 1
    assert "needs the model JSON written by sysdiag identify" in r.err
    assert not Path(tmp_path / "frf.csv").exists()
