"""Fuzzing the readers: whatever the bytes, only sysdiag errors (or success) come out."""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

import h5py
import numpy as np
import scipy.io
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nptdms import ChannelObject, TdmsWriter

from sysdiag.acquire.checks import ChecksConfig, check_and_repair
from sysdiag.acquire.importers import ImportConfig, open_source
from sysdiag.acquire.repairs import RepairConfig
from sysdiag.errors import SysdiagError

SUFFIXES = [".csv", ".h5", ".mat", ".tdms", ".lvm", ".npy"]
FUZZ = settings(
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
STRICT = (ChecksConfig(), RepairConfig())
LENIENT = (
    ChecksConfig(nan="interpolate", nonuniform="resample", clipping="warn", constant="warn"),
    RepairConfig(detrend=True, decimate=2),
)


def exercise(path: Path, **cfg) -> None:
    """Open, check and stream the file under both policies; only SysdiagError may escape."""
    for checks, repair in (STRICT, LENIENT):
        try:
            src = open_source(ImportConfig(path=str(path), chunk_size=7, **cfg))
            out, report = check_and_repair(src, checks, repair)
            for chunk in out.iter_chunks(5):
                assert chunk.u.shape[0] == chunk.y.shape[0] == len(chunk.t)
            report.to_dict()
        except SysdiagError:
            pass


def fuzz_file(suffix: str, data: bytes, **cfg) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"rec{suffix}"
        path.write_bytes(data)
        exercise(path, **cfg)


def valid_bytes(suffix: str) -> bytes:
    """A small valid file of each format with t, u, y."""
    t = 0.01 * np.arange(40)
    u, y = np.sin(t * 7), np.cos(t * 3)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"v{suffix}"
        if suffix == ".csv":
            buf = io.StringIO()
            np.savetxt(buf, np.c_[t, u, y], delimiter=",", header="t,u,y", comments="")
            path.write_text(buf.getvalue())
        elif suffix == ".h5":
            with h5py.File(path, "w") as f:
                for name, v in (("t", t), ("u", u), ("y", y)):
                    f.create_dataset(name, data=v)
        elif suffix == ".mat":
            scipy.io.savemat(path, {"t": t, "u": u, "y": y})
        elif suffix == ".npy":
            np.save(path, np.vstack([t, u, y]))
        elif suffix == ".tdms":
            with TdmsWriter(path) as w:
                props = {"wf_increment": 0.01}
                w.write_segment(
                    [ChannelObject("g", "u", u, properties=props), ChannelObject("g", "y", y)]
                )
        else:
            head = "LabVIEW Measurement\t\nSeparator\tTab\nDecimal_Separator\t.\n"
            head += "***End_of_Header***\t\n\nChannels\t2\t\nDelta_X\t0.01\t0.01\t\n"
            head += "***End_of_Header***\t\nX_Value\tu\ty\tComment\n"
            rows = "".join(f"{a}\t{b}\t{c}\n" for a, b, c in zip(t, u, y, strict=True))
            path.write_text(head + rows)
        return path.read_bytes()


VALID = {s: valid_bytes(s) for s in SUFFIXES}
CHANNELS = {"inputs": ["u"], "outputs": ["y"]}
NPY_CHANNELS = {"inputs": ["1"], "outputs": ["2"]}  # .npy signals are selected by index


def channels(suffix: str) -> dict:
    return NPY_CHANNELS if suffix == ".npy" else CHANNELS


@FUZZ
@given(suffix=st.sampled_from(SUFFIXES), data=st.binary(max_size=3000))
def test_random_bytes(suffix, data):
    fuzz_file(suffix, data, ts=0.01, **channels(suffix))


@FUZZ
@given(
    suffix=st.sampled_from(SUFFIXES),
    cut=st.floats(0.0, 1.0),
    flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=8),
)
def test_truncated_and_corrupted_valid_files(suffix, cut, flips):
    raw = bytearray(VALID[suffix])
    for where, value in flips:
        raw[min(int(where * len(raw)), len(raw) - 1)] = value
    cfg = {**channels(suffix), **({"time": 0} if suffix == ".npy" else {})}
    fuzz_file(suffix, bytes(raw[: max(1, int(cut * len(raw)) + 1)]), **cfg)


CELL = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**20), 10**20).map(str),
    st.sampled_from(["", "NaN", "nan", "inf", "-inf", "abc", "1,5", '"2"', "1e400", "True", " 3 "]),
    st.text(alphabet="0123456789.-eE,;\t \"'#x", max_size=6),
)
NAMES = st.sampled_from(["t", "time_s", "u", "y", "x", "", "a b", "u", '"y"', "t [ms]"])


@FUZZ
@given(
    sep=st.sampled_from([",", ";", "\t", " "]),
    header=st.lists(NAMES, min_size=1, max_size=5),
    rows=st.lists(st.lists(CELL, min_size=0, max_size=6), max_size=25),
    comment=st.booleans(),
    ts=st.sampled_from([None, 0.01]),
)
def test_random_csv_text(sep, header, rows, comment, ts):
    lines = (["# comment line"] if comment else []) + [sep.join(header)]
    lines += [sep.join(r) for r in rows]
    data = ("\n".join(lines) + "\n").encode("utf-8", "surrogatepass")
    fuzz_file(".csv", data, ts=ts, **CHANNELS)


@FUZZ
@given(
    rows=st.lists(
        st.tuples(st.floats(-1e3, 1e3), st.floats(allow_nan=True), st.floats(allow_nan=True)),
        min_size=0,
        max_size=40,
    )
)
def test_random_numeric_csv_through_the_checks(rows):
    text = "t,u,y\n" + "".join(f"{a!r},{b!r},{c!r}\n" for a, b, c in rows)
    fuzz_file(".csv", text.encode(), **CHANNELS)
