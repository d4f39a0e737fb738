"""Config precedence, every key the same way: defaults < YAML < the named experiment < ``--set`` <
the command's flags. Checked on the resolved section each artifact records."""

from __future__ import annotations

import json
from pathlib import Path

import h5py

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"


def _acquire_section(sysdiag, out: Path, *args) -> dict:
    r = sysdiag("acquire", "-c", CONFIG, "-o", out, "-q", *args)
    assert r.code == 0, r.err
    with h5py.File(out) as f:
        return json.loads(f.attrs["envelope"])["config"]["acquire"]


def test_seed_and_duration_with_an_experiment(sysdiag, tmp_path):
    exp = ["-e", "validation"]
    base = _acquire_section(sysdiag, tmp_path / "a.h5", *exp)
    assert base["seed"] == 2  # the experiment's seed over the YAML's 1 (configs/nozzle.yaml)
    assert base["duration"] == 20.0
    set_ = _acquire_section(sysdiag, tmp_path / "b.h5", *exp, "--set", "acquire.seed=5")
    assert set_["seed"] == 5
    flag = _acquire_section(
        sysdiag, tmp_path / "c.h5", *exp, "--set", "acquire.seed=5", "--seed", "7",
        "--set", "acquire.duration=3", "--duration", "4",
    )  # fmt: skip
    assert flag["seed"] == 7 and flag["duration"] == 4.0
    with h5py.File(tmp_path / "b.h5") as b, h5py.File(tmp_path / "a.h5") as a:
        assert not (a["y"][:100] == b["y"][:100]).all()  # the seed reached the noise


def test_identify_orders_yaml_set_and_flags(sysdiag, tmp_path):
    data = tmp_path / "d.h5"
    assert sysdiag("acquire", "-c", CONFIG, "-e", "estimation", "-o", data, "-q").code == 0

    def orders(*args) -> dict:
        out = tmp_path / "m.json"
        r = sysdiag("identify", data, "-c", CONFIG, "-o", out, "-q", *args)
        assert r.code == 0, r.err
        return json.loads(out.read_text())["orders"][0]

    yaml_orders = orders()
    assert (yaml_orders["nb"], yaml_orders["nf"]) == ([3], [2])  # configs/nozzle.yaml: OE(3,2,0)
    assert orders("--set", "identify.nf=3")["nf"] == [3]
    assert orders("--set", "identify.nf=3", "--nf", "1")["nf"] == [1]
