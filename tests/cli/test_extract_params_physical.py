"""``extract-params`` never assumes a quantity and never reports a non-physical m, k, c.

Issue 11, item 6: a model whose output quantity was unknown was read as displacement and gave
m = -4.25 kg, k = -12751 N/m, c = -10.6 N s/m with exit 0. Now an unknown or contradicting
quantity is exit 2 with a one-line hint; a non-physical result is exit 3 (the primary method)
or withheld with a note (the side-by-side frf reading).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.model_io import read_model, write_model
from sysdiag.cli.main import run
from sysdiag.data import Channel
from sysdiag.model.types import Model, PolyBlock
from sysdiag.params.result import PhysicalParameters

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
EXIT_USAGE, EXIT_ESTIMATION = 2, 3
#: The nozzle plant of configs/nozzle.yaml.
TRUTH = {"m": 2.0, "k": 6000.0, "c": 5.0}
#: The exact pole/gain map on an OE model of 5 s (2500 samples) at 30 dB SNR.
MODEL_TOL = 0.01
#: A spring-mass-damper damped beyond 1/sqrt(2): no resonance peak, so the frf reading's peak
#: ratio (and c, zeta from it) cannot be read while the pole/gain map is exact.
OVERDAMPED_PEAK_ZETA = 0.8
TS = 0.002


def _run_ok(*args) -> None:
    code = run([str(a) for a in args])
    assert code == 0, f"{args}: exit {code}"


def _with_output(model: Model, path: Path, **channel) -> Path:
    ch = replace(model.outputs[0], **channel)
    write_model(path, replace(model, outputs=[ch]), make_envelope("model", [], {}, 0))
    return path


@pytest.fixture(scope="module")
def accel_model(tmp_path_factory) -> Model:
    """The nozzle's accelerometer OE model, from a short record."""
    tmp = tmp_path_factory.mktemp("accel")
    data, path = tmp / "data.h5", tmp / "model.json"
    cfg = CONFIGS / "nozzle.yaml"
    _run_ok("acquire", "-c", cfg, "-e", "estimation", "--set", "acquire.duration=5", "-o", data)
    _run_ok("identify", data, "-c", cfg, "-o", path, "-q")
    return read_model(path)[0]


def test_unknown_quantity_is_exit_2_with_a_hint(sysdiag, accel_model, tmp_path):
    model = _with_output(accel_model, tmp_path / "m.json", quantity="other")
    r = sysdiag("extract-params", model, "-o", tmp_path / "p.json")
    assert r.code == EXIT_USAGE, r.out
    assert len(r.err_lines) == 1 and r.out == ""
    assert "quantity 'other'" in r.err
    assert "--quantity acceleration" in r.err and "system.outputs" in r.err  # from its unit
    assert not (tmp_path / "p.json").exists()


def test_quantity_from_the_configs_system_outputs(sysdiag, accel_model, tmp_path):
    model = _with_output(accel_model, tmp_path / "m.json", quantity="other")
    cfg = CONFIGS / "nozzle.yaml"  # system.outputs: accel, m/s^2, acceleration
    r = sysdiag("extract-params", model, "-c", cfg, "--method", "model", "-o", tmp_path / "p.json")
    assert r.code == 0, r.err
    payload = json.loads((tmp_path / "p.json").read_text())
    assert payload["quantity"] == "acceleration"
    for name, truth in TRUTH.items():
        assert abs(payload["parameters"][name]["value"] - truth) <= MODEL_TOL * truth, name


def test_config_that_contradicts_the_model_is_exit_2(sysdiag, accel_model, tmp_path):
    model = _with_output(accel_model, tmp_path / "m.json", unit="")
    r = sysdiag(
        "extract-params",
        model,
        "-c",
        CONFIGS / "nozzle.yaml",
        "--set",
        "system.outputs.0.quantity=velocity",
        "-o",
        tmp_path / "p.json",
    )
    assert r.code == EXIT_USAGE
    assert len(r.err_lines) == 1 and "system.outputs says velocity" in r.err


def test_quantity_that_contradicts_the_unit_is_exit_2(sysdiag, accel_model, tmp_path):
    model = _with_output(accel_model, tmp_path / "m.json", quantity="other")
    r = sysdiag("extract-params", model, "--quantity", "displacement", "-o", tmp_path / "p.json")
    assert r.code == EXIT_USAGE
    assert len(r.err_lines) == 1 and "m/s^2 (acceleration)" in r.err
    assert not (tmp_path / "p.json").exists()


def _exact_displacement_model(path: Path, c: float) -> Path:
    """The ZOH-exact model of m x'' + c x' + k x = F (the nozzle's m, k) as an artifact."""
    num, den, _ = signal.cont2discrete(([1.0], [TRUTH["m"], c, TRUTH["k"]]), TS, "zoh")
    num, den = np.ravel(num)[1:], np.ravel(den)
    model = Model(
        "oe",
        TS,
        [Channel("force", "N", "force", "input")],
        [Channel("x", "m", "displacement", "output")],
        poly=[PolyBlock([1.0], [list(num)], [1.0], [1.0], [list(den)], [1])],
    )
    write_model(path, model, make_envelope("model", [], {}, 0))
    return path


@pytest.mark.parametrize("method", ["both", "model"])
def test_negative_damping_is_exit_3(sysdiag, tmp_path, method):
    """A negatively damped pair (c = -5 N s/m): the map reads c = -5 exactly; not a result."""
    model = _exact_displacement_model(tmp_path / "m.json", c=-TRUTH["c"])
    out = tmp_path / "p.json"
    r = sysdiag("extract-params", model, "--method", method, "-o", out)
    assert r.code == EXIT_ESTIMATION, r.out
    assert len(r.err_lines) == 1 and "not a physical spring-mass-damper" in r.err
    assert f"c = {-TRUTH['c']:.4g} <= 0" in r.err and "zeta = -" in r.err
    assert not out.exists()


def test_withhold_nonphysical_keeps_the_rest():
    from sysdiag.params.sdof import nonphysical, withhold_nonphysical

    out = PhysicalParameters(template="sdof")
    values = {"m": 2.0, "k": 6000.0, "c": -5.0, "fn_hz": 8.7, "zeta": float("nan")}
    for name, v in values.items():
        out.add(name, v, "", 0.1, "frf-reading")
    out.checks = ["damping c = -5 <= 0: not physical, flagged", "another finding"]
    assert nonphysical(out) == {"c": "c = -5 <= 0", "zeta": "zeta is not finite"}
    assert withhold_nonphysical(out) == ["c", "zeta"]
    assert out.parameters["c"] == {**out.parameters["c"], "value": None, "ci95": None, "std": None}
    assert out.value("m") == values["m"] and out.parameters["k"]["ci95"] is not None
    assert out.checks == [
        "another finding",
        "withheld as not physical (frf-reading): c = -5 <= 0, zeta is not finite",
    ]
    assert nonphysical(out) == {}  # withheld values are not reported again


def test_side_by_side_reading_withholds_what_it_cannot_read(sysdiag, tmp_path):
    """zeta = 0.8: no peak to read. The map gives the truth; the reading's c, zeta are null."""
    m, k = TRUTH["m"], TRUTH["k"]
    c = 2 * OVERDAMPED_PEAK_ZETA * np.sqrt(k * m)
    path = _exact_displacement_model(tmp_path / "m.json", c)
    r = sysdiag("extract-params", path, "-o", tmp_path / "p.json", "--json")
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    assert abs(payload["parameters"]["c"]["value"] - c) <= MODEL_TOL * c
    reading = payload["frf_reading"]["parameters"]
    for name in ("c", "zeta"):
        assert reading[name]["value"] is None and reading[name]["ci95"] is None
    assert abs(reading["k"]["value"] - k) <= MODEL_TOL * k  # what it can read stays
    notes = payload["frf_reading"]["checks"]
    assert any(n.startswith("withheld as not physical") and "c is not finite" in n for n in notes)
    assert not any("flagged" in n and "damping c" in n for n in notes)
    table = sysdiag("extract-params", path, "-o", tmp_path / "p2.json")
    assert table.code == 0 and "withheld" in table.out
