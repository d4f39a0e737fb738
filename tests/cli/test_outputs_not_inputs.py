"""An output that names one of the command's inputs is exit 2 before any work: inputs are never
modified (the same file through another spelling or a symlink counts)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import numpy as np
import pytest

EXIT_USAGE = 2
N_SAMPLES = 2000
TS = 0.002


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture
def recording(tmp_path) -> Path:
    """A raw rig recording: time, force and acceleration columns."""
    rng = np.random.default_rng(4)
    t = TS * np.arange(N_SAMPLES)
    u = rng.standard_normal(N_SAMPLES)
    y = np.convolve(u, [0.0, 0.5, 0.3], mode="same") + 0.01 * rng.standard_normal(N_SAMPLES)
    path = tmp_path / "rec.csv"
    lines = ["time_s,force_N,accel_m_s2"] + [
        f"{a:.6f},{b:.6f},{c:.6f}" for a, b, c in zip(t, u, y, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("spelling", ["same", "dotted", "symlink"])
def test_acquire_refuses_to_overwrite_the_raw_recording(sysdiag, recording, spelling):
    before = _sha(recording)
    if spelling == "same":
        out = recording
    elif spelling == "dotted":
        out = recording.parent / "." / recording.name
    else:
        out = recording.parent / "link.csv"
        os.symlink(recording, out)
    r = sysdiag(
        "acquire", "--from", recording, "--input", "force_N", "--output", "accel_m_s2", "-o", out
    )
    assert r.code == EXIT_USAGE and len(r.err_lines) == 1, r.err
    assert f"is also an input of this command ({recording})" in r.err
    assert _sha(recording) == before


def test_identify_refuses_its_dataset_as_model_or_export(sysdiag, recording, tmp_path):
    data = tmp_path / "data.h5"
    args = ("--input", "force_N", "--output", "accel_m_s2", "-o", data, "-q")
    assert sysdiag("acquire", "--from", recording, *args).code == 0
    before = _sha(data)
    for flags in (["-o", data], ["-o", tmp_path / "m.json", "--export", data]):
        r = sysdiag("identify", data, "--structure", "arx", *flags)
        assert r.code == EXIT_USAGE and "is also an input" in r.err, r.err
    assert _sha(data) == before and not (tmp_path / "m.json").exists()


def test_two_outputs_with_one_name_are_refused(sysdiag, recording, tmp_path):
    data = tmp_path / "data.h5"
    args = ("--input", "force_N", "--output", "accel_m_s2", "-o", data, "-q")
    assert sysdiag("acquire", "--from", recording, *args).code == 0
    out = tmp_path / "m.json"
    r = sysdiag("identify", data, "--structure", "arx", "-o", out, "--export", out)
    assert r.code == EXIT_USAGE and "named as two outputs" in r.err, r.err
    assert not out.exists()
