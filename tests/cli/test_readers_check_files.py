"""Dataset readers check a sysdiag file as an import checks a raw one: a dataset edited by hand
(NaN, rows out of order, text in a number column, no samples, arrays of the wrong shape) is exit 2
from every command, naming the file, the data row and the column."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"
EXIT_USAGE = 2
#: The data row edited in each case (1-based, past the first reader chunk of a CSV).
BAD_ROW = 70001


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A nozzle record as CSV and HDF5, and an ARX model of it."""
    from sysdiag.cli.main import run

    folder = tmp_path_factory.mktemp("clean")
    for name in ("data.csv", "data.h5"):
        args = ["acquire", "-c", CONFIG, "-e", "estimation", "--set", "acquire.duration=160"]
        assert run([str(a) for a in [*args, "-o", folder / name, "-q"]]) == 0
    model = folder / "model.json"
    assert (
        run(["identify", str(folder / "data.h5"), "--structure", "arx", "-o", str(model), "-q"])
        == 0
    )
    return folder


def _edit_csv_row(src: Path, dst: Path, row: int, edit) -> None:
    """Copy a dataset CSV with data row ``row`` (1-based) rewritten by ``edit(cells)``."""
    lines = src.read_text().splitlines(keepends=True)
    first_data = next(i for i, line in enumerate(lines) if not line.startswith("#")) + 1
    k = first_data + row - 1
    cells = lines[k].rstrip("\n").split(",")
    lines[k] = ",".join(edit(cells)) + "\n"
    dst.write_text("".join(lines))


def _commands(model: Path, data: Path, out: Path) -> list[list]:
    return [
        ["identify", data, "--structure", "arx", "-o", out / "m.json"],
        ["validate", model, data, "-o", out / "v.json"],
        ["diagnose", "--baseline", model, data, "-o", out / "d.json"],
    ]


def _refused_everywhere(sysdiag, clean, bad: Path, *expected: str) -> None:
    """identify, validate and diagnose on ``bad``: exit 2, one line with ``expected``, no output."""
    for cmd in _commands(clean / "model.json", bad, bad.parent):
        r = sysdiag(*cmd)
        assert r.code == EXIT_USAGE and len(r.err_lines) == 1, (cmd[0], r.err)
        for text in (str(bad), *expected):
            assert text in r.err, (cmd[0], r.err)
    assert sorted(p.name for p in bad.parent.iterdir()) == [bad.name]


def test_a_nan_cell_is_named_by_row_and_column(sysdiag, clean, tmp_path):
    bad = tmp_path / "nan.csv"
    _edit_csv_row(clean / "data.csv", bad, BAD_ROW, lambda c: [c[0], "nan", *c[2:]])
    _refused_everywhere(sysdiag, clean, bad, f"data row {BAD_ROW}", "column 'force_N'")


def test_rows_out_of_order_are_refused(sysdiag, clean, tmp_path):
    bad = tmp_path / "swapped.csv"
    lines = (clean / "data.csv").read_text().splitlines(keepends=True)
    first_data = next(i for i, line in enumerate(lines) if not line.startswith("#")) + 1
    k = first_data + BAD_ROW - 1
    lines[k], lines[k + 1] = lines[k + 1], lines[k]
    bad.write_text("".join(lines))
    _refused_everywhere(sysdiag, clean, bad, f"data row {BAD_ROW}", "out of order")


def test_text_in_a_number_column_is_found_at_its_row(sysdiag, clean, tmp_path):
    bad = tmp_path / "text.csv"
    _edit_csv_row(clean / "data.csv", bad, BAD_ROW, lambda c: [*c[:-1], "oops"])
    _refused_everywhere(sysdiag, clean, bad, f"data row {BAD_ROW}", "'oops' is not a number")


def test_an_hdf5_nan_and_a_wrong_shape(sysdiag, clean, tmp_path):
    bad = tmp_path / "nan.h5"
    bad.write_bytes((clean / "data.h5").read_bytes())
    with h5py.File(bad, "r+") as f:
        f["y"][BAD_ROW - 1, 0] = np.nan
    _refused_everywhere(sysdiag, clean, bad, f"data row {BAD_ROW}", "column 'accel")
    bad.unlink()
    shaped = tmp_path / "shape.h5"
    shaped.write_bytes((clean / "data.h5").read_bytes())
    with h5py.File(shaped, "r+") as f:
        y = f["y"][:]
        del f["y"]
        f.create_dataset("y", data=np.column_stack([y, y]))
    _refused_everywhere(sysdiag, clean, shaped, "do not match")


def test_a_dataset_with_no_samples(sysdiag, clean, tmp_path):
    empty = tmp_path / "empty.h5"
    empty.write_bytes((clean / "data.h5").read_bytes())
    with h5py.File(empty, "r+") as f:
        for name in ("time", "u", "y"):
            shape = (0, *f[name].shape[1:])
            del f[name]
            f.create_dataset(name, shape=shape, dtype="f8")
    _refused_everywhere(sysdiag, clean, empty, "holds no samples")
