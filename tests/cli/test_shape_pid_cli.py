"""``sysdiag shape`` and ``sysdiag pid`` through the command line: artifacts, exit codes, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from sysdiag.artifacts.dataset import read_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.model_io import write_model
from sysdiag.data import Channel, IOData
from sysdiag.model.types import Model, PolyBlock

EXIT_USAGE, EXIT_ESTIMATION = 2, 3
TWIN_A = [1, -3.0077, 3.5001, -1.8096, 0.3407]
TWIN_B = [0.0097, -0.0086, 0.006, 0.0284]
TS = 0.2
SHAPE_YAML = """
shape:
  command: {type: doublet, width: 1.0, amplitude: 0.2, start: 2.0}
  shapers:
    - {type: zvd}
    - {type: lowpass, order: 3, cutoff_hz: 0.1}
  robustness: {points: 21}
"""


@pytest.fixture
def twin_model(tmp_path):
    model = Model(
        "arx",
        TS,
        [Channel("main_rotor", "V", "voltage", role="input")],
        [Channel("pitch", "rad", "angle")],
        poly=[PolyBlock(TWIN_A, [TWIN_B], [1], [1], [[1]], [1])],
    )
    path = tmp_path / "model.json"
    write_model(path, model, make_envelope("model"))
    return path


@pytest.fixture
def shape_cfg(tmp_path):
    path = tmp_path / "shape.yaml"
    path.write_text(SHAPE_YAML)
    return path


def test_shape_writes_a_dataset_report_and_plots(sysdiag, twin_model, shape_cfg, tmp_path):
    out, report, plots = tmp_path / "shaped.csv", tmp_path / "shaping.json", tmp_path / "plots"
    plots.mkdir()
    r = sysdiag(
        "shape",
        twin_model,
        "--command",
        "doublet",
        "-c",
        shape_cfg,
        "-o",
        out,
        "--report",
        report,
        "--plot",
        plots,
        "--json",
    )
    assert r.code == 0, r.err
    summary = json.loads(r.out)
    assert summary["primary"] == "zvd"
    assert [s["label"] for s in summary["shapers"]] == ["zvd", "lowpass"]
    data = read_dataset(out)
    assert data.inputs[0].name == "main_rotor" and data.outputs[0].name == "pitch"
    assert data.ts == pytest.approx(TS)
    assert data.meta["shaped_by"] == "zvd"
    assert 0 < np.max(np.abs(data.u)) <= 0.2 + 1e-12  # ZVD: positive taps, no overshoot
    payload = json.loads(report.read_text())
    assert payload["envelope"]["kind"] == "shaping"
    assert payload["envelope"]["inputs"][-1]["sha256"]
    assert len(payload["shapers"][0]["robustness"][0]["freq_error"]) == 21
    assert sorted(p.name for p in plots.iterdir()) == [
        "shape_commands.png",
        "shape_responses.png",
        "shape_robustness.png",
        "shape_spectra.png",
    ]


def test_shape_table_and_file_command(sysdiag, twin_model, shape_cfg, tmp_path):
    cmd = tmp_path / "cmd.csv"
    u = np.zeros((60, 1))
    u[5:15] = 1.0
    data = IOData(u, np.zeros((60, 0)), TS, [Channel("v", role="input")], [], 0.0, {})
    from sysdiag.artifacts.dataset import write_dataset

    write_dataset(cmd, data, make_envelope("dataset"))
    r = sysdiag("shape", twin_model, "--command", cmd, "-c", shape_cfg, "-o", tmp_path / "o.h5")
    assert r.code == 0, r.err
    assert "zvd" in r.out and "lowpass" in r.out
    assert read_dataset(tmp_path / "o.h5").n_samples > 60


@pytest.mark.parametrize(
    "override,needle",
    [
        ("shape.shapers=[{type: zv, modes: [2]}]", "there is no mode 2"),
        ("shape.shapers=[{type: zvd, freq_hz: [1.3]}]", "no mode within"),
        ("shape.shapers=[{type: lowpass, cutoff_hz: 3.0}]", "Nyquist"),
        ("shape.shapers=[{type: ei, freq_hz: [2.6], damping_ratio: [0.01]}]", "Nyquist"),
    ],
)
def test_shape_bad_shaper_is_exit_2_one_line(sysdiag, twin_model, tmp_path, override, needle):
    out = tmp_path / "s.csv"
    r = sysdiag("shape", twin_model, "--set", override, "-o", out)
    assert r.code == EXIT_USAGE
    assert len(r.err_lines) == 1 and needle in r.err and "shape.shapers[0]" in r.err
    assert not out.exists()


def test_shapers_flag_equals_the_config_list(sysdiag, twin_model, shape_cfg, tmp_path):
    by_flag, by_config = tmp_path / "flag.json", tmp_path / "config.json"
    args = ("shape", twin_model, "--command", "doublet", "-q")
    r = sysdiag(*args, "-c", shape_cfg, "-o", tmp_path / "a.csv", "--report", by_config)
    assert r.code == 0, r.err
    flags = ("--shapers", "zvd,lowpass:0.1", "--set", "shape.robustness.points=21")
    r = sysdiag(*args, *flags, "--set", "shape.command.width=1.0", "--set",
                "shape.command.amplitude=0.2", "--set", "shape.command.start=2.0",
                "-o", tmp_path / "b.csv", "--report", by_flag)  # fmt: skip
    assert r.code == 0, r.err
    a, b = (json.loads(p.read_text())["shapers"] for p in (by_config, by_flag))
    assert [s["label"] for s in b] == ["zvd", "lowpass"]
    for sa, sb in zip(a, b, strict=True):
        assert sb["params"] == sa["params"]
        assert sb["move_time_s"] == pytest.approx(sa["move_time_s"], rel=1e-12)


def test_shapers_flag_refuses_a_bad_item(sysdiag, twin_model, tmp_path):
    r = sysdiag("shape", twin_model, "--shapers", "zvd,lowpass:fast", "-o", tmp_path / "s.csv")
    assert r.code == EXIT_USAGE and len(r.err_lines) == 1 and "lowpass:fast" in r.err


def test_shape_unknown_command_is_exit_2(sysdiag, twin_model, tmp_path):
    r = sysdiag("shape", twin_model, "--command", "dublet", "-o", tmp_path / "s.csv")
    assert r.code == EXIT_USAGE and len(r.err_lines) == 1 and "dublet" in r.err


def test_nozzle_gimbal_config_is_valid(sysdiag, configs_dir):
    r = sysdiag("config", "check", configs_dir / "nozzle-gimbal.yaml", "--json")
    assert r.code == 0, r.err
    cfg = json.loads(r.out)["config"]
    assert cfg["pid"]["plant"]["flex"] == {"m": 2.0, "k": 6000.0, "c": 5.0}


def test_pid_on_the_nozzle_gimbal(sysdiag, configs_dir, tmp_path):
    out, plots = tmp_path / "pid.json", tmp_path / "plots"
    plots.mkdir()
    r = sysdiag("pid", "-c", configs_dir / "nozzle-gimbal.yaml", "-o", out, "--plot", plots)
    assert r.code == 0, r.err
    assert "optimize" in r.out and "simc" in r.out and "zn (unstable)" in r.out
    payload = json.loads(out.read_text())
    assert payload["envelope"]["kind"] == "pid"
    assert payload["method"] == "optimize"
    assert payload["margins"]["ms"] <= 1.6 and payload["margins"]["pm_deg"] >= 45
    assert {row["method"] for row in payload["comparison"]} == {"optimize", "simc", "imc", "zn"}
    assert (plots / "pid_shaped.png").is_file() and (plots / "pid_setpoint.png").is_file()


def test_pid_on_a_model_file_with_json(sysdiag, tmp_path):
    # a stable first-order lag with a 2-sample delay, as an identified model
    model = Model(
        "arx",
        0.1,
        [Channel("u", role="input")],
        [Channel("y")],
        poly=[PolyBlock([1.0, -0.9], [[0.1]], [1], [1], [[1]], [2])],
    )
    path = tmp_path / "m.json"
    write_model(path, model, make_envelope("model"))
    r = sysdiag(
        "pid", path, "--method", "simc", "--compare", "zn", "-o", tmp_path / "p.json", "--json"
    )
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    assert payload["plant"]["kind"] == "stable" and payload["plant"]["source"] == "model"
    assert payload["tunings"]["simc"]["python_control"]["max_rel_diff"] <= 1e-6


def test_pid_rule_on_an_unstable_plant_is_exit_2(sysdiag, tmp_path):
    cfg = tmp_path / "u.yaml"
    cfg.write_text("pid:\n  ts: 0.01\n  plant: {type: tf, num: [1.0], den: [1.0, -1.0]}\n")
    r = sysdiag("pid", "-c", cfg, "--method", "simc", "--compare", "", "-o", tmp_path / "p.json")
    assert r.code == EXIT_USAGE
    assert len(r.err_lines) == 1 and "unstable" in r.err and "SIMC" in r.err
    assert not (tmp_path / "p.json").exists()


def test_pid_infeasible_is_exit_3(sysdiag, tmp_path):
    cfg = tmp_path / "u.yaml"
    cfg.write_text(
        "pid:\n  ts: 0.01\n  ms_max: 1.01\n  compare: []\n  optimize: {grid: 6}\n"
        "  plant: {type: tf, num: [1.0], den: [1.0, -1.0]}\n"
    )
    r = sysdiag("pid", "-c", cfg, "-o", tmp_path / "p.json")
    assert r.code == EXIT_ESTIMATION and len(r.err_lines) == 1


def test_pid_without_plant_or_model_is_exit_2(sysdiag, tmp_path):
    r = sysdiag("pid", "-o", tmp_path / "p.json")
    assert r.code == EXIT_USAGE and "pid.plant" in r.err


@pytest.mark.parametrize("command", ["shape", "pid"])
def test_help_has_an_example(sysdiag, command):
    r = sysdiag(command, "--help")
    assert r.code == 0 and "$ sysdiag" in r.out
