"""A model artifact edited by hand is refused in one line naming the file and the field, by every
command that reads it (exit 2), instead of being used with its intervals silently dropped."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"
EXIT_OK, EXIT_USAGE = 0, 2


@pytest.fixture(scope="module")
def nozzle(tmp_path_factory):
    from sysdiag.cli.main import run

    folder = tmp_path_factory.mktemp("models")
    data, model = folder / "data.h5", folder / "model.json"
    assert run(["acquire", "-c", str(CONFIG), "-e", "estimation", "-o", str(data), "-q"]) == 0
    assert run(["identify", str(data), "-c", str(CONFIG), "-o", str(model), "-q"]) == 0
    return data, model


def _drop(key):
    return lambda d: d.pop(key)


def _set(key, value):
    return lambda d: d.__setitem__(key, value)


def _cov_wrong_shape(d):
    d["covariance"] = [row[:-1] for row in d["covariance"]]


def _edit_parameter(d):
    d["parameters"]["values"][0] *= 1.5


def _schema_as_string(d):
    d["envelope"]["schema_version"] = "1"


EDITS = {
    "parameters removed": (_drop("parameters"), "field 'parameters' is missing"),
    "orders removed": (_drop("orders"), "field 'orders' is missing"),
    "parameters retyped": (_set("parameters", [1, 2]), "field 'parameters' must be an object"),
    "orders retyped": (_set("orders", "2,2,1"), "field 'orders' must be a list"),
    "ts retyped": (_set("ts", "0.002"), "field 'ts' must be a number"),
    "covariance shape": (_cov_wrong_shape, "field 'covariance' must be a square"),
    "a parameter edited": (_edit_parameter, "'parameters.values'"),
    "schema version a string": (_schema_as_string, "'schema_version' must be a whole number"),
}


@pytest.mark.parametrize("case", list(EDITS))
def test_an_edited_model_is_refused_by_every_reader(sysdiag, nozzle, tmp_path, case):
    data, model = nozzle
    edit, expected = EDITS[case]
    payload = json.loads(model.read_text())
    edit(payload)
    bad = tmp_path / "edited.json"
    bad.write_text(json.dumps(payload))
    for cmd in (
        ["bode", bad, "-o", tmp_path / "frf.csv"],
        ["extract-params", bad, "-c", CONFIG, "-o", tmp_path / "p.json"],
        ["validate", bad, data, "-o", tmp_path / "v.json"],
        ["diagnose", "--baseline", bad, data, "-o", tmp_path / "d.json"],
    ):
        r = sysdiag(*cmd)
        assert r.code == EXIT_USAGE and len(r.err_lines) == 1, (cmd[0], r.err)
        assert str(bad) in r.err and expected in r.err, (cmd[0], r.err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["edited.json"]


def test_the_unedited_model_still_reads(sysdiag, nozzle, tmp_path):
    _, model = nozzle
    assert sysdiag("bode", model, "-o", tmp_path / "frf.csv", "-q").code == EXIT_OK
