"""``bode --data`` then ``extract-params --template lscf`` on data estimates (issue 11, item 5),
against the simulated plants' modes.

Measured (acquire -> identify -> bode with defaults -> extract-params):

* the nozzle (configs/nozzle.yaml): zeta 0.02232 (truth 0.02282, -2.2 %), fn 8.7176 Hz (truth
  8.7173); the old code gave zeta 0.0263 (+15 %) on its 0.225 Hz H1;
* a 2x2 spring-mass chain (1.324 / 2.139 Hz, zeta 0.02 / 0.03, forces on both masses, both
  displacements at 30 dB SNR, 180 s at 20 Hz, n4sid model of order 4): over 8 seeds both modes
  within 0.5 % and 10 % for all 8 (damping within 4 %), the old code for 2 (mode 1's damping
  +8 to +22 %). Over 8 seeds of 120 s: 7 of 8, old 0 of 8; of 300 s: 8 of 8, old 7 of 8.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from sysdiag.cli.main import run

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
FREQ_REL = 0.005
DAMPING_REL = 0.10
NOZZLE_FN = np.sqrt(6000.0 / 2.0) / (2 * np.pi)
NOZZLE_ZETA = 5.0 / (2 * np.sqrt(6000.0 * 2.0))
CHAIN_MODES = ((1.324, 0.02), (2.139, 0.03))
CHAIN_TS, CHAIN_DURATION, CHAIN_SEED = 0.05, 180, 3


def _run_ok(*args) -> None:
    code = run([str(a) for a in args])
    assert code == 0, f"{args}: exit {code}"


def _lscf_modes(tmp: Path, cfg: Path, *extra) -> list[tuple[float, float]]:
    """acquire -> identify -> bode (defaults) -> extract-params lscf: the selected modes."""
    data, model = tmp / "data.h5", tmp / "model.json"
    _run_ok("acquire", "-c", cfg, "-e", "estimation", "-o", data, "-q")
    _run_ok("identify", data, "-c", cfg, "-o", model, "-q")
    _run_ok("bode", model, "--data", data, "-c", cfg, "-o", tmp / "frf.csv", "-q")
    out = tmp / "lscf.json"
    _run_ok("extract-params", tmp / "frf_data.csv", "-c", cfg, "--template", "lscf", *extra,
            "-o", out, "-q")  # fmt: skip
    selected = json.loads(out.read_text())["lscf"]["selected"]
    return [(m["freq_hz"], m["damping_ratio"]) for m in selected]


def _assert_found(modes, truth) -> None:
    for fn, zeta in truth:
        hits = [
            (f, z)
            for f, z in modes
            if abs(f / fn - 1) <= FREQ_REL and abs(z / zeta - 1) <= DAMPING_REL
        ]
        assert hits, (fn, zeta, modes)


def _chain_config(path: Path) -> Path:
    """Unit masses between walls on springs k - k2 - k and dashpots c - c2 - c, tuned to the
    chain's modes; forces on both masses, both displacements measured."""
    (f1, z1), (f2, z2) = CHAIN_MODES
    w1, w2 = 2 * np.pi * f1, 2 * np.pi * f2
    k, k2 = w1**2, (w2**2 - w1**2) / 2
    c, c2 = 2 * z1 * w1, (2 * z2 * w2 - 2 * z1 * w1) / 2
    a = np.block(
        [
            [np.zeros((2, 2)), np.eye(2)],
            [-np.array([[k + k2, -k2], [-k2, k2 + k]]), -np.array([[c + c2, -c2], [-c2, c2 + c]])],
        ]
    )
    b = np.vstack([np.zeros((2, 2)), np.eye(2)])
    cm = np.hstack([np.eye(2), np.zeros((2, 2))])
    force = {"unit": "N", "quantity": "force"}
    disp = {"unit": "m", "quantity": "displacement"}
    cfg = {
        "schema_version": 1,
        "system": {
            "name": "chain2",
            "ts": CHAIN_TS,
            "inputs": [{"name": "f1", **force}, {"name": "f2", **force}],
            "outputs": [{"name": "x1", **disp}, {"name": "x2", **disp}],
        },
        "acquire": {
            "source": "simulate",
            "duration": CHAIN_DURATION,
            "seed": CHAIN_SEED,
            "excitation": {"type": "gaussian", "amplitude": 1.0},
            "plant": {"type": "ss", "A": a.tolist(), "B": b.tolist(), "C": cm.tolist()},
            "noise": {"snr_db": 30},
            "experiments": {"estimation": {"seed": CHAIN_SEED}},
        },
        "identify": {"structure": "n4sid", "order": 4},
        "extract_params": {"band_hz": [0.3, 6.0]},
    }
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return path


def test_lscf_on_the_nozzle_h1_recovers_zeta(tmp_path):
    modes = _lscf_modes(tmp_path, CONFIGS / "nozzle.yaml")
    assert len(modes) == 1
    _assert_found(modes, [(NOZZLE_FN, NOZZLE_ZETA)])


def test_lscf_finds_both_modes_of_a_2x2_chain(tmp_path):
    modes = _lscf_modes(tmp_path, _chain_config(tmp_path / "chain2.yaml"))
    _assert_found(modes, CHAIN_MODES)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(8))
def test_lscf_finds_both_modes_of_a_2x2_chain_over_seeds(tmp_path, seed):
    cfg = _chain_config(tmp_path / "chain2.yaml")
    text = yaml.safe_load(cfg.read_text())
    text["acquire"]["experiments"]["estimation"]["seed"] = 100 + seed
    cfg.write_text(yaml.safe_dump(text, sort_keys=False))
    _assert_found(_lscf_modes(tmp_path, cfg), CHAIN_MODES)
