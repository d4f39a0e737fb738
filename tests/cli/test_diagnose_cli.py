"""``sysdiag diagnose`` through the command line: the sample run, the table, calibration, plots
and bad input (exit codes, one stderr line, nothing written)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sysdiag.artifacts.model_io import read_model
from sysdiag.cli.main import run

EXIT_OK, EXIT_FAULT, EXIT_USAGE = 0, 1, 2
NOZZLE_EXPERIMENTS = ("estimation", "validation", "stiffness_fault", "sensor_bias")
HEALTHY_SEEDS = (21, 22, 23)
#: The stiffness fault of configs/nozzle.yaml is -1 %; the sized change must be within this.
STIFFNESS_TRUE, STIFFNESS_TOL = -1.0, 0.1


@pytest.fixture(scope="module")
def nozzle(tmp_path_factory, configs_dir_module):
    """Datasets of configs/nozzle.yaml's experiments and the OE baseline identified on one."""
    d = tmp_path_factory.mktemp("nozzle")
    cfg = configs_dir_module / "nozzle.yaml"
    for exp in NOZZLE_EXPERIMENTS:
        assert run(["acquire", "-c", str(cfg), "-e", exp, "-o", str(d / f"{exp}.h5"), "-q"]) == 0
    for seed in HEALTHY_SEEDS:
        args = ["acquire", "-c", str(cfg), "-e", "validation", "--seed", str(seed)]
        assert run([*args, "-o", str(d / f"healthy{seed}.h5"), "-q"]) == 0
    code = run(["identify", str(d / "estimation.h5"), "-c", str(cfg), "-o", str(d / "model.json")])
    assert code == 0
    return d, cfg


@pytest.fixture(scope="module")
def configs_dir_module() -> Path:
    return Path(__file__).resolve().parents[2] / "configs"


def test_faulty_day_exits_1_and_names_the_fault(sysdiag, nozzle):
    d, cfg = nozzle
    out = d / "diag_fault.json"
    r = sysdiag("diagnose", "--baseline", d / "model.json", d / "stiffness_fault.h5",
                "-c", cfg, "-o", out)  # fmt: skip
    assert r.code == EXIT_FAULT
    assert "stiffness" in r.out
    assert r.err_lines[-1].startswith("error: diagnosis: fault in 1 of 1")
    payload = json.loads(out.read_text())
    assert payload["envelope"]["kind"] == "diagnosis"
    assert payload["verdict"] == "fault"
    (fault,) = payload["faults"]
    assert fault["kind"] == "stiffness"
    assert abs(fault["change_percent"] - STIFFNESS_TRUE) < STIFFNESS_TOL
    assert fault["ci95"][0] < fault["change_percent"] < fault["ci95"][1]
    assert {"detector", "statistic", "threshold"} <= set(fault)
    assert fault["statistic"] > fault["threshold"]


def test_healthy_day_exits_0(sysdiag, nozzle):
    d, cfg = nozzle
    out = d / "diag_ok.json"
    r = sysdiag("diagnose", "--baseline", d / "model.json", d / "validation.h5",
                "-c", cfg, "-o", out, "--json")  # fmt: skip
    assert r.code == EXIT_OK, r.err
    payload = json.loads(r.out)
    assert payload["verdict"] == "healthy"
    assert payload["faults"] == []
    detectors = payload["datasets"][0]["detectors"]
    for name in ("mean", "whiteness", "cusum", "glr", "parameters", "physical"):
        assert detectors[name]["alarm"] is False
        assert detectors[name]["threshold"] > 0
    assert json.loads(out.read_text())["verdict"] == "healthy"


def test_several_datasets_give_one_row_each_and_exit_1(sysdiag, nozzle, tmp_path):
    d, cfg = nozzle
    files = [d / "validation.h5", d / "stiffness_fault.h5", d / "sensor_bias.h5"]
    plots = tmp_path / "plots"
    out = tmp_path / "diag.json"
    r = sysdiag("diagnose", "--baseline", d / "model.json", *files, "-c", cfg, "-o", out,
                "--plot", plots)  # fmt: skip
    assert r.code == EXIT_FAULT
    table = r.out
    assert table.count("healthy") == 1 and table.count("fault") >= 3
    assert "stiffness" in table and "sensor bias" in table
    payload = json.loads(out.read_text())
    verdicts = [ds["verdict"] for ds in payload["datasets"]]
    assert verdicts == ["healthy", "fault", "fault"]
    kinds = {f["dataset"].split("/")[-1]: f["kind"] for f in payload["faults"]}
    assert kinds == {"stiffness_fault.h5": "stiffness", "sensor_bias.h5": "sensor_bias"}
    names = sorted(p.name for p in plots.iterdir())
    assert "stiffness_fault_residuals.png" in names and "stiffness_fault_change.png" in names
    assert all((plots / n).stat().st_size > 0 for n in names)


def test_calibrate_writes_a_calibrated_baseline_that_diagnose_uses(sysdiag, nozzle, tmp_path):
    d, cfg = nozzle
    healthy = [d / f"healthy{s}.h5" for s in HEALTHY_SEEDS]
    cal = tmp_path / "model_cal.json"
    r = sysdiag("diagnose", "--calibrate", *healthy, "--baseline", d / "model.json",
                "-c", cfg, "-o", cal)  # fmt: skip
    assert r.code == EXIT_OK, r.err
    model, env = read_model(cal)
    block = model.info["diagnosis_calibration"]
    assert block["n_records"] == len(HEALTHY_SEEDS)
    assert len(block["variance"]["log_ratio_std"]) == 1
    assert all(v["inflation"] >= 1.0 for v in block["detectors"].values())
    assert [Path(i["path"]).name for i in env["inputs"]][-3:] == [p.name for p in healthy]
    base, _ = read_model(d / "model.json")
    np.testing.assert_array_equal(model.parameter_vector(), base.parameter_vector())
    r = sysdiag("diagnose", "--baseline", cal, d / "validation.h5", "-c", cfg,
                "-o", tmp_path / "diag.json", "--json")  # fmt: skip
    assert r.code == EXIT_OK, r.err
    variance = json.loads(r.out)["datasets"][0]["detectors"]["variance"]
    assert variance["votes"] is True and variance["method"].startswith("calibrated")


def _bad(sysdiag, tmp_path, *args) -> str:
    out = tmp_path / "never.json"
    r = sysdiag("diagnose", *args, "-o", out)
    assert r.code == EXIT_USAGE, r.err
    assert len(r.err_lines) == 1 and r.err_lines[0].startswith("error: ")
    assert not out.exists()
    assert not list(tmp_path.glob("*.tmp*"))
    return r.err_lines[0]


def test_bad_input_other_channels(sysdiag, nozzle, configs_dir_module, tmp_path):
    d, _ = nozzle
    trms = tmp_path / "trms.h5"
    assert run(["acquire", "-c", str(configs_dir_module / "trms.yaml"), "-e", "estimation",
                "-o", str(trms), "-q"]) == 0  # fmt: skip
    line = _bad(sysdiag, tmp_path, "--baseline", d / "model.json", trms)
    assert "trms.h5" in line and "channel" in line


def test_bad_input_other_sample_time(sysdiag, nozzle, tmp_path):
    d, cfg = nozzle
    other = tmp_path / "fast.h5"
    assert run(["acquire", "-c", str(cfg), "-e", "validation", "--set", "system.ts=0.001",
                "-o", str(other), "-q"]) == 0  # fmt: skip
    line = _bad(sysdiag, tmp_path, "--baseline", d / "model.json", other)
    assert "sample time" in line and "fast.h5" in line


def test_bad_input_baseline_without_covariance(sysdiag, nozzle, tmp_path):
    d, _ = nozzle
    payload = json.loads((d / "model.json").read_text())
    payload["covariance"] = None
    nocov = tmp_path / "nocov.json"
    nocov.write_text(json.dumps(payload))
    line = _bad(sysdiag, tmp_path, "--baseline", nocov, d / "validation.h5")
    assert "covariance" in line


def test_bad_input_record_too_short(sysdiag, nozzle, tmp_path):
    d, cfg = nozzle
    short = tmp_path / "short.h5"
    assert run(["acquire", "-c", str(cfg), "-e", "validation", "--duration", "0.08",
                "-o", str(short), "-q"]) == 0  # fmt: skip
    line = _bad(sysdiag, tmp_path, "--baseline", d / "model.json", d / "validation.h5", short)
    assert "short.h5" in line and "too few" in line


def test_bad_input_calibration_needs_three_records(sysdiag, nozzle, tmp_path):
    d, _ = nozzle
    line = _bad(sysdiag, tmp_path, "--calibrate", d / "healthy21.h5", "--baseline",
                d / "model.json")  # fmt: skip
    assert "at least 3" in line
