"""Importing the real recordings of ``../shared/data`` (see its README) and the features they need.

Headerless DaISy text files (columns by index, ``time_scale``), the F-16 ground vibration test
MAT files (rows of a ``(3, n)`` variable, ``ts = 1 / Fs``), the pyFRF impact-hammer ``.npy``
arrays, and the data-quality checks on them (binary input and impulse force are not clipping).
The exchanger's first column is a sample counter (1 ... 4000 at 1 s): it is imported as the
time column (``time: 0``, times ``time_scale``) or ignored when ``ts`` is given.
"""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from sysdiag.acquire.checks import ChecksConfig, check_and_repair
from sysdiag.acquire.importers import ImportConfig, Source, open_source
from sysdiag.data import Channel
from sysdiag.errors import InputDataError

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
EXACT = 1e-12  # text parsed by pandas vs numpy.loadtxt
TS_REL = 1e-9  # relative tolerance of a sample time inferred from time stamps
DRYER_TS = 0.08
DRYER_LEVELS = (3.41, 6.41)
F16_FS = 400.0
F16_SWEEP_N = 108477
F16_MULTISINE_N = 73728
IMPACT_N = 25600
F16_OUTPUTS = ["Acceleration:0", "Acceleration:1", "Acceleration:2"]


def real(rel: str) -> Path:
    """Path of a shared recording; skips the test when the shared data are absent."""
    if not DATA.is_dir():
        pytest.skip(f"shared data folder {DATA} not present")
    path = DATA / rel
    if not path.is_file():
        pytest.skip(f"{rel} not in the shared data")
    return path


def read(src: Source, chunk: int = 300) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    chunks = list(src.iter_chunks(chunk))
    assert max(len(c) for c in chunks) <= chunk
    return tuple(np.concatenate([getattr(c, k) for c in chunks]) for k in "tuy")


# -- headerless text (DaISy) -----------------------------------------------------------------------


def test_dryer_headerless_columns_by_index():
    path = real("daisy_dryer/dryer.dat")
    src = open_source(ImportConfig(path=str(path), inputs=["0"], outputs=["1"], ts=DRYER_TS))
    assert src.ts == DRYER_TS and src.meta["header"] is False
    assert [c.name for c in (*src.inputs, *src.outputs)] == ["col0", "col1"]
    t, u, y = read(src)
    raw = np.loadtxt(path)
    assert u.shape == y.shape == (1000, 1)
    levels = np.unique(u)
    assert len(levels) == 2
    np.testing.assert_allclose(levels, DRYER_LEVELS, rtol=0, atol=EXACT)
    np.testing.assert_allclose(y[:, 0], raw[:, 1], rtol=0, atol=EXACT)
    np.testing.assert_allclose(t, DRYER_TS * np.arange(1000), rtol=0, atol=EXACT)


def test_dryer_binary_input_is_not_clipped_or_constant():
    path = real("daisy_dryer/dryer.dat")
    src = open_source(ImportConfig(path=str(path), inputs=[0], outputs=[1], ts=DRYER_TS))
    _, report = check_and_repair(src)  # default checks: clipping and constant are errors
    assert report.warnings == [] and report.n_samples == 1000
    assert report.channels["col0"].clipped_fraction == 0.0
    assert (report.channels["col0"].min, report.channels["col0"].max) == DRYER_LEVELS


def test_headerless_file_needs_ts_or_time_column():
    path = real("daisy_dryer/dryer.dat")
    with pytest.raises(InputDataError) as info:
        open_source(ImportConfig(path=str(path), inputs=[0], outputs=[1]))
    assert "dryer.dat: no sample time" in info.value.message
    assert "no header row" in info.value.message


def test_cd_player_arm_two_inputs_two_outputs():
    path = real("daisy_cd_player_arm/CD_player_arm.dat")
    cfg = ImportConfig(path=str(path), inputs=["0", "1"], outputs=["2", "3"], ts=1.0)
    src = open_source(cfg)
    assert len(src.inputs) == len(src.outputs) == 2
    _, u, y = read(src, 1000)
    raw = np.loadtxt(path)
    assert raw.shape == (2048, 4)
    np.testing.assert_allclose(u, raw[:, :2], rtol=0, atol=EXACT)
    np.testing.assert_allclose(y, raw[:, 2:], rtol=0, atol=EXACT)


def test_exchanger_sample_counter_as_time_column():
    path = real("daisy_exchanger/exchanger.dat")
    raw = np.loadtxt(path)
    src = open_source(ImportConfig(path=str(path), time=0, inputs=[1], outputs=[2]))
    assert src.meta["time_column"] == "col0"
    t, u, y = read(src, 1024)
    np.testing.assert_array_equal(t, np.arange(1, 4001))
    np.testing.assert_allclose(np.c_[u, y], raw[:, 1:], rtol=0, atol=EXACT)
    _, report = check_and_repair(src)
    assert report.ts == 1.0 and report.t0 == 1.0 and report.n_samples == 4000
    half = ImportConfig(path=str(path), time="0", time_scale=0.5, inputs=[1], outputs=[2])
    _, report = check_and_repair(open_source(half))
    assert report.ts == 0.5 and report.t0 == 0.5


def test_exchanger_counter_ignored_with_ts_and_named_columns():
    path = real("daisy_exchanger/exchanger.dat")
    names = ["step", "flow", "temperature"]
    cfg = ImportConfig(path=str(path), ts=1.0, columns=names, inputs=["flow"], outputs=[2])
    src = open_source(cfg)
    assert [c.name for c in (*src.inputs, *src.outputs)] == ["flow", "temperature"]
    t, _, y = read(src, 1024)
    np.testing.assert_array_equal(t, np.arange(4000.0))
    np.testing.assert_allclose(y[:, 0], np.loadtxt(path)[:, 2], rtol=0, atol=EXACT)


def test_headerless_options(tmp_path):
    path = tmp_path / "rec.txt"
    path.write_text("# two columns\n1 2\n3 4\n5 6\n")
    cfg = {"path": str(path), "inputs": ["0"], "outputs": ["1"], "ts": 0.5}
    _, u, y = read(open_source(ImportConfig(**cfg)))
    assert u[:, 0].tolist() == [1, 3, 5] and y[:, 0].tolist() == [2, 4, 6]
    with pytest.raises(InputDataError, match="rec.txt: has no header row"):
        open_source(ImportConfig(**cfg, header=True))
    with pytest.raises(InputDataError, match="rec.txt: columns: 3 names given but the rows"):
        open_source(ImportConfig(**cfg, columns=["a", "b", "c"]))
    with pytest.raises(InputDataError, match="rec.txt: no column 2"):
        open_source(ImportConfig(**{**cfg, "outputs": ["2"]}))
    path.write_text("1 2\n3 4 5\n")
    with pytest.raises(InputDataError, match="rec.txt: line 2: expected 2 fields, saw 3"):
        read(open_source(ImportConfig(**cfg)))
    path.write_text("u y\n1 2\n")
    with pytest.raises(InputDataError, match="rec.txt: has a header row; columns:"):
        open_source(ImportConfig(**cfg, columns=["a", "b"]))
    with pytest.raises(InputDataError, match="column 'col0' row 1: 'u' is not a number"):
        read(open_source(ImportConfig(**cfg, header=False)))


# -- F-16 ground vibration test (MAT) ------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "n"),
    [("F16Data_SineSw_Level1.mat", F16_SWEEP_N), ("F16Data_FullMSine_Level1.mat", F16_MULTISINE_N)],
)
def test_f16_rows_of_acceleration_and_ts_from_fs(name, n):
    path = real(f"f16_gvt/{name}")
    raw = scipy.io.loadmat(path)
    assert raw["Acceleration"].shape == (3, n) and float(raw["Fs"][0, 0]) == F16_FS
    cfg = ImportConfig(path=str(path), inputs=["Force"], outputs=F16_OUTPUTS)
    src = open_source(cfg)
    assert src.n_samples == n and src.ts == 1 / F16_FS
    assert src.labels == ["Force", "Acceleration_0", "Acceleration_1", "Acceleration_2"]
    t, u, y = read(src, 65536)
    np.testing.assert_array_equal(u[:, 0], raw["Force"][0])
    np.testing.assert_array_equal(y, raw["Acceleration"].T)
    np.testing.assert_allclose(t[-1], (n - 1) / F16_FS, rtol=TS_REL)
    _, report = check_and_repair(src)
    assert report.warnings == [] and report.ts == 1 / F16_FS


def test_mat_signal_index_counts_along_the_short_axis(tmp_path):
    path = tmp_path / "rec.mat"
    x = np.arange(30.0).reshape(3, 10)
    scipy.io.savemat(path, {"x": x, "xt": x.T, "fs": 4.0})
    cfg = ImportConfig(path=str(path), inputs=["x:2"], outputs=["xt:1"])
    src = open_source(cfg)
    _, u, y = read(src, 4)
    assert (
        src.ts == 0.25 and u[:, 0].tolist() == x[2].tolist() and y[:, 0].tolist() == x[1].tolist()
    )
    with pytest.raises(InputDataError, match=r"rec.mat: variable 'x' has shape \(3, 10\): 3 sig"):
        open_source(ImportConfig(path=str(path), outputs=["x:3"]))


def test_mat_v73_layout_and_fs_dataset(tmp_path):
    import h5py

    path = tmp_path / "rec.mat"  # MATLAB 3-by-10 Acceleration as h5py shows it: (10, 3)
    x = np.arange(30.0).reshape(3, 10)
    with h5py.File(path, "w") as f:
        f.create_dataset("Acceleration", data=x.T)
        f.create_dataset("Fs", data=np.array([[400]], dtype=np.uint16))
    src = open_source(ImportConfig(path=str(path), outputs=["Acceleration:1"]))
    _, _, y = read(src, 4)
    assert src.ts == 1 / F16_FS and y[:, 0].tolist() == x[1].tolist()


# -- impact hammer (NumPy .npy) ------------------------------------------------------------------


@pytest.mark.parametrize("hit", [1, 2, 3, 4, 5])
def test_impact_npy_rows_time_and_no_false_clipping(hit):
    path = real(f"pyfrf_impact/measurements_{hit}.npy")
    raw = np.load(path)
    assert raw.shape == (3, IMPACT_N)
    src = open_source(ImportConfig(path=str(path), time="0", inputs=["1"], outputs=[2]))
    assert src.n_samples == IMPACT_N and src.labels == ["row1", "row2"]
    t, u, y = read(src, 4096)
    np.testing.assert_array_equal(t, raw[0])
    np.testing.assert_array_equal(u[:, 0], raw[1])
    np.testing.assert_array_equal(y[:, 0], raw[2])
    _, report = check_and_repair(src)  # default checks: a clipped impulse would be an error
    assert report.warnings == []
    assert report.ts == pytest.approx(1 / IMPACT_N, rel=TS_REL)
    assert report.channels["row1"].clipped_fraction == 0.0


def test_npy_layouts_and_names(tmp_path):
    x = np.arange(40.0).reshape(10, 4)  # samples along the longer axis 0: signals col0..col3
    np.save(tmp_path / "a.npy", x)
    src = open_source(ImportConfig(path=str(tmp_path / "a.npy"), inputs=[3], outputs=["1"], ts=1))
    _, u, y = read(src, 3)
    assert src.labels == ["col3", "col1"] and u[:, 0].tolist() == x[:, 3].tolist()
    names = ["t", "f", "a", "b"]
    cfg = ImportConfig(path=str(tmp_path / "a.npy"), columns=names, time="t", outputs=["b"])
    t, _, y = read(open_source(cfg))
    assert t.tolist() == x[:, 0].tolist() and y[:, 0].tolist() == x[:, 3].tolist()
    np.save(tmp_path / "v.npy", np.arange(5, dtype=np.int16))
    _, _, y = read(open_source(ImportConfig(path=str(tmp_path / "v.npy"), outputs=[0], ts=1)))
    assert y[:, 0].tolist() == [0, 1, 2, 3, 4]


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        (np.zeros((2, 3, 4)), "has shape (2, 3, 4), not a signal"),
        (np.array(["a", "b"]), "is not numeric"),
        (np.array([{"a": 1}], dtype=object), "not a NumPy .npy file"),
        (np.zeros((0, 3)), "no samples"),
    ],
)
def test_npy_bad_arrays(tmp_path, content, fragment):
    path = tmp_path / "bad.npy"
    np.save(path, content, allow_pickle=True)
    with pytest.raises(InputDataError) as info:
        open_source(ImportConfig(path=str(path), outputs=[0], ts=1.0))
    assert info.value.message.startswith(f"{path}: ") and fragment in info.value.message


def test_npy_random_truncated_and_npz_raise_input_data_error(tmp_path):
    path = tmp_path / "rec.npy"
    cfg = ImportConfig(path=str(path), inputs=[1], outputs=[2], ts=1.0)
    path.write_bytes(np.random.default_rng(3).bytes(4000))
    with pytest.raises(InputDataError, match="rec.npy: not a NumPy .npy file"):
        open_source(cfg)
    np.save(path, np.zeros((3, 1000)))
    path.write_bytes(path.read_bytes()[:2000])
    with pytest.raises(InputDataError, match="rec.npy: not a NumPy .npy file, or truncated"):
        open_source(cfg)
    np.savez(tmp_path / "z.npz", a=np.zeros(3))
    path.write_bytes((tmp_path / "z.npz").read_bytes())
    with pytest.raises(InputDataError, match="rec.npy: holds a NpzFile, not a single array"):
        open_source(cfg)
    np.save(path, np.zeros((3, 100)))
    with pytest.raises(InputDataError, match="rec.npy: no signal 5"):
        open_source(ImportConfig(path=str(path), outputs=[5], ts=1.0))


def test_npy_streams_by_chunks_in_bounded_memory(tmp_path):
    n, chunk = 1_000_000, 65536
    path = tmp_path / "big.npy"
    np.save(path, np.vstack([np.arange(n) * 1e-3, np.sin(np.arange(n) * 1e-3)]))
    src = open_source(ImportConfig(path=str(path), time=0, outputs=[1]))
    tracemalloc.start()
    try:
        total = sum(len(c) for c in src.iter_chunks(chunk))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert total == n
    assert peak < 10 * chunk * 8 * 2, f"peak {peak / 1e6:.1f} MB (the file is {16 * n / 1e6} MB)"


# -- clipping heuristic on impulses --------------------------------------------------------------


def impulses(n: int = 8000, hits: int = 5, peak: float = 80.0, clip: float | None = None):
    """A force-windowed hammer record: exactly zero between half-sine hits of 20 samples."""
    f = np.zeros(n)
    pulse = peak * np.sin(np.pi * np.arange(1, 21) / 21)
    for k in range(hits):
        f[1000 + 1400 * k : 1020 + 1400 * k] = pulse if clip is None else np.minimum(pulse, clip)
    return Source.from_arrays(
        1e-4 * np.arange(n),
        f[:, None],
        np.sin(np.arange(n) * 0.01)[:, None],
        [Channel("force", "N", "force", "input")],
        [Channel("accel", "m/s^2", "acceleration", "output")],
        path="hits.npy",
    )


def test_zero_rest_level_of_an_impulse_is_not_a_rail():
    _, report = check_and_repair(impulses())
    assert report.warnings == [] and report.channels["force_N"].clipped_fraction == 0.0


def test_flat_topped_impulses_are_still_clipping():
    # the hammer force is an input channel: clipped, it is reported (a warning by default) ...
    _, report = check_and_repair(impulses(clip=60.0))
    assert report.channels["force_N"].clipped_fraction == pytest.approx(50 / 8000)
    assert any("column 'force_N' looks clipped" in w for w in report.warnings)
    # ... and refused when asked
    with pytest.raises(InputDataError, match="hits.npy: column 'force_N' looks clipped"):
        check_and_repair(impulses(clip=60.0), ChecksConfig(input_clipping="error"))


# -- end to end through the command line ---------------------------------------------------------


def test_cli_acquire_headerless_dryer(tmp_path, monkeypatch):
    from sysdiag.artifacts.dataset import read_dataset
    from sysdiag.cli.main import run

    dryer = real("daisy_dryer/dryer.dat")
    monkeypatch.chdir(tmp_path)  # no project config of the working directory
    out = tmp_path / "dryer.h5"
    args = ["acquire", "--from", str(dryer), "--input", "0", "--output", "1", "--ts", "0.08"]
    assert run([*args, "-o", str(out), "-q"]) == 0
    data = read_dataset(out)
    assert data.u.shape == data.y.shape == (1000, 1) and data.ts == DRYER_TS
    np.testing.assert_allclose(data.y[:, 0], np.loadtxt(dryer)[:, 1], rtol=0, atol=EXACT)
