"""Config precedence, every key the same way: defaults < YAML < the named experiment < ``--set`` <
the command's flags. Checked on the resolved section each artifact records."""

from __future__ import annotations

import json
from pathlib import Path

import h5py
import pytest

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


# --- one key per section: YAML < --set < flag ---------------------------------------------------

#: (section, key, YAML value, --set value, flag, flag value): a key of every section that has a
#: flag, with three distinct values so that the winner shows in the recorded config.
SECTION_KEYS = [
    ("bode", "nperseg", 600, 700, "--nperseg", 800),
    ("extract_params", "method", "model", "both", "--method", "frf-reading"),
    ("validate", "max_lag", 15, 20, "--max-lag", 25),
    ("diagnose", "false_alarm_rate", 0.02, 0.03, "--false-alarm-rate", 0.04),
    ("shape", "primary", "zv", "zvd", "--primary", "ei"),
    ("pid", "ms_max", 1.7, 1.5, "--ms-max", 1.4),
]


@pytest.fixture(scope="module")
def nozzle_run(tmp_path_factory):
    """A nozzle dataset, a validation record and the OE model of configs/nozzle.yaml."""
    from sysdiag.cli.main import run

    folder = tmp_path_factory.mktemp("precedence")
    data, valid, model = folder / "d.h5", folder / "v.h5", folder / "m.json"
    for exp, path in (("estimation", data), ("validation", valid)):
        assert run(["acquire", "-c", str(CONFIG), "-e", exp, "-o", str(path), "-q"]) == 0
    assert run(["identify", str(data), "-c", str(CONFIG), "-o", str(model), "-q"]) == 0
    return {"data": data, "valid": valid, "model": model}


def _command(section: str, run_files: dict, out: Path) -> list:
    model, data, valid = run_files["model"], run_files["data"], run_files["valid"]
    return {
        "bode": ["bode", model, "--data", data, "-o", out / "f.csv"],
        "extract_params": ["extract-params", model, "-o", out / "p.json"],
        "validate": ["validate", model, valid, "-o", out / "v.json"],
        "diagnose": ["diagnose", "--baseline", model, valid, "-o", out / "g.json"],
        "shape": ["shape", model, "-o", out / "s.h5"],
        "pid": ["pid", "--compare", "", "-o", out / "c.json"],  # the gimbal plant of its config
    }[section]


def _recorded(section: str, args: list) -> dict:
    out = Path(args[args.index("-o") + 1])
    if out.suffix == ".csv":
        from sysdiag.artifacts.frf_io import read_frf

        return read_frf(out)[1]["config"][section]
    if out.suffix == ".h5":
        with h5py.File(out) as f:
            return json.loads(f.attrs["envelope"])["config"][section]
    return json.loads(out.read_text())["envelope"]["config"][section]


@pytest.mark.parametrize(
    ("section", "key", "yaml_value", "set_value", "flag", "flag_value"),
    SECTION_KEYS,
    ids=[s[0] for s in SECTION_KEYS],
)
def test_one_key_per_section(
    sysdiag, nozzle_run, tmp_path, section, key, yaml_value, set_value, flag, flag_value
):
    import yaml

    base = ROOT / "configs" / "nozzle-gimbal.yaml" if section == "pid" else CONFIG
    cfg = yaml.safe_load(base.read_text())
    cfg.setdefault(section, {})[key] = yaml_value
    config = tmp_path / "with_key.yaml"
    config.write_text(yaml.safe_dump(cfg))
    setting = f"{section}.{key}={set_value}"
    cases = [
        ([], yaml_value),
        (["--set", setting], set_value),
        (["--set", setting, flag, str(flag_value)], flag_value),
    ]
    for k, (extra, expected) in enumerate(cases):
        folder = tmp_path / str(k)
        folder.mkdir()
        args = [*_command(section, nozzle_run, folder), "-c", config, "-q", *extra]
        r = sysdiag(*args)
        assert r.code in (0, 1), r.err  # 1: a verdict, the run itself is complete
        assert _recorded(section, args)[key] == expected, (section, extra)
