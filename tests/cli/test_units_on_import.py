"""Units and quantities come with a recording: from the column names' unit suffixes, or from
``--input NAME:QUANTITY:UNIT``; the dataset and the model identified from it carry them."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
from scipy import signal

N, TS = 4000, 0.002


def _recording(path, header: str) -> None:
    u = np.random.default_rng(8).standard_normal(N)
    y = signal.lfilter([0.0, 1e-4], [1.0, -1.9, 0.95], u)
    rows = [header] + [f"{TS * k:.3f},{u[k]:.6f},{y[k]:.9f}" for k in range(N)]
    path.write_text("\n".join(rows) + "\n")


def _channels(path) -> list[dict]:
    with h5py.File(path) as f:
        return json.loads(f.attrs["channels"])


@pytest.mark.parametrize(
    ("header", "expected"),
    [
        ("time_s,force_N,disp_m", [("force", "N", "force"), ("disp", "m", "displacement")]),
        ("time_s,u_V,pitch_rad", [("u", "V", "voltage"), ("pitch", "rad", "angle")]),
        ("time_s,f_N,accel_m_s2", [("f", "N", "force"), ("accel", "m/s^2", "acceleration")]),
        ("time_s,f_N,vel_m_s", [("f", "N", "force"), ("vel", "m/s", "velocity")]),
    ],
)
def test_unit_suffixes_name_unit_and_quantity(sysdiag, tmp_path, header, expected):
    raw = tmp_path / "rec.csv"
    _recording(raw, header)
    cols = header.split(",")
    data = tmp_path / "d.h5"
    r = sysdiag("acquire", "--from", raw, "--input", cols[1], "--output", cols[2], "-o", data, "-q")
    assert r.code == 0, r.err
    got = [(c["name"], c["unit"], c["quantity"]) for c in _channels(data)]
    assert got == expected
    model = tmp_path / "m.json"
    assert sysdiag("identify", data, "-o", model, "-q").code == 0
    payload = json.loads(model.read_text())
    carried = [
        (c["name"], c["unit"], c["quantity"]) for c in payload["inputs"] + payload["outputs"]
    ]
    assert carried == expected


def test_quantity_and_unit_on_the_command_line(sysdiag, tmp_path):
    raw = tmp_path / "rec.csv"
    _recording(raw, "time_s,ch0,ch1")
    data = tmp_path / "d.h5"
    r = sysdiag("acquire", "--from", raw, "--input", "ch0:force:N", "--output",
                "ch1:displacement:m", "-o", data, "-q")  # fmt: skip
    assert r.code == 0, r.err
    got = [(c["name"], c["unit"], c["quantity"]) for c in _channels(data)]
    assert got == [("ch0", "N", "force"), ("ch1", "m", "displacement")]
