"""``acquire --scale NAME:SPEC`` and ``acquire.import.scale``: a raw sensor channel (volts from an
accelerometer, millimetres from a displacement probe) becomes a physical one in SI units, and the
dataset records how."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest
import scipy.io

N, TS = 2000, 0.002
G = 9.80665  # standard gravity, m/s^2 per g
#: Relative error allowed between a scaled channel and its truth: a few rounding steps of float64
#: (the CSV holds the raw values exactly, written with repr).
SCALE_RTOL = 1e-12


def _truth(seed: int = 3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.standard_normal(N), rng.standard_normal(N), 1e-3 * rng.standard_normal(N)


def _csv(path, header: str, *columns: np.ndarray) -> None:
    rows = [header] + [
        ",".join([f"{TS * k:.6f}", *(repr(float(c[k])) for c in columns)]) for k in range(N)
    ]
    path.write_text("\n".join(rows) + "\n")


def _read(path) -> tuple[list[dict], dict, np.ndarray, np.ndarray]:
    with h5py.File(path) as f:
        return (
            json.loads(f.attrs["channels"]),
            json.loads(f.attrs["meta"]),
            f["u"][:],
            f["y"][:],
        )


def _by_name(channels: list[dict]) -> dict[str, tuple[str, str]]:
    return {c["name"]: (c["unit"], c["quantity"]) for c in channels}


def test_accelerometer_volts_and_millimetres_become_si(sysdiag, tmp_path):
    """The help's example: accel_raw in volts from a 100 mV/g sensor, disp_mm in mm."""
    force, accel, disp = _truth()
    volts = accel / G * 0.1  # 100 mV per g
    raw = tmp_path / "rec.csv"
    _csv(raw, "time_s,force_N,accel_raw,disp_mm", force, volts, disp * 1e3)
    data = tmp_path / "data.h5"
    r = sysdiag("acquire", "--from", raw, "--input", "force_N", "--output", "accel_raw",
                "--output", "disp_mm", "--scale", "accel_raw:100mV/g", "--scale", "disp_mm:mm",
                "-o", data, "-q")  # fmt: skip
    assert r.code == 0, r.err
    channels, meta, u, y = _read(data)
    assert _by_name(channels) == {
        "force": ("N", "force"),
        "accel_raw": ("m/s^2", "acceleration"),
        "disp": ("m", "displacement"),
    }
    np.testing.assert_allclose(u[:, 0], force, rtol=SCALE_RTOL, atol=0)
    np.testing.assert_allclose(y[:, 0], accel, rtol=SCALE_RTOL, atol=0)
    np.testing.assert_allclose(y[:, 1], disp, rtol=SCALE_RTOL, atol=0)
    records = {c["column"]: c for c in meta["import_channels"]}
    sens = records["accel_raw"]["scale"]
    assert sens["kind"] == "sensitivity" and sens["spec"] == "100mV/g"
    assert sens["sensitivity"] == 100.0 and sens["sensitivity_unit"] == "mV/g"
    assert sens["from_unit"] == "V" and sens["unit"] == "m/s^2"
    assert records["disp_mm"]["scale"]["from_unit"] == "mm"
    assert "scale" not in records["force_N"]


@pytest.mark.parametrize(
    ("column", "spec", "factor", "unit", "quantity"),
    [
        ("accel", "g", G, "m/s^2", "acceleration"),
        ("f", "lbf", 0.45359237 * G, "N", "force"),
        ("f", "kN", 1e3, "N", "force"),
        ("x", "in", 0.0254, "m", "displacement"),
        ("x", "um", 1e-6, "m", "displacement"),
        ("f_V", "2.5N/V", 2.5, "N", "force"),
        ("f_mV", "10mV/N", 1e-3 / 10e-3, "N", "force"),
        ("u_V", "2.5", 2.5, "V", "voltage"),
    ],
)
def test_units_gains_and_factors(sysdiag, tmp_path, column, spec, factor, unit, quantity):
    u, y, _ = _truth(5)
    raw = tmp_path / "rec.csv"
    _csv(raw, f"time_s,{column},y", u, y)
    data = tmp_path / "d.h5"
    r = sysdiag("acquire", "--from", raw, "--input", column, "--output", "y",
                "--scale", f"{column}:{spec}", "-o", data, "-q")  # fmt: skip
    assert r.code == 0, r.err
    channels, _, got, _ = _read(data)
    assert (channels[0]["unit"], channels[0]["quantity"]) == (unit, quantity)
    np.testing.assert_allclose(got[:, 0], u * factor, rtol=SCALE_RTOL, atol=0)


def test_scale_in_the_config(sysdiag, tmp_path):
    force, accel, disp = _truth()
    raw = tmp_path / "rec.csv"
    _csv(raw, "time_s,force,accel,disp", force / 1e3, accel / G * 0.1, disp * 1e3)
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        "schema_version: 1\n"
        "acquire:\n"
        "  source: import\n"
        "  import:\n"
        f"    path: {raw}\n"
        "    inputs: [force]\n"
        "    outputs: [accel, disp]\n"
        "    scale: {force: kN, accel: 100mV/g, disp: mm}\n"
    )
    data = tmp_path / "d.h5"
    r = sysdiag("acquire", "-c", cfg, "-o", data, "-q")
    assert r.code == 0, r.err
    channels, _, u, y = _read(data)
    assert [c["unit"] for c in channels] == ["N", "m/s^2", "m"]
    np.testing.assert_allclose(u[:, 0], force, rtol=SCALE_RTOL, atol=0)
    np.testing.assert_allclose(y, np.c_[accel, disp], rtol=SCALE_RTOL, atol=0)
    cfg.write_text(cfg.read_text().replace("disp: mm", "disp: mmm"))
    r = sysdiag("acquire", "-c", cfg, "-o", tmp_path / "bad.h5", "-q")
    assert r.code == 2
    assert len(r.err_lines) == 1 and "acquire.import.scale.disp" in r.err
    assert "did you mean 'mm'" in r.err


@pytest.mark.parametrize(
    ("scale", "fragment"),
    [
        ("accel_raw:100mV/q", "--scale accel_raw:100mV/q: unknown unit"),
        ("accel_raw", "--scale 'accel_raw': expected NAME:SPEC"),
        ("accel_raw:0", "--scale accel_raw:0: the number must be finite and non-zero"),
        ("accel_raw:mV/g", "--scale accel_raw:mV/g: a sensitivity needs a number"),
        ("accel_raw:1g", "--scale accel_raw:1g: a number with a unit is a sensitivity"),
        ("nosuch:mm", "--scale nosuch (acquire.import.scale): 'nosuch' is not an imported"),
        ("force_N:100mV/g", "--scale force_N:100mV/g (acquire.import.scale): a sensitivity"),
    ],
)
def test_bad_scale_is_one_line_naming_option_and_channel(sysdiag, tmp_path, scale, fragment):
    force, accel, _ = _truth()
    raw = tmp_path / "rec.csv"
    _csv(raw, "time_s,force_N,accel_raw", force, accel)
    out = tmp_path / "d.h5"
    r = sysdiag("acquire", "--from", raw, "--input", "force_N", "--output", "accel_raw",
                "--scale", scale, "-o", out, "-q")  # fmt: skip
    assert r.code == 2, r.err
    assert len(r.err_lines) == 1 and fragment in r.err, r.err
    assert not out.exists()


def test_scale_needs_from(sysdiag, tmp_path):
    r = sysdiag("acquire", "--signal", "prbs", "--ts", "0.01", "--duration", "1",
                "--scale", "u:2", "-o", tmp_path / "s.csv", "-q")  # fmt: skip
    assert r.code == 2 and "--scale" in r.err


def test_quantity_clash_and_unit_clash(sysdiag, tmp_path):
    force, accel, _ = _truth()
    raw = tmp_path / "rec.csv"
    _csv(raw, "time_s,force_N,accel_raw", force, accel)
    base = ("acquire", "--from", raw, "--input", "force_N")
    r = sysdiag(*base, "--output", "accel_raw:force", "--scale", "accel_raw:100mV/g",
                "-o", tmp_path / "a.h5", "-q")  # fmt: skip
    assert r.code == 2 and "quantity is given as force" in r.err
    r = sysdiag(*base, "--output", "accel_raw:displacement:m", "--scale", "accel_raw:mm",
                "-o", tmp_path / "b.h5", "-q")  # fmt: skip
    assert r.code == 2 and "given as 'm'" in r.err
    # the quantity and unit given describe the raw column: a voltage, scaled into acceleration
    r = sysdiag(*base, "--output", "accel_raw:voltage:mV", "--scale", "accel_raw:100mV/g",
                "-o", tmp_path / "c.h5", "-q")  # fmt: skip
    assert r.code == 0, r.err
    _, _, _, y = _read(tmp_path / "c.h5")
    np.testing.assert_allclose(y[:, 0], accel * 1e-3 / 0.1 * G, rtol=SCALE_RTOL, atol=0)


def test_command_line_unit_overrides_the_file_attribute(sysdiag, tmp_path):
    force, accel, _ = _truth()
    path = tmp_path / "rec.h5"
    with h5py.File(path, "w") as f:
        f.attrs["ts"] = TS
        f.create_dataset("force", data=force).attrs["unit"] = "N"
        ds = f.create_dataset("accel", data=accel)
        ds.attrs["units"] = "g"
        ds.attrs["quantity"] = "acceleration"
    data = tmp_path / "d.h5"
    assert sysdiag("acquire", "--from", path, "--input", "force", "--output", "accel",
                   "-o", data, "-q").code == 0  # fmt: skip
    assert _by_name(_read(data)[0])["accel"] == ("g", "acceleration")
    r = sysdiag("acquire", "--from", path, "--input", "force", "--output",
                "accel:voltage:V", "-o", data, "-q")  # fmt: skip
    assert r.code == 0, r.err
    assert _by_name(_read(data)[0])["accel"] == ("V", "voltage")
    # the file's unit, scaled: g -> m/s^2
    r = sysdiag("acquire", "--from", path, "--input", "force", "--output", "accel",
                "--scale", "accel:g", "-o", data, "-q")  # fmt: skip
    assert r.code == 0, r.err
    channels, meta, _, y = _read(data)
    assert _by_name(channels)["accel"] == ("m/s^2", "acceleration")
    np.testing.assert_allclose(y[:, 0], accel * G, rtol=SCALE_RTOL, atol=0)
    assert meta["import_channels"][1]["unit_from"] == "file"


def test_signal_of_a_2d_mat_variable_with_quantity_and_scale(sysdiag, tmp_path):
    """``--output Acceleration:0`` selects a row (it is not a quantity '0'); a quantity, unit and
    scale may follow the selector."""
    force, accel, _ = _truth()
    path = tmp_path / "f16.mat"
    scipy.io.savemat(
        path, {"Force": force, "Acceleration": np.vstack([accel, -accel]), "Fs": 500.0}
    )
    data = tmp_path / "d.h5"
    r = sysdiag("acquire", "--from", path, "--input", "Force:force:N",
                "--output", "Acceleration:1", "--scale", "Acceleration:1:g",
                "-o", data, "-q")  # fmt: skip
    assert r.code == 0, r.err
    channels, _, _, y = _read(data)
    assert _by_name(channels) == {
        "Force": ("N", "force"),
        "Acceleration_1": ("m/s^2", "acceleration"),
    }
    np.testing.assert_allclose(y[:, 0], -accel * G, rtol=SCALE_RTOL, atol=0)
    r = sysdiag("acquire", "--from", path, "--input", "Force",
                "--output", "Acceleration:0:acceleration:g", "-o", data, "-q")  # fmt: skip
    assert r.code == 0, r.err
    assert _by_name(_read(data)[0])["Acceleration_0"] == ("g", "acceleration")
