"""The fleet manifest: CSV and YAML read the same units, and every malformed line is one
InputDataError naming the file and the line."""

from __future__ import annotations

import pytest

from sysdiag.errors import InputDataError
from sysdiag.fleet.manifest import read_manifest, write_manifest_csv

CSV = """# a fleet of two nozzles
unit,baseline,new,config
n1,n1/base.h5,n1/day1.h5;n1/day2.h5,
n2,n2/base_a.h5;n2/base_b.h5,n2/day1.h5,special.yaml
"""

YAML = """config: fleet.yaml
units:
  - {unit: n1, baseline: n1/base.h5, new: [n1/day1.h5, n1/day2.h5]}
  - unit: n2
    baseline: [n2/base_a.h5, n2/base_b.h5]
    new: n2/day1.h5
    config: special.yaml
"""


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_csv_and_yaml_read_the_same_units(tmp_path):
    a = read_manifest(_write(tmp_path, "fleet.csv", CSV))
    b = read_manifest(_write(tmp_path, "fleet.yaml", YAML))
    assert a.units == b.units
    root = tmp_path.resolve().as_posix()
    n1, n2 = a.units
    assert n1.unit == "n1" and n1.new == (f"{root}/n1/day1.h5", f"{root}/n1/day2.h5")
    assert n2.baseline == (f"{root}/n2/base_a.h5", f"{root}/n2/base_b.h5")
    assert n1.config is None and n2.config == f"{root}/special.yaml"
    assert n1.name(n1.new[1]) == "n1/day2.h5"  # shown as the manifest spells it
    assert a.config is None and b.config == f"{root}/fleet.yaml"
    assert (n1.line, n2.line) == (3, 4)
    assert (b.units[0].line, b.units[1].line) == (3, 4)


def test_written_manifest_reads_back(tmp_path):
    units = read_manifest(_write(tmp_path, "fleet.csv", CSV)).units
    again = read_manifest(_write(tmp_path, "again.csv", write_manifest_csv(units)))
    assert again.units == units


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("f.csv", "unit,baseline\nn1,a.h5\n", "f.csv: line 1: missing column(s) new"),
        ("f.csv", "unit,baseline,new,colour\n", "f.csv: line 1: unknown column 'colour'"),
        ("f.csv", "unit,baseline,new\nn1,a.h5,b.h5\nn1,c.h5,d.h5\n", "f.csv: line 3: unit 'n1'"),
        ("f.csv", "unit,baseline,new\n\n# c\nn1,a.h5,\n", "f.csv: line 4: unit 'n1' has no 'new'"),
        ("f.csv", "unit,baseline,new\n,a.h5,b.h5\n", "f.csv: line 2: the unit id is empty"),
        ("f.csv", "unit,baseline,new\n../x,a.h5,b.h5\n", "f.csv: line 2: unit id '../x'"),
        ("f.csv", "unit,baseline,new\nn1,a.h5,b.h5,c,d\n", "f.csv: line 2: 5 cells"),
        ("f.csv", "unit,baseline,new\nn1,a.h5,a.h5\n", "f.csv: line 2: unit 'n1': 'a.h5' is both"),
        ("f.csv", "# only a comment\n", "f.csv: the manifest is empty"),
        ("f.csv", "unit,baseline,new\n", "f.csv: the manifest lists no unit"),
        ("f.yaml", "units:\n  - {unit: n1, baseline: a.h5}\n", "f.yaml: line 2: unit 'n1' has no"),
        ("f.yaml", "units:\n  - {unit: n1, base: a.h5}\n", "f.yaml: line 2: unknown key 'base'"),
        ("f.yaml", "unit: [\n", "f.yaml: line 2: YAML syntax error"),
        ("f.yaml", "units: 3\n", "f.yaml: line 1: 'units' must be a list"),
        ("f.yaml", "fleet: []\n", "f.yaml: line 1: unknown key 'fleet'"),
        ("f.yaml", "units:\n  - n1\n", "f.yaml: line 2: a unit is a mapping"),
        ("f.yaml", "units:\n  - {unit: n1, baseline: {a: 1}, new: b}\n", "f.yaml: line 2: 'base"),
        ("f.txt", "unit,baseline,new\n", "f.txt: a fleet manifest is a .csv or .yaml file"),
    ],
)
def test_a_malformed_manifest_names_its_line(tmp_path, name, text, message):
    with pytest.raises(InputDataError) as info:
        read_manifest(_write(tmp_path, name, text))
    assert message in info.value.one_line()
    assert "\n" not in info.value.one_line()


def test_a_missing_manifest_is_an_input_error(tmp_path):
    with pytest.raises(InputDataError, match="manifest not found"):
        read_manifest(tmp_path / "none.csv")
