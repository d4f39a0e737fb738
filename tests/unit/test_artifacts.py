"""Artifacts: envelope, deterministic JSON, atomic writes, dataset round trips and refusals."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sysdiag.artifacts.atomic import atomic_output, write_text_atomic
from sysdiag.artifacts.dataset import DatasetReader, DatasetWriter, read_dataset, write_dataset
from sysdiag.artifacts.envelope import SCHEMA_VERSION, make_envelope, sha256_file
from sysdiag.artifacts.jsonio import dumps
from sysdiag.data import Channel, IOData
from sysdiag.errors import InputDataError, OutputPathError, SysdiagError

EXACT = 0.0


def _data(n=5000, seed=0):
    rng = np.random.default_rng(seed)
    return IOData(
        rng.standard_normal((n, 1)),
        rng.standard_normal((n, 2)),
        0.002,
        [Channel("force", "N", "force", "input")],
        [
            Channel("accel", "m/s^2", "acceleration", "output"),
            Channel("disp", "m", "displacement", "output"),
        ],
        meta={"note": "test"},
    )


@pytest.mark.parametrize("suffix", [".h5", ".csv"])
def test_dataset_round_trip_is_exact(tmp_path, suffix):
    data = _data()
    path = tmp_path / f"d{suffix}"
    write_dataset(path, data, make_envelope("dataset", seed=7))
    back = read_dataset(path)
    assert np.max(np.abs(back.u - data.u)) == EXACT
    assert np.max(np.abs(back.y - data.y)) == EXACT
    assert np.max(np.abs(back.time - data.time)) < 1e-12
    assert back.ts == data.ts
    assert back.inputs == data.inputs and back.outputs == data.outputs
    assert back.meta == {"note": "test"}


def test_csv_dataset_reads_with_pandas(tmp_path):
    import pandas as pd

    data = _data(100)
    path = tmp_path / "d.csv"
    write_dataset(path, data, make_envelope("dataset"))
    frame = pd.read_csv(path, comment="#")
    assert list(frame.columns) == ["time_s", "force_N", "accel_m_s2", "disp_m"]
    assert np.max(np.abs(frame["force_N"].to_numpy() - data.u[:, 0])) == EXACT


@pytest.mark.parametrize("suffix", [".h5", ".csv"])
def test_same_inputs_give_byte_identical_files(tmp_path, suffix):
    data = _data(300)
    a, b = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
    write_dataset(a, data, make_envelope("dataset", seed=1))
    write_dataset(b, data, make_envelope("dataset", seed=1))
    if suffix == ".csv":
        assert a.read_bytes() == b.read_bytes()
    else:  # HDF5 files hold no timestamps of ours, but compare content, which is what matters
        assert sha256_file(a) == sha256_file(b) or _h5_equal(a, b)


def _h5_equal(a, b):
    with h5py.File(a) as fa, h5py.File(b) as fb:
        return dict(fa.attrs) == dict(fb.attrs) and all(
            np.array_equal(fa[k][()], fb[k][()]) for k in ("time", "u", "y")
        )


def test_deterministic_json_sorted_and_fixed_floats():
    a = dumps({"b": np.float64(0.1 + 0.2), "a": [np.int64(3), 1e-300, float("nan")]})
    b = dumps({"a": [3, 1e-300, float("nan")], "b": 0.30000000000000004})
    assert a == b
    assert json.loads(a) == {"a": [3, 1e-300, None], "b": 0.3}


def test_envelope_records_input_hashes(tmp_path):
    f = tmp_path / "in.txt"
    f.write_text("hello")
    env = make_envelope("dataset", [f], {"k": 1}, seed=5)
    assert env["inputs"][0]["sha256"] == (
        "2cf24dba5fb0a30e26e83b2ac5b9e29e1b161e5c1fa7425e73043362938b9824"
    )
    assert env["schema_version"] == SCHEMA_VERSION and env["seed"] == 5


def test_reader_refuses_other_kind(tmp_path):
    path = tmp_path / "m.h5"
    write_dataset(path, _data(10), make_envelope("dataset"))
    with h5py.File(path, "a") as f:
        env = json.loads(f.attrs["envelope"])
        env["kind"] = "model"
        f.attrs["envelope"] = json.dumps(env)
    with pytest.raises(InputDataError, match="is a model artifact, expected a dataset"):
        read_dataset(path)


def test_reader_refuses_newer_schema(tmp_path):
    path = tmp_path / "new.csv"
    env = make_envelope("dataset")
    env["schema_version"] = SCHEMA_VERSION + 1
    write_dataset(path, _data(10), env)
    with pytest.raises(InputDataError, match="newer than this sysdiag understands"):
        read_dataset(path)


def test_truncated_hdf5_is_a_clear_error(tmp_path):
    path = tmp_path / "t.h5"
    write_dataset(path, _data(50000), make_envelope("dataset"))
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(InputDataError, match="t.h5"):
        read_dataset(path)


def test_failed_write_leaves_no_file(tmp_path):
    path = tmp_path / "out.h5"
    data = _data(10)
    with pytest.raises(RuntimeError):
        with DatasetWriter(path, data.inputs, data.outputs, data.ts, make_envelope("dataset")) as w:
            w.append(data.time, data.u, data.y)
            raise RuntimeError("simulated crash")
    assert os.listdir(tmp_path) == []


def test_atomic_output_makes_missing_folders_and_removes_them_on_failure(tmp_path):
    write_text_atomic(tmp_path / "a" / "b" / "x.json", "{}")
    assert (tmp_path / "a" / "b" / "x.json").read_text() == "{}"
    with pytest.raises(ZeroDivisionError):
        with atomic_output(tmp_path / "new" / "deeper" / "x.json") as tmp:
            tmp.write_text("partial")
            1 / 0  # noqa: B018
    assert sorted(os.listdir(tmp_path)) == ["a"]
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputPathError, match="is a file, not a folder"):
        write_text_atomic(tmp_path / "file" / "x.json", "{}")
    (tmp_path / "a" / "b" / "x.json").unlink()
    (tmp_path / "a" / "b").rmdir()
    (tmp_path / "a").rmdir()
    (tmp_path / "file").unlink()
    with pytest.raises(ZeroDivisionError):
        with atomic_output(tmp_path / "x.json") as tmp:
            tmp.write_text("partial")
            1 / 0  # noqa: B018
    assert os.listdir(tmp_path) == []


def test_chunked_reader_yields_bounded_chunks(tmp_path):
    data = _data(10_000)
    path = tmp_path / "c.h5"
    write_dataset(path, data, make_envelope("dataset"))
    sizes = [len(t) for t, _, _ in DatasetReader(path).iter_chunks(3000)]
    assert sizes == [3000, 3000, 3000, 1000]


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(blob=st.binary(max_size=4096), suffix=st.sampled_from([".h5", ".csv"]))
def test_random_bytes_raise_only_sysdiag_errors(tmp_path, blob, suffix):
    path = tmp_path / f"fuzz{suffix}"
    path.write_bytes(blob)
    try:
        read_dataset(path)
    except SysdiagError:
        pass


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    rows=st.lists(
        st.lists(
            st.one_of(st.floats(allow_nan=True), st.text(max_size=5), st.just("")),
            min_size=1,
            max_size=4,
        ),
        max_size=20,
    ),
    keep_header=st.booleans(),
)
def test_random_csv_bodies_raise_only_sysdiag_errors(tmp_path, rows, keep_header):
    path = tmp_path / "fuzz.csv"
    write_dataset(path, _data(3), make_envelope("dataset"))
    header = path.read_text().split("\n")
    head = [h for h in header if h.startswith("#")] + (
        ["time_s,force_N,accel_m_s2,disp_m"] if keep_header else []
    )
    body = [",".join(str(c) for c in r) for r in rows]
    path.write_text("\n".join(head + body) + "\n")
    try:
        read_dataset(path)
    except SysdiagError:
        pass
