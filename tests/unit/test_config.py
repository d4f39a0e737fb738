"""Configs: YAML errors with lines, unknown keys with did-you-mean, overrides, schema."""

from __future__ import annotations

import pytest

from sysdiag.config.loader import load_config
from sysdiag.config.schema import config_json_schema
from sysdiag.errors import ConfigError


def _write(tmp_path, text, name="c.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_repository_configs_are_valid(configs_dir):
    names = sorted(p.name for p in configs_dir.glob("*.yaml"))
    assert {"nozzle.yaml", "nozzle-displacement.yaml", "trms.yaml"} <= set(names)
    for path in configs_dir.glob("*.yaml"):
        load_config(path)


def test_yaml_syntax_error_names_line(tmp_path):
    p = _write(tmp_path, "system:\n  ts: 0.002\n  inputs: [a, b\nacquire: {}\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: YAML syntax error at line 4"):
        load_config(p)


def test_unknown_key_has_dotted_path_and_suggestion(tmp_path):
    p = _write(tmp_path, "acquire:\n  plant: {type: sdof, m: 2, k: 6000, c: 5, outptu: velocity}\n")
    with pytest.raises(ConfigError) as info:
        load_config(p)
    assert str(info.value) == (f"{p}: acquire.plant.outptu: unknown key, did you mean 'output'?")


def test_unknown_top_level_key(tmp_path):
    p = _write(tmp_path, "sytem: {ts: 0.1}\n")
    with pytest.raises(ConfigError, match=r"sytem: unknown key, did you mean 'system'\?"):
        load_config(p)


def test_negative_mass_rejected(tmp_path):
    p = _write(tmp_path, "acquire:\n  plant: {type: sdof, m: -2, k: 6000, c: 5}\n")
    with pytest.raises(ConfigError, match=r"acquire\.plant\.m: .*greater than 0.*-2"):
        load_config(p)


def test_wrong_type_rejected(tmp_path):
    p = _write(tmp_path, "system: {ts: fast}\n")
    with pytest.raises(ConfigError, match=r"system\.ts: .*'fast'"):
        load_config(p)


def test_list_index_in_path(tmp_path):
    chirp = "{type: chirp, f0: 1, f1: 5, fzero: 1}"
    p = _write(tmp_path, f"acquire:\n  excitation:\n    - {{type: prbs}}\n    - {chirp}\n")
    with pytest.raises(ConfigError, match=r"acquire\.excitation\[1\]\.fzero: unknown key"):
        load_config(p)


def test_set_overrides_take_precedence_and_are_typed(tmp_path):
    p = _write(tmp_path, "system: {ts: 0.1}\nacquire: {seed: 1}\n")
    cfg = load_config(
        p,
        [
            "acquire.seed=7",
            "system.ts=0.002",
            "acquire.plant.type=sdof",
            "acquire.plant.m=2",
            "acquire.plant.k=6000",
            "acquire.plant.c=5",
        ],
    )
    assert cfg.acquire.seed == 7 and cfg.system.ts == 0.002
    assert cfg.acquire.plant.m == 2.0


def test_set_without_equals_is_usage_error():
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        load_config(None, ["acquire.seed"])


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "missing.yaml")


def test_experiment_overlay(configs_dir):
    cfg = load_config(configs_dir / "trms.yaml")
    base = cfg.acquire
    v = base.for_experiment("validation_3211")
    assert v.excitation[0].type == "3211"
    assert base.for_experiment("estimation").excitation[0].type == "prbs"
    with pytest.raises(ConfigError, match="no experiment 'validaton_3211'.*did you mean"):
        base.for_experiment("validaton_3211")


def test_json_schema_lists_sections():
    schema = config_json_schema()
    assert {"schema_version", "system", "acquire"} <= set(schema["properties"])


def test_set_indexes_lists(tmp_path):
    p = _write(tmp_path, "system: {ts: 0.01}\nacquire:\n  excitation: [{type: prbs}]\n")
    cfg = load_config(p, ["acquire.excitation.0.amplitude=2.5"])
    assert cfg.acquire.excitation[0].amplitude == 2.5
    with pytest.raises(ConfigError, match="not an index of the list"):
        load_config(p, ["acquire.excitation.3.amplitude=1"])
