"""identify --structure tf / greybox and identify of an FRF through the CLI (issue 20)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
#: Issue 20: the nozzle's m, k, c from its model FRF through the FRF fit, within 0.1 %.
MKC_RTOL = 1e-3
M, K, C = 2.0, 6000.0, 5.0


def _run(*args, cwd):
    return subprocess.run(
        [sys.executable, "-m", "sysdiag", *map(str, args)], cwd=cwd, capture_output=True, text=True
    )


def _nozzle_truth(path: Path) -> None:
    from sysdiag.artifacts.envelope import make_envelope
    from sysdiag.artifacts.model_io import write_model
    from sysdiag.data import Channel
    from sysdiag.model.continuous import discretize_tf
    from sysdiag.model.types import Model, PolyBlock

    b, f, nk = discretize_tf([1 / M, 0, 0], [1, C / M, K / M], 0.002)
    model = Model(
        "oe",
        0.002,
        [Channel("force", "N", "force", "input")],
        [Channel("accel", "m/s^2", "acceleration", "output")],
        poly=[PolyBlock([1.0], [b], [1.0], [1.0], [f], [nk])],
        noise_variance=[1e-4],
    )
    write_model(path, model, make_envelope("model", [], {}))


@pytest.mark.slow
def test_nozzle_model_frf_read_back_gives_m_k_c(tmp_path):
    cfg = ROOT / "configs" / "nozzle.yaml"
    _nozzle_truth(tmp_path / "truth.json")
    r = _run("bode", "truth.json", "-o", "frf.csv", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    for name, flags in {
        "oe": ["--nb", 3, "--nf", 2, "--nk", 0],
        "tf": ["--np", 2, "--nz", 2],
    }.items():
        r = _run(
            "identify",
            "frf.csv",
            "-c",
            cfg,
            "--structure",
            name,
            *flags,
            "-o",
            f"{name}.json",
            "-q",
            cwd=tmp_path,
        )
        assert r.returncode == 0, r.stderr
        r = _run(
            "extract-params", f"{name}.json", "-c", cfg, "-o", f"{name}_p.json", "-q", cwd=tmp_path
        )
        assert r.returncode == 0, r.stderr
        p = json.loads((tmp_path / f"{name}_p.json").read_text())["parameters"]
        got = [p[key]["value"] for key in ("m", "k", "c")]
        assert np.allclose(got, [M, K, C], rtol=MKC_RTOL), (name, got)


def test_tf_structure_and_bode_validate_of_the_continuous_model(tmp_path):
    cfg = ROOT / "configs" / "trms-pitch-greybox.yaml"
    assert _run("acquire", "-c", cfg, "-o", "pitch.h5", "-q", cwd=tmp_path).returncode == 0
    r = _run(
        "identify", "pitch.h5", "--structure", "tf", "--np", 3, "-o", "tf.json", "-q", cwd=tmp_path
    )
    assert r.returncode == 0, r.stderr
    model = json.loads((tmp_path / "tf.json").read_text())
    den = np.array(model["continuous"]["den"])
    assert np.allclose(den, [1.0, 1.2857142857, 2.2857142857, 2.0], rtol=0.02)
    assert _run("bode", "tf.json", "-o", "frf.csv", "-q", cwd=tmp_path).returncode == 0
    r = _run("acquire", "-c", cfg, "--set", "acquire.seed=32", "-o", "valid.h5", "-q", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = _run("validate", "tf.json", "valid.h5", "-o", "val.json", "-q", cwd=tmp_path)
    assert r.returncode in (0, 1), r.stderr  # 1: a verdict, not a crash


def test_greybox_typo_is_exit_2_naming_it(tmp_path):
    text = (ROOT / "configs" / "trms-pitch-greybox.yaml").read_text()
    (tmp_path / "typo.yaml").write_text(text.replace('"kg/I + c/(I*Tm)"', '"kg/I + cc/(I*Tm)"'))
    assert _run("acquire", "-c", "typo.yaml", "-o", "p.h5", "-q", cwd=tmp_path).returncode == 0
    r = _run("identify", "p.h5", "-c", "typo.yaml", "-o", "m.json", cwd=tmp_path)
    assert r.returncode == 2
    assert "identify.model.den[2]" in r.stderr and "'cc'" in r.stderr
    assert not (tmp_path / "m.json").exists()
