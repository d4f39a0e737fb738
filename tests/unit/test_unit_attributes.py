"""Units and quantities from the file's own attributes (TDMS properties, LVM header, HDF5
attributes, MAT ``units`` variables), their precedence, and the conversion table of sensor
scaling."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest
import scipy.io
from nptdms import ChannelObject, TdmsWriter

from sysdiag.acquire.importers import ImportConfig, open_source
from sysdiag.acquire.scaling import apply_scale, parse_scale
from sysdiag.acquire.units import CONVERSIONS, normalize_unit
from sysdiag.errors import ConfigError

N, TS = 500, 0.01
G = 9.80665
#: Relative error of a scaled sample against its truth (float64 rounding of one product).
SCALE_RTOL = 1e-12


def _signals(seed: int = 11) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.standard_normal(N), rng.standard_normal(N)


def _units(src) -> list[tuple[str, str, str]]:
    return [(c.name, c.unit, c.quantity) for c in [*src.inputs, *src.outputs]]


def _data(src) -> tuple[np.ndarray, np.ndarray]:
    chunks = list(src.iter_chunks(128))
    return np.vstack([c.u for c in chunks]), np.vstack([c.y for c in chunks])


# -- TDMS -----------------------------------------------------------------------------------------


def _tdms(path, force_props: dict, accel_props: dict) -> None:
    u, y = _signals()
    with TdmsWriter(path) as w:
        w.write_segment(
            [
                ChannelObject("daq", "force", u, properties={"wf_increment": TS, **force_props}),
                ChannelObject("daq", "accel", y, properties={"wf_increment": TS, **accel_props}),
            ]
        )


def test_tdms_unit_string_and_unit_description(tmp_path):
    path = tmp_path / "r.tdms"
    _tdms(
        path,
        {"unit_string": "Newtons"},
        {"unit_string": "", "NI_UnitDescription": "m/s^2", "quantity": "Acceleration"},
    )
    src = open_source(ImportConfig(path=str(path), inputs=["force"], outputs=["accel"]))
    assert _units(src) == [("force", "N", "force"), ("accel", "m/s^2", "acceleration")]
    assert [c["unit_from"] for c in src.meta["import_channels"]] == ["file", "file"]


def test_tdms_quantity_property_without_a_unit(tmp_path):
    path = tmp_path / "r.tdms"
    _tdms(path, {}, {"quantity": "velocity"})
    src = open_source(ImportConfig(path=str(path), inputs=["force"], outputs=["accel"]))
    assert _units(src)[1] == ("accel", "", "velocity")


def test_tdms_millivolts_scaled_by_sensitivity(tmp_path):
    path = tmp_path / "r.tdms"
    _tdms(path, {"unit_string": "N"}, {"unit_string": "mV"})
    cfg = ImportConfig(
        path=str(path), inputs=["force"], outputs=["accel"], scale={"accel": "100mV/g"}
    )
    src = open_source(cfg)
    assert _units(src)[1] == ("accel", "m/s^2", "acceleration")
    _, y = _data(src)
    np.testing.assert_allclose(y[:, 0], _signals()[1] * 1e-3 / 0.1 * G, rtol=SCALE_RTOL, atol=0)
    assert src.meta["import_channels"][1]["scale"]["from_unit"] == "mV"


def test_sensitivity_of_a_channel_not_in_volts_is_an_error(tmp_path):
    path = tmp_path / "r.tdms"
    _tdms(path, {"unit_string": "N"}, {"unit_string": "g"})
    cfg = ImportConfig(
        path=str(path), inputs=["force"], outputs=["accel"], scale={"accel": "100mV/g"}
    )
    with pytest.raises(ConfigError, match=r"--scale accel:100mV/g .*channel is in 'g'"):
        open_source(cfg)


# -- LVM ------------------------------------------------------------------------------------------


def _lvm(path, units: str) -> None:
    u, y = _signals()
    head = [
        "LabVIEW Measurement\t",
        "Writer_Version\t2",
        "Separator\tTab",
        "Decimal_Separator\t.",
        "***End_of_Header***\t",
        "Channels\t2\t",
        f"Y_Unit_Label\t{units}\t",
        f"Delta_X\t{TS!r}\t{TS!r}\t",
        "***End_of_Header***\t",
        "X_Value\tforce\taccel_raw\tComment",
    ]
    pairs = enumerate(zip(u.tolist(), y.tolist(), strict=True))
    rows = [f"{TS * k!r}\t{a!r}\t{b!r}" for k, (a, b) in pairs]
    path.write_text("\n".join(head + rows) + "\n")


def test_lvm_y_unit_label(tmp_path):
    path = tmp_path / "r.lvm"
    _lvm(path, "Newtons\tVolts")
    src = open_source(ImportConfig(path=str(path), inputs=["force"], outputs=["accel_raw"]))
    assert _units(src) == [("force", "N", "force"), ("accel_raw", "V", "voltage")]


def test_command_line_unit_overrides_lvm_label(tmp_path):
    path = tmp_path / "r.lvm"
    _lvm(path, "N\tV")
    cfg = ImportConfig(
        path=str(path),
        inputs=["force"],
        outputs=["accel_raw"],
        units={"force": "kN"},
        quantities={"accel_raw": "acceleration"},
        scale={"accel_raw": "1V/g"},
    )
    src = open_source(cfg)
    assert _units(src) == [("force", "kN", "force"), ("accel_raw", "m/s^2", "acceleration")]
    assert src.meta["import_channels"][0]["unit_from"] == "given"


# -- HDF5 -----------------------------------------------------------------------------------------


def test_hdf5_units_and_quantity_attributes(tmp_path):
    u, y = _signals()
    path = tmp_path / "r.h5"
    with h5py.File(path, "w") as f:
        g = f.create_group("rec")
        g.attrs["fs"] = 1 / TS
        g.create_dataset("force", data=u).attrs["units"] = np.bytes_("lbf")
        ds = g.create_dataset("disp_mm", data=y)
        ds.attrs["unit"] = "mm"
        ds.attrs["quantity"] = "displacement"
    cfg = ImportConfig(path=str(path), inputs=["force"], outputs=["disp_mm"])
    src = open_source(cfg)
    assert _units(src) == [("force", "lbf", "force"), ("disp", "mm", "displacement")]
    scaled = open_source(cfg.model_copy(update={"scale": {"force": "lbf", "disp_mm": "mm"}}))
    assert _units(scaled) == [("force", "N", "force"), ("disp", "m", "displacement")]
    got_u, got_y = _data(scaled)
    np.testing.assert_allclose(got_u[:, 0], u * 0.45359237 * G, rtol=SCALE_RTOL, atol=0)
    np.testing.assert_allclose(got_y[:, 0], y * 1e-3, rtol=SCALE_RTOL, atol=0)


def test_file_attribute_overrides_name_suffix(tmp_path):
    u, y = _signals()
    path = tmp_path / "r.h5"
    with h5py.File(path, "w") as f:
        f.attrs["ts"] = TS
        f.create_dataset("u_V", data=u)
        f.create_dataset("y_m", data=y).attrs["unit"] = "mm"
    src = open_source(ImportConfig(path=str(path), inputs=["u_V"], outputs=["y_m"]))
    assert [(c.unit, c.quantity) for c in [*src.inputs, *src.outputs]] == [
        ("V", "voltage"),
        ("mm", "displacement"),
    ]
    assert [c["unit_from"] for c in src.meta["import_channels"]] == ["name", "file"]


# -- MAT ------------------------------------------------------------------------------------------


def test_mat_units_struct_with_a_cell_for_a_2d_variable(tmp_path):
    u, y = _signals()
    path = tmp_path / "r.mat"
    units = {"force": "N", "acc": np.array(["g", "m/s^2"], dtype=object)}
    scipy.io.savemat(path, {"force": u, "acc": np.vstack([y, 2 * y]), "Fs": 1 / TS, "units": units})
    cfg = ImportConfig(path=str(path), inputs=["force"], outputs=["acc:0", "acc:1"])
    assert _units(open_source(cfg)) == [
        ("force", "N", "force"),
        ("acc_0", "g", "acceleration"),
        ("acc_1", "m/s^2", "acceleration"),
    ]


def test_mat_units_cell_aligned_with_names(tmp_path):
    u, y = _signals()
    path = tmp_path / "r.mat"
    scipy.io.savemat(
        path,
        {
            "force": u,
            "pitch": y,
            "ts": TS,
            "names": np.array(["force", "pitch"], dtype=object),
            "units": np.array(["N", "deg"], dtype=object),
            "quantities": np.array(["force", "angle"], dtype=object),
        },
    )
    cfg = ImportConfig(path=str(path), inputs=["force"], outputs=["pitch"], scale={"pitch": "deg"})
    src = open_source(cfg)
    assert _units(src) == [("force", "N", "force"), ("pitch", "rad", "angle")]
    np.testing.assert_allclose(_data(src)[1][:, 0], y * math.pi / 180, rtol=SCALE_RTOL, atol=0)


def _mat73_char(f, name: str, text: str):
    ds = f.create_dataset(name, data=np.array([ord(c) for c in text], dtype="<u2")[:, None])
    ds.attrs["MATLAB_class"] = np.bytes_("char")
    return ds


def test_mat73_units_struct(tmp_path):
    u, y = _signals()
    path = tmp_path / "r73.mat"
    with h5py.File(path, "w") as f:
        for name, vec in (("force", u), ("disp", y)):
            f.create_dataset(name, data=vec[None, :]).attrs["MATLAB_class"] = np.bytes_("double")
        f.create_dataset("ts", data=np.array([[TS]])).attrs["MATLAB_class"] = np.bytes_("double")
        group = f.create_group("units")
        group.attrs["MATLAB_class"] = np.bytes_("struct")
        _mat73_char(group, "force", "kN")
        _mat73_char(group, "disp", "mm")
    src = open_source(ImportConfig(path=str(path), inputs=["force"], outputs=["disp"]))
    assert _units(src) == [("force", "kN", "force"), ("disp", "mm", "displacement")]


# -- the table ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "unit"),
    [("Volts", "V"), ("m/s2", "m/s^2"), ("m/s²", "m/s^2"), ("µm", "um"), ("Deg C", "degC"),
     ("Newtons", "N"), ("mV", "mV"), ("MV", "MV"), ("furlong", "furlong"), (" N ", "N")],
)  # fmt: skip
def test_normalize_unit(text, unit):
    assert normalize_unit(text) == unit


@pytest.mark.parametrize(
    ("spec", "factor", "unit"),
    [
        ("100mV/g", G / 0.1, "m/s^2"),
        ("1V/(m/s^2)", 1.0, "m/s^2"),
        ("10.2 mV/N", 1 / 10.2e-3, "N"),
        ("2mV/lbf", 0.45359237 * G / 2e-3, "N"),
        ("20mm/V", 0.02, "m"),
        ("1 m/s^2/V", 1.0, "m/s^2"),
        ("psi", 0.45359237 * G / 0.0254**2, "Pa"),
        ("rpm", 2 * math.pi / 60, "rad/s"),
        ("-1", -1.0, "V"),
    ],
)
def test_scale_factors(spec, factor, unit):
    got = apply_scale(parse_scale(spec), "V")
    assert math.isclose(got.factor, factor, rel_tol=SCALE_RTOL) and got.unit == unit


def test_every_conversion_targets_its_own_si_unit():
    for unit, (si, factor, quantity) in CONVERSIONS.items():
        assert CONVERSIONS[si] == (si, 1.0, quantity), unit
        assert math.isfinite(factor) and factor > 0, unit


def test_a_scale_for_no_imported_channel(tmp_path):
    path = tmp_path / "r.lvm"
    _lvm(path, "N\tV")
    cfg = ImportConfig(path=str(path), inputs=["force"], outputs=["accel_raw"], scale={"acc": "g"})
    with pytest.raises(ConfigError, match="'acc' is not an imported channel"):
        open_source(cfg)


def test_scale_of_a_system_channel(tmp_path):
    """A channel of the config's system block names the dataset channel: a scale must reach its
    unit."""
    from sysdiag.data import Channel

    path = tmp_path / "r.lvm"
    _lvm(path, "N\tV")
    cfg = ImportConfig(
        path=str(path), inputs=["force"], outputs=["accel_raw"], scale={"accel_raw": "100mV/g"}
    )
    system = {"accel_raw": Channel("accel", "m/s^2", "acceleration")}
    src = open_source(cfg, system)
    assert _units(src)[1] == ("accel", "m/s^2", "acceleration")
    np.testing.assert_allclose(_data(src)[1][:, 0], _signals()[1] / 0.1 * G, rtol=SCALE_RTOL)
    with pytest.raises(ConfigError, match="system channel is in 'g'"):
        open_source(cfg, {"accel_raw": Channel("accel", "g", "acceleration")})
