"""The nozzle paper's FRF reading through the command line, against the config's truth.

``extract-params`` read fn 8.7063 Hz [8.7061, 8.7065] off the nozzle model against the true
8.7173 Hz (the zero-order hold's half-sample lag moved the phase crossing), and a measured H1
frf's c 11 % high with an interval that excluded the truth. The datasets and models are built
through the CLI (acquire -> identify -> bode) once per module, as the sample run does.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from sysdiag.cli.main import run

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
M, K, C = 2.0, 6000.0, 5.0
TRUTH = {
    "m": M,
    "k": K,
    "c": C,
    "fn_hz": math.sqrt(K / M) / (2 * math.pi),
    "zeta": C / (2 * math.sqrt(K * M)),
}
VARIANTS = {"acceleration": "nozzle.yaml", "displacement": "nozzle-displacement.yaml"}
#: A measured frf's reading (bode's default H1 of one 20 s record): fn, zeta and c within about
#: three of their standard deviations over seeds (0.018 %, 1.9 %, 1.9 %).
MEASURED_TOL = {"fn_hz": 0.001, "zeta": 0.06, "c": 0.06}


def _run_ok(*args) -> None:
    code = run([str(a) for a in args])
    assert code == 0, f"{args}: exit {code}"


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    """``variant -> (config, model.json, frf_data.csv)``."""
    out = {}
    for variant, name in VARIANTS.items():
        tmp, cfg = tmp_path_factory.mktemp(variant), CONFIGS / name
        data, model, frf = tmp / "data.h5", tmp / "model.json", tmp / "frf.csv"
        _run_ok("acquire", "-c", cfg, "-e", "estimation", "-o", data, "-q")
        _run_ok("identify", data, "-c", cfg, "-o", model, "-q")
        _run_ok("bode", model, "-c", cfg, "--data", data, "-o", frf, "-q")
        out[variant] = (cfg, model, tmp / "frf_data.csv")
    return out


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_reading_of_the_model_covers_the_truth(sysdiag, rig, tmp_path, variant):
    cfg, model, _ = rig[variant]
    r = sysdiag("extract-params", model, "-c", cfg, "-o", tmp_path / "p.json", "--json")
    assert r.code == 0, r.err
    reading = json.loads(r.out)["frf_reading"]
    for name, truth in TRUTH.items():
        lo, hi = reading["parameters"][name]["ci95"]
        assert lo <= truth <= hi, (name, reading["parameters"][name])
    assert "continuous equivalent" in reading["readings"]["hold"]


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_reading_of_a_measured_frf_removes_hold_and_leakage(sysdiag, rig, tmp_path, variant):
    cfg, _, frf = rig[variant]
    r = sysdiag("extract-params", frf, "-c", cfg, "-o", tmp_path / "p.json", "--json")
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    for name, tol in MEASURED_TOL.items():
        p = payload["parameters"][name]
        assert abs(p["value"] / TRUTH[name] - 1) < tol, (name, p)
        assert p["ci95"][0] < p["value"] < p["ci95"][1], (name, p)
    fit = payload["frf_reading"]["readings"]["resonance_fit"]
    assert fit["hold"] == "zero-order hold removed" and fit["estimator"].startswith("Welch")
    header = frf.read_text().splitlines()[2]  # bode recorded that the input was held
    assert json.loads(header.split(":", 1)[1])["info"]["zoh_inputs"] is True
