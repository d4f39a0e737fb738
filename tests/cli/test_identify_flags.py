"""identify's order-range and forgetting flags are the config settings under another name."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"
#: Parameters of the same search reached two ways agree to rounding.
SAME_RTOL = 1e-12


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    from sysdiag.cli.main import run

    path = tmp_path_factory.mktemp("flags") / "d.h5"
    assert run(["acquire", "-c", str(CONFIG), "-e", "estimation", "-o", str(path), "-q"]) == 0
    return path


def _model(sysdiag, out: Path, *args) -> dict:
    r = sysdiag("identify", *args, "-o", out, "-q")
    assert r.code == 0, r.err
    return json.loads(out.read_text())


def test_order_ranges_are_the_grid(sysdiag, record, tmp_path):
    by_flags = _model(sysdiag, tmp_path / "a.json", record, "--na", "1:4", "--nb", "1:4")
    by_set = _model(
        sysdiag, tmp_path / "b.json", record, "--grid", "--structure", "arx",
        "--set", "identify.grid.na=[1,4]", "--set", "identify.grid.nb=[1,4]",
    )  # fmt: skip
    assert by_flags["orders"] == by_set["orders"]
    assert by_flags["orders"][0]["na"] in range(1, 5)
    assert by_flags["parameters"]["values"] == pytest.approx(
        by_set["parameters"]["values"], rel=SAME_RTOL
    )
    config = by_flags["envelope"]["config"]["identify"]["grid"]
    assert (config["na"], config["nb"]) == ([1, 4], [1, 4])


def test_bad_range_is_exit_2(sysdiag, record, tmp_path):
    r = sysdiag("identify", record, "--na", "1:x", "-o", tmp_path / "m.json")
    assert r.code == 2 and "--na" in r.err and "LOW:HIGH" in r.err


def test_forgetting_flag_reaches_the_recursive_estimator(sysdiag, record, tmp_path):
    args = (record, "--structure", "rls", "--na", "2", "--nb", "3", "--nk", "0")
    slow = _model(sysdiag, tmp_path / "a.json", *args, "--forgetting", "0.99")
    same = _model(sysdiag, tmp_path / "b.json", *args, "--set", "identify.forgetting=0.99")
    plain = _model(sysdiag, tmp_path / "c.json", *args)
    assert slow["envelope"]["config"]["identify"]["forgetting"] == 0.99
    assert slow["parameters"]["values"] == pytest.approx(
        same["parameters"]["values"], rel=SAME_RTOL
    )
    assert slow["parameters"]["values"] != pytest.approx(plain["parameters"]["values"], rel=1e-6)
