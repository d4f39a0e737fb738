"""Round trips and bad inputs of the file readers behind ``open_source``."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io
from nptdms import ChannelObject, GroupObject, TdmsWriter

from sysdiag.acquire.importers import Chunk, ImportConfig, Source, open_source
from sysdiag.data import Channel
from sysdiag.errors import InputDataError

EXACT = 1e-12  # round-trip tolerance of samples and time stamps
TS = 0.002
N = 1003
CHUNK = 97  # does not divide N
DATA = Path(__file__).resolve().parents[1] / "data" / "import"


def signal(n: int = N, seed: int = 7) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Time, a sine input and a random output."""
    rng = np.random.default_rng(seed)
    t = TS * np.arange(n)
    return t, np.sin(2 * np.pi * 5.0 * t), rng.standard_normal(n)


def read_all(src: Source, chunk: int = CHUNK) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    chunks = list(src.iter_chunks(chunk))
    assert all(isinstance(c, Chunk) for c in chunks)
    assert max(len(c) for c in chunks) <= chunk
    t = np.concatenate([c.t for c in chunks])
    u = np.concatenate([c.u for c in chunks])
    y = np.concatenate([c.y for c in chunks])
    return t, u, y


def assert_round_trip(src: Source, t, u, y, time_tol: float = EXACT) -> None:
    tt, uu, yy = read_all(src)
    assert uu.shape == (len(t), 1) and yy.shape == (len(t), 1)
    np.testing.assert_allclose(tt, t, rtol=0, atol=time_tol)
    np.testing.assert_allclose(uu[:, 0], u, rtol=0, atol=EXACT)
    np.testing.assert_allclose(yy[:, 0], y, rtol=0, atol=EXACT)


def write_csv(path: Path, header: str, rows) -> Path:
    with open(path, "w") as fh:
        fh.write("# recorded on the test rig\n" + header + "\n")
        for r in rows:
            fh.write(",".join(f"{v:.17g}" if not isinstance(v, str) else v for v in r) + "\n")
    return path


# -- round trips ---------------------------------------------------------------------------------


def test_csv_round_trip_with_time_column(tmp_path):
    t, u, y = signal()
    path = write_csv(tmp_path / "rec.csv", "time_s,force_N,accel_m_s2", zip(t, u, y, strict=True))
    cfg = ImportConfig(path=str(path), inputs=["force_N"], outputs=["accel_m_s2"], units={})
    src = open_source(cfg)
    assert src.ts is None and src.meta["time_column"] == "time_s"
    assert src.inputs[0].role == "input" and src.outputs[0].role == "output"
    assert_round_trip(src, t, u, y)


def test_csv_without_time_column_uses_ts_and_indices(tmp_path):
    t, u, y = signal()
    path = write_csv(tmp_path / "rec.csv", "force,accel", zip(u, y, strict=True))
    cfg = ImportConfig(path=str(path), inputs=[0], outputs=["1"], ts=TS, units={"force": "N"})
    src = open_source(cfg)
    assert src.ts == TS and src.inputs[0] == Channel("force", "N", "force", "input")
    assert_round_trip(src, t, u, y)


def test_csv_time_in_ms_and_channel_override(tmp_path):
    t, u, y = signal()
    path = write_csv(tmp_path / "rec.csv", "t [ms],force_N,accel", zip(t * 1e3, u, y, strict=True))
    over = {"force_N": Channel("force", "N", "force"), "accel": Channel("acc", "m/s^2")}
    src = open_source(ImportConfig(path=str(path), inputs=["force_N"], outputs=["accel"]), over)
    assert src.inputs == [Channel("force", "N", "force", "input")]
    assert src.outputs == [Channel("acc", "m/s^2", "other", "output")]
    assert_round_trip(src, t, u, y, time_tol=1e-9)


def test_csv_semicolon_decimal_comma_fixture():
    cfg = ImportConfig(
        path=str(DATA / "semicolon_decimal_comma.csv"),
        time="zeit",
        inputs=["kraft_N"],
        outputs=["beschl_m_s2"],
    )
    t, u, y = read_all(open_source(cfg), 4)
    np.testing.assert_allclose(t, 0.5 * np.arange(6), atol=EXACT)
    np.testing.assert_allclose(u[:, 0], 1.25 * np.arange(6), atol=EXACT)
    np.testing.assert_allclose(y[:, 0], -0.5 * np.arange(6), atol=EXACT)


@pytest.mark.parametrize(("sep", "name"), [("\t", "rec.txt"), (" ", "rec.dat")])
def test_text_delimiters_are_sniffed(tmp_path, sep, name):
    t, u, y = signal(50)
    body = [
        f"{a!r}{sep}{b!r}{sep}{c!r}"
        for a, b, c in zip(t.tolist(), u.tolist(), y.tolist(), strict=True)
    ]
    lines = [sep.join(["time", "u", "y"]), *body]
    (tmp_path / name).write_text("\n".join(lines) + "\n")
    src = open_source(ImportConfig(path=str(tmp_path / name), inputs=["u"], outputs=["y"]))
    assert_round_trip(src, t, u, y)


def test_hdf5_round_trip_with_attrs(tmp_path):
    t, u, y = signal()
    path = tmp_path / "rec.h5"
    with h5py.File(path, "w") as f:
        g = f.create_group("run1")
        g.create_dataset("force", data=u).attrs["unit"] = "N"
        g.create_dataset("accel", data=y[:, None])  # (n, 1)
        g.attrs["ts"] = TS
    src = open_source(ImportConfig(path=str(path), inputs=["/run1/force"], outputs=["accel"]))
    assert src.ts == TS and src.n_samples == N and src.inputs[0].unit == "N"
    assert_round_trip(src, t, u, y)


def test_hdf5_dataset_artifact_layout(tmp_path):
    t, u, y = signal()
    path = tmp_path / "data.h5"
    with h5py.File(path, "w") as f:
        f.attrs["kind"] = "dataset"
        f.attrs["ts"] = TS
        f.create_dataset("time", data=t)
        f.create_dataset("u", data=u[:, None])
        f.create_dataset("y", data=np.column_stack([np.zeros(N), y]))
    src = open_source(ImportConfig(path=str(path), inputs=["u:0"], outputs=["y:1"]))
    assert src.meta["time_column"] == "time"
    assert_round_trip(src, t, u, y)


def test_mat_round_trip(tmp_path):
    t, u, y = signal()
    path = tmp_path / "rec.mat"
    scipy.io.savemat(path, {"t": t, "force": u[:, None], "acc": y[None, :], "both": np.c_[u, y]})
    src = open_source(ImportConfig(path=str(path), inputs=["force"], outputs=["acc"]))
    assert_round_trip(src, t, u, y)
    src = open_source(ImportConfig(path=str(path), inputs=["both:0"], outputs=["both:1"]))
    assert_round_trip(src, t, u, y)


def test_tdms_round_trip_with_wf_increment(tmp_path):
    t, u, y = signal()
    path = tmp_path / "rec.tdms"
    half = N // 2
    with TdmsWriter(path) as w:
        props = {"wf_increment": TS, "wf_start_offset": 0.0, "unit_string": "N"}
        w.write_segment(
            [
                GroupObject("daq"),
                ChannelObject("daq", "force", u[:half], properties=props),
                ChannelObject("daq", "accel", y[:half]),
            ]
        )
        w.write_segment(
            [ChannelObject("daq", "force", u[half:]), ChannelObject("daq", "accel", y[half:])]
        )
    src = open_source(ImportConfig(path=str(path), inputs=["daq/force"], outputs=["accel"]))
    assert src.ts == TS and src.n_samples == N and src.inputs[0].unit == "N"
    assert_round_trip(src, t, u, y)


def write_lvm(path: Path, t, u, y, x_column: bool = True) -> Path:
    """A minimal LabVIEW measurement file (writer version 2, tab separated)."""
    head = [
        "LabVIEW Measurement\t",
        "Writer_Version\t2",
        "Reader_Version\t2",
        "Separator\tTab",
        "Decimal_Separator\t.",
        "Multi_Headings\tNo",
        f"X_Columns\t{'One' if x_column else 'No'}",
        "Time_Pref\tRelative",
        "Operator\ttest",
        "Date\t2024/05/17",
        "Time\t10:15:00.000",
        "***End_of_Header***\t",
        "\t",
        "Channels\t2\t",
        f"Samples\t{len(t)}\t{len(t)}\t",
        "Y_Unit_Label\tN\tm/s^2\t",
        "X_Dimension\tTime\tTime\t",
        "X0\t0.0000000000000000E+0\t0.0000000000000000E+0\t",
        f"Delta_X\t{TS!r}\t{TS!r}\t",
        "***End_of_Header***\t",
        ("X_Value\t" if x_column else "") + "force\taccel\tComment",
    ]
    rows = [
        (f"{a!r}\t" if x_column else "") + f"{b!r}\t{c!r}"
        for a, b, c in zip(t.tolist(), u.tolist(), y.tolist(), strict=True)
    ]
    path.write_text("\r\n".join(head + rows) + "\r\n")
    return path


@pytest.mark.parametrize("x_column", [True, False])
def test_lvm_round_trip(tmp_path, x_column):
    t, u, y = signal()
    path = write_lvm(tmp_path / "rec.lvm", t, u, y, x_column)
    src = open_source(ImportConfig(path=str(path), inputs=["force"], outputs=["accel"]))
    assert src.ts == TS and src.inputs[0].unit == "N" and src.outputs[0].unit == "m/s^2"
    assert_round_trip(src, t, u, y, time_tol=EXACT if x_column else 1e-12)


def test_lvm_fixture_decimal_comma():
    src = open_source(ImportConfig(path=str(DATA / "sample.lvm"), inputs=[1], outputs=["accel"]))
    t, u, y = read_all(src, 3)
    np.testing.assert_allclose(t, 0.01 * np.arange(8), atol=EXACT)
    np.testing.assert_allclose(u[:, 0], np.arange(8.0), atol=EXACT)
    np.testing.assert_allclose(y[:, 0], -2.5 * np.arange(8), atol=EXACT)


# -- bad inputs ----------------------------------------------------------------------------------


def expect(cfg: ImportConfig, fragment: str, iterate: bool = False) -> str:
    with pytest.raises(InputDataError) as info:
        src = open_source(cfg)
        if iterate:
            read_all(src)
    message = info.value.message
    assert fragment in message, message
    assert "\n" not in message
    return message


def test_missing_file(tmp_path):
    expect(ImportConfig(path=str(tmp_path / "rec.csv"), outputs=["y"]), "rec.csv: no such file")


def test_unknown_suffix(tmp_path):
    (tmp_path / "rec.xyz").write_text("t,y\n0,1\n")
    expect(ImportConfig(path=str(tmp_path / "rec.xyz"), outputs=["y"]), "unknown file type '.xyz'")


def test_missing_column_did_you_mean(tmp_path):
    path = write_csv(tmp_path / "rec.csv", "time_s,force,accel", [(0, 1, 2), (1, 2, 3)])
    expect(
        ImportConfig(path=str(path), inputs=["force_N"], outputs=["accel"]),
        "rec.csv: no column 'force_N' (columns: time_s, force, accel; did you mean 'force'?)",
    )


def test_text_in_numeric_column_names_row(tmp_path):
    rows = [(TS * k, 1.0, 2.0) for k in range(30)]
    rows[16] = (TS * 16, 1.0, "abc")
    path = write_csv(tmp_path / "rec.csv", "time_s,force_N,accel_m_s2", rows)
    cfg = ImportConfig(path=str(path), inputs=["force_N"], outputs=["accel_m_s2"], chunk_size=7)
    expect(cfg, "rec.csv: column 'accel_m_s2' row 17: 'abc' is not a number", iterate=True)


def test_no_time_column_and_no_ts(tmp_path):
    path = write_csv(tmp_path / "rec.csv", "force,accel", [(1, 2), (2, 3)])
    expect(ImportConfig(path=str(path), inputs=["force"], outputs=["accel"]), "no sample time")


def test_header_row_required_when_header_true(tmp_path):
    path = write_csv(tmp_path / "rec.csv", "0,1,2", [(1, 2, 3)])
    expect(ImportConfig(path=str(path), outputs=[1], ts=1.0, header=True), "has no header row")
    _, _, y = read_all(open_source(ImportConfig(path=str(path), outputs=[1], ts=1.0)))
    assert y[:, 0].tolist() == [1.0, 2.0]  # auto: a numeric first row is data


def test_ragged_row_names_line(tmp_path):
    path = tmp_path / "rec.csv"
    path.write_text("t,u,y\n0,1,2\n1,2,3,4\n")
    expect(ImportConfig(path=str(path), inputs=["u"], outputs=["y"]), "line 3", iterate=True)


def test_truncated_hdf5(tmp_path):
    path = tmp_path / "rec.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("u", data=np.arange(5000.0))
        f.create_dataset("y", data=np.arange(5000.0))
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    expect(ImportConfig(path=str(path), inputs=["u"], outputs=["y"], ts=1.0), "rec.h5: not an HDF5")


def test_hdf5_missing_dataset(tmp_path):
    path = tmp_path / "rec.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("data/force", data=np.arange(10.0))
        f.create_dataset("data/accel", data=np.arange(10.0))
    expect(
        ImportConfig(path=str(path), inputs=["data/force"], outputs=["acc"], ts=1.0),
        "rec.h5: no dataset 'acc' (datasets: /data/accel, /data/force; did you mean",
    )


def test_hdf5_length_mismatch(tmp_path):
    path = tmp_path / "rec.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("u", data=np.arange(10.0))
        f.create_dataset("y", data=np.arange(11.0))
    expect(
        ImportConfig(path=str(path), inputs=["u"], outputs=["y"], ts=1.0),
        "rec.h5: 'y' has 11 samples but 'u' has 10",
    )


def test_mat_missing_variable_and_garbage(tmp_path):
    path = tmp_path / "rec.mat"
    scipy.io.savemat(path, {"force": np.arange(5.0), "accel": np.arange(5.0)})
    expect(
        ImportConfig(path=str(path), inputs=["force"], outputs=["acel"], ts=1.0),
        "rec.mat: no variable 'acel' (variables: accel, force; did you mean 'accel'?)",
    )
    path.write_bytes(b"not a mat file at all" * 10)
    expect(ImportConfig(path=str(path), outputs=["y"], ts=1.0), "rec.mat: not a MATLAB .mat file")


def test_tdms_missing_channel(tmp_path):
    path = tmp_path / "rec.tdms"
    with TdmsWriter(path) as w:
        w.write_segment([ChannelObject("g", "force", np.arange(5.0))])
    expect(
        ImportConfig(path=str(path), outputs=["forc"], ts=1.0),
        "rec.tdms: no channel 'forc' (channels: g/force; did you mean",
    )


def test_lvm_bad_cell_and_bad_magic(tmp_path):
    t, u, y = signal(20)
    path = write_lvm(tmp_path / "rec.lvm", t, u, y)
    text = path.read_text().replace(f"\t{u[11].item()!r}\t", "\tx1\t")
    path.write_text(text)
    cfg = ImportConfig(path=str(path), inputs=["force"], outputs=["accel"])
    expect(cfg, "rec.lvm: column 'force' row 12: 'x1' is not a number", iterate=True)
    path.write_text("time\tforce\n0\t1\n")
    expect(cfg, "rec.lvm: not a LabVIEW measurement file")


# -- chunked reading -----------------------------------------------------------------------------


def test_hdf5_million_samples_streams_in_bounded_memory(tmp_path):
    n, chunk = 1_000_000, 65536
    path = tmp_path / "big.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("u", data=np.sin(np.arange(n) * 1e-3), chunks=(chunk,))
        f.create_dataset("y", data=np.cos(np.arange(n) * 1e-3), chunks=(chunk,))
    src = open_source(ImportConfig(path=str(path), inputs=["u"], outputs=["y"], ts=1e-3))
    chunk_bytes = chunk * 8 * 3  # t, u and y of one chunk
    tracemalloc.start()
    try:
        total, acc = 0, 0.0
        for c in src.iter_chunks(chunk):
            total += len(c)
            acc += float(c.y.sum())
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert total == n
    assert peak < 10 * chunk_bytes, f"peak {peak / 1e6:.1f} MB"


def test_rows_longer_than_the_header_are_an_error(tmp_path):
    path = tmp_path / "rec.csv"
    path.write_text("t,u,y\n0,1,2,3\n1,2,3,4\n")
    cfg = ImportConfig(path=str(path), inputs=["u"], outputs=["y"], chunk_size=1)
    expect(cfg, "rec.csv: rows 1-2: a row has more fields than the 3 columns", iterate=True)


def test_trailing_delimiters_are_harmless(tmp_path):
    path = tmp_path / "rec.csv"
    path.write_text("t,u,y\n0,1,2,\n1,2,3,\n")
    t, u, y = read_all(open_source(ImportConfig(path=str(path), inputs=["u"], outputs=["y"])))
    np.testing.assert_array_equal(np.c_[t, u, y], [[0, 1, 2], [1, 2, 3]])


def test_lvm_two_segments_and_comma_separator(tmp_path):
    seg = "Channels\t2\t\nDelta_X\t0.1\t0.1\t\n***End_of_Header***\t\nX_Value\tu\ty\tComment\n"
    head = "LabVIEW Measurement\t\nSeparator\tTab\n***End_of_Header***\t\n\n"
    text = head + seg + "0\t1\t2\n0.1\t2\t3\n\n" + seg + "0.2\t3\t4\n"
    (tmp_path / "seg.lvm").write_text(text)
    cfg = ImportConfig(path=str(tmp_path / "seg.lvm"), inputs=["u"], outputs=["y"])
    t, u, y = read_all(open_source(cfg), 2)
    np.testing.assert_array_equal(np.c_[t, u, y], [[0, 1, 2], [0.1, 2, 3], [0.2, 3, 4]])
    text = "LabVIEW Measurement,\nSeparator,Comma\n***End_of_Header***,\nChannels,1,\n"
    text += "Delta_X,0.5,\n***End_of_Header***,\ny,Comment\n1\n2\n"
    (tmp_path / "c.lvm").write_text(text)
    src = open_source(ImportConfig(path=str(tmp_path / "c.lvm"), outputs=["y"]))
    t, _, y = read_all(src)
    assert src.ts == 0.5 and t.tolist() == [0.0, 0.5] and y[:, 0].tolist() == [1.0, 2.0]
