"""Bad input to ``sysdiag acquire``: exit 2, one line naming the file/field/row, nothing left."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

EXIT_USAGE = 2
HEADER = "time_s,force_N,accel_m_s2\n"
FLAGS = ["--input", "force_N", "--output", "accel_m_s2"]


def _csv(tmp_path, body: str, name="rec.csv"):
    p = tmp_path / name
    p.write_text(HEADER + body)
    return p


def _assert_one_line_error(result, *fragments):
    assert result.code == EXIT_USAGE, result.err
    assert len(result.err_lines) == 1, result.err
    line = result.err_lines[0]
    assert line.startswith("error: ") and "Traceback" not in result.err
    for fragment in fragments:
        assert fragment in line, line


def _files(folder):
    return sorted(p.name for p in folder.iterdir())


CSV_CASES = {
    "missing column": (
        "0,1,2\n0.002,1,2\n",
        ["--input", "force_N", "--output", "acel_m_s2"],
        ["rec.csv", "no column 'acel_m_s2'", "did you mean 'accel_m_s2'"],
    ),
    "text in numeric": (
        "0,1,2\n0.002,1,abc\n0.004,2,3\n",
        FLAGS,
        ["rec.csv", "column 'accel_m_s2' row 2", "'abc' is not a number"],
    ),
    "decreasing time": (
        "0,1,2\n0.002,1,2\n0.001,2,3\n0.006,2,3\n",
        FLAGS,
        ["rec.csv", "decrease at row 3"],
    ),
    "duplicated time": (
        "0,1,2\n0.002,1,2\n0.002,2,3\n0.006,2,3\n",
        FLAGS,
        ["rec.csv", "duplicated at row 3"],
    ),
    "nan without repair": (
        "0,1,2\n0.002,1,nan\n0.004,2,3\n0.006,2,5\n",
        FLAGS,
        ["rec.csv", "column 'accel_m_s2' row 2", "NaN"],
    ),
}


@pytest.mark.parametrize("case", sorted(CSV_CASES))
def test_bad_csv(sysdiag, tmp_path, case):
    body, flags, fragments = CSV_CASES[case]
    src = _csv(tmp_path, body)
    out = tmp_path / "out"
    out.mkdir()
    r = sysdiag("acquire", "--from", src, *flags, "-o", out / "data.h5")
    _assert_one_line_error(r, *fragments)
    assert _files(out) == []


def test_nan_repaired_when_asked(sysdiag, tmp_path):
    from sysdiag.artifacts.dataset import read_dataset

    src = _csv(tmp_path, "0,1,2\n0.002,1,nan\n0.004,2,3\n0.006,2,5\n")
    r = sysdiag("acquire", "--from", src, *FLAGS, "--interpolate-nan", "-o", tmp_path / "d.h5")
    assert r.code == 0, r.err
    data = read_dataset(tmp_path / "d.h5")
    assert data.y[1, 0] == pytest.approx(2.5, abs=1e-12)


def test_missing_input_file(sysdiag, tmp_path):
    r = sysdiag("acquire", "--from", tmp_path / "nope.csv", *FLAGS, "-o", tmp_path / "d.h5")
    _assert_one_line_error(r, "nope.csv", "no such file")
    assert _files(tmp_path) == []


def test_missing_config_file(sysdiag, tmp_path):
    r = sysdiag("acquire", "-c", tmp_path / "none.yaml", "-o", tmp_path / "d.h5")
    _assert_one_line_error(r, "none.yaml", "no such config file")


def test_yaml_syntax_error_names_line(sysdiag, tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("system:\n  ts: 0.1\n  inputs: [a\nacquire: {}\n")
    r = sysdiag("acquire", "-c", cfg, "-o", tmp_path / "d.h5")
    _assert_one_line_error(r, "bad.yaml", "YAML syntax error at line 4")


def test_mistyped_key(sysdiag, tmp_path):
    cfg = tmp_path / "typo.yaml"
    cfg.write_text("acquire:\n  plnt: {type: sdof, m: 2, k: 1, c: 1}\n")
    r = sysdiag("acquire", "-c", cfg, "-o", tmp_path / "d.h5")
    _assert_one_line_error(r, "typo.yaml", "acquire.plnt: unknown key, did you mean 'plant'?")


def test_negative_mass(sysdiag, tmp_path):
    cfg = tmp_path / "neg.yaml"
    cfg.write_text("acquire:\n  plant: {type: sdof, m: -2, k: 6000, c: 5}\n")
    r = sysdiag("acquire", "-c", cfg, "-o", tmp_path / "d.h5")
    _assert_one_line_error(r, "neg.yaml", "acquire.plant.m", "greater than 0")


def test_wrong_type_via_set(sysdiag, configs_dir, tmp_path):
    r = sysdiag(
        "acquire",
        "-c",
        configs_dir / "nozzle.yaml",
        "--set",
        "acquire.duration=long",
        "-o",
        tmp_path / "d.h5",
    )
    _assert_one_line_error(r, "acquire.duration", "'long'")


def test_output_folder_missing_is_made(sysdiag, configs_dir, tmp_path):
    r = sysdiag(
        "acquire", "-c", configs_dir / "nozzle.yaml", "-o", tmp_path / "runs" / "no" / "d.h5"
    )
    assert r.code == 0, r.err
    assert (tmp_path / "runs" / "no" / "d.h5").is_file()


def test_output_folder_under_a_file(sysdiag, configs_dir, tmp_path):
    (tmp_path / "runs").write_text("")
    r = sysdiag("acquire", "-c", configs_dir / "nozzle.yaml", "-o", tmp_path / "runs" / "d.h5")
    _assert_one_line_error(r, "d.h5", "is a file, not a folder")
    assert _files(tmp_path) == ["runs"]


def test_refused_run_makes_no_folder(sysdiag, configs_dir, tmp_path):
    r = sysdiag(
        "acquire",
        "-c",
        configs_dir / "nozzle.yaml",
        "--set",
        "acquire.duration=-1",
        "-o",
        tmp_path / "new" / "d.h5",
    )
    assert r.code == 2
    assert _files(tmp_path) == []


def test_truncated_hdf5_input(sysdiag, tmp_path):
    src = tmp_path / "rec.h5"
    with h5py.File(src, "w") as f:
        f["force"] = np.random.default_rng(0).standard_normal(200_000)
        f["accel"] = np.random.default_rng(1).standard_normal(200_000)
    raw = src.read_bytes()
    src.write_bytes(raw[: len(raw) // 2])
    r = sysdiag(
        "acquire",
        "--from",
        src,
        "--input",
        "force",
        "--output",
        "accel",
        "--ts",
        "0.001",
        "-o",
        tmp_path / "d.h5",
    )
    _assert_one_line_error(r, "rec.h5")
    assert _files(tmp_path) == ["rec.h5"]


def test_hdf5_of_another_kind(sysdiag, tmp_path):
    from sysdiag.artifacts.dataset import read_dataset
    from sysdiag.errors import InputDataError

    other = tmp_path / "model.h5"
    with h5py.File(other, "w") as f:
        f.attrs["kind"] = "model"
        f.attrs["schema_version"] = 1
        f.attrs["envelope"] = '{"kind": "model", "schema_version": 1}'
    with pytest.raises(InputDataError, match="is a model artifact, expected a dataset"):
        read_dataset(other)
    r = sysdiag(
        "acquire",
        "--from",
        other,
        "--input",
        "force",
        "--output",
        "accel",
        "--ts",
        "0.001",
        "-o",
        tmp_path / "d.h5",
    )
    _assert_one_line_error(r, "model.h5", "force")


def test_not_an_hdf5_file(sysdiag, tmp_path):
    src = tmp_path / "fake.h5"
    src.write_text("this is text, not HDF5\n")
    r = sysdiag(
        "acquire",
        "--from",
        src,
        "--input",
        "a",
        "--output",
        "b",
        "--ts",
        "1",
        "-o",
        tmp_path / "d.h5",
    )
    _assert_one_line_error(r, "fake.h5", "not an HDF5 file")


def test_columns_flags_without_from(sysdiag, tmp_path):
    r = sysdiag("acquire", "--input", "a", "-o", tmp_path / "d.h5")
    _assert_one_line_error(r, "--from")


def test_wrong_output_suffix(sysdiag, tmp_path):
    r = sysdiag(
        "acquire", "--signal", "prbs", "--ts", "0.01", "--duration", "1", "-o", tmp_path / "d.txt"
    )
    _assert_one_line_error(r, "d.txt", ".h5/.hdf5 or .csv")
