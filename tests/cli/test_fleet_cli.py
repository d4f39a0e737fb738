"""``sysdiag fleet``: 20 simulated nozzle units with 5 injected faults, end to end.

The fast tests run the units in this process (``--workers 0``); the slow ones on a local Dask
cluster, whose results must be byte-identical. The truth is the simulated fleet's: every
injected fault found with the right kind and an interval that holds the injected size in at
least 95 % of the faulty units, the healthy units with no more false alarms than chance
exceeds in 1 % of fleets.
"""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from sysdiag.artifacts.fleet_io import read_fleet_table
from sysdiag.cli.main import run
from sysdiag.fleet.design import score_fleet
from sysdiag.pipeline.fleet import read_truth

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"
N_UNITS, N_FAULTS, SEED = 20, 5, 4
COVERAGE_MIN = 0.95  # the issue's: intervals hold the truth in at least 95 % of faulty units
JSON_REL_TOL = 1e-10  # fleet.json numbers are written with 12 significant digits


def _run(*args) -> SimpleNamespace:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = run([str(a) for a in args])
    return SimpleNamespace(code=code, out=out.getvalue(), err=err.getvalue())


@pytest.fixture(scope="module")
def fleet20(tmp_path_factory):
    root = tmp_path_factory.mktemp("fleet20")
    sim = _run("fleet", "simulate", "-c", CONFIG, "--units", N_UNITS, "--faults", N_FAULTS,
               "--seed", SEED, "-o", root / "sim", "--workers", 0, "--json")  # fmt: skip
    assert sim.code == 0, sim.err
    manifest = root / "sim" / "manifest.csv"
    diag = _run("fleet", "diagnose", manifest, "-c", CONFIG, "-o", root / "out", "--workers", 0)
    return SimpleNamespace(root=root, manifest=manifest, out=root / "out", diag=diag,
                           truth=read_truth(root / "sim" / "truth.csv"))  # fmt: skip


def _copy(fleet, tmp_path) -> SimpleNamespace:
    """The fleet's records and artifacts copied, to change without touching the fixture's."""
    shutil.copytree(fleet.root / "sim", tmp_path / "sim")
    shutil.copytree(fleet.out, tmp_path / "out")
    return SimpleNamespace(manifest=tmp_path / "sim" / "manifest.csv", out=tmp_path / "out",
                           records=tmp_path / "sim" / "records")  # fmt: skip


def _summary(out_dir: Path) -> dict:
    return json.loads((out_dir / "fleet.json").read_text(encoding="utf-8"))


def test_every_injected_fault_is_found_sized_and_ranked(fleet20):
    diag = fleet20.diag
    assert diag.code == 1, diag.err  # faults found
    err = [line for line in diag.err.splitlines() if line.strip()]
    assert len(err) == 1 and err[0].startswith("error: fleet diagnose: ")
    assert "units ranked by the size of their change" in diag.out
    rows, envelope = read_fleet_table(fleet20.out / "fleet.h5")
    assert envelope["kind"] == "fleet"
    assert [i["path"] for i in envelope["inputs"]] == ["manifest.csv", "nozzle.yaml"]
    assert len(rows) == N_UNITS
    faulty = {u: t for u, t in fleet20.truth.items() if t["fault_kind"]}
    assert len(faulty) == N_FAULTS
    by_unit = {r["unit"]: r for r in rows}
    covered = 0
    for unit, t in faulty.items():
        row = by_unit[unit]
        assert row["verdict"] == "fault", (unit, t)
        assert row["fault_kind"] in t["accepted_kinds"], (unit, row["fault"], t)
        covered += row["ci_low"] <= t["truth_percent"] <= row["ci_high"]
    assert covered / len(faulty) >= COVERAGE_MIN
    summary = _summary(fleet20.out)
    stats = summary["statistics"]
    healthy_alarms = sum(by_unit[u]["verdict"] == "fault" for u in by_unit if u not in faulty)
    assert healthy_alarms <= stats["chance_alarm_bound"]
    assert stats["expected_chance_alarms"] == pytest.approx(N_UNITS * 0.01)
    assert score_fleet(rows, fleet20.truth)["ok"]
    ranking = summary["ranking"]
    sizes = [abs(r["change_percent"]) for r in ranking]
    assert sizes == sorted(sizes, reverse=True)
    assert set(faulty) <= {r["unit"] for r in ranking}
    # the per-unit artifacts are the diagnose runner's
    diagnosis = json.loads((fleet20.out / "units" / "n01" / "diagnosis.json").read_text())
    assert diagnosis["envelope"]["kind"] == "diagnosis"


def test_the_table_and_the_summary_agree(fleet20):
    rows, _ = read_fleet_table(fleet20.out / "fleet.h5")
    listed = _summary(fleet20.out)["rows"]
    assert [r["unit"] for r in rows] == [r["unit"] for r in listed]
    for a, b in zip(rows, listed, strict=True):
        for key, value in b.items():
            if isinstance(value, float):
                assert a[key] == pytest.approx(value, rel=JSON_REL_TOL), key
            else:
                assert a[key] == value, key


def test_a_rerun_skips_what_is_up_to_date_and_redoes_what_changed(fleet20, tmp_path):
    fleet = _copy(fleet20, tmp_path)
    before = (fleet.out / "fleet.json").read_bytes()
    again = _run("fleet", "diagnose", fleet.manifest, "-c", CONFIG, "-o", fleet.out,
                 "--workers", 0, "--json")  # fmt: skip
    assert again.code == 1
    run_block = json.loads(again.out)["run"]
    assert (run_block["reused"], run_block["diagnosed"], run_block["identified"]) == (20, 0, 0)
    assert (fleet.out / "fleet.json").read_bytes() == before
    # a new record for one unit (another unit's healthy record): only that unit is diagnosed
    shutil.copy(fleet.records / "n01" / "day1.h5", fleet.records / "n03" / "day1.h5")
    changed = _run("fleet", "diagnose", fleet.manifest, "-c", CONFIG, "-o", fleet.out,
                   "--workers", 0, "--json")  # fmt: skip
    run_block = json.loads(changed.out)["run"]
    assert (run_block["reused"], run_block["diagnosed"], run_block["identified"]) == (19, 1, 0)
    # a changed setting reruns every unit's diagnosis, not its identification
    rate = _run("fleet", "diagnose", fleet.manifest, "-c", CONFIG, "-o", fleet.out,
                "--workers", 0, "--json", "--false-alarm-rate", 0.02)  # fmt: skip
    run_block = json.loads(rate.out)["run"]
    assert (run_block["diagnosed"], run_block["identified"]) == (20, 0)
    stats = json.loads(rate.out)["statistics"]
    assert stats["false_alarm_rate"] == pytest.approx(0.02)


def test_a_corrupt_record_is_an_error_row_and_the_others_land(fleet20, tmp_path):
    fleet = _copy(fleet20, tmp_path)
    (fleet.records / "n05" / "day1.h5").write_bytes(b"not an HDF5 file\n" * 10)
    result = _run("fleet", "diagnose", fleet.manifest, "-c", CONFIG, "-o", fleet.out,
                  "--workers", 0)  # fmt: skip
    assert result.code == 2, result.err
    assert "units that could not be diagnosed" in result.out
    rows, _ = read_fleet_table(fleet.out / "fleet.h5")
    bad = [r for r in rows if r["verdict"] == "error"]
    assert [r["unit"] for r in bad] == ["n05"]
    assert bad[0]["exit_code"] == 2 and "records/n05/day1.h5" in bad[0]["error"]
    assert "\n" not in bad[0]["error"]
    original, _ = read_fleet_table(fleet20.out / "fleet.h5")
    others = [(r["unit"], r["verdict"], r["fault"]) for r in rows if r["unit"] != "n05"]
    assert others == [(r["unit"], r["verdict"], r["fault"]) for r in original if r["unit"] != "n05"]


def test_a_missing_baseline_fails_identify_for_that_unit_only(fleet20, tmp_path):
    fleet = _copy(fleet20, tmp_path)
    (fleet.records / "n02" / "baseline.h5").unlink()
    result = _run("fleet", "identify", fleet.manifest, "-c", CONFIG, "-o", fleet.out,
                  "--workers", 0, "--json")  # fmt: skip
    assert result.code == 2
    summary = json.loads(result.out)
    assert (summary["reused"], summary["errors"]) == (19, 1)
    bad = [m for m in summary["models"] if m["exit_code"]]
    assert [m["unit"] for m in bad] == ["n02"] and "baseline.h5" in bad[0]["error"]


def test_a_fleet_wide_rate_keeps_fewer_alarms(fleet20, tmp_path):
    fleet = _copy(fleet20, tmp_path)
    result = _run("fleet", "diagnose", fleet.manifest, "-c", CONFIG, "-o", fleet.out,
                  "--workers", 0, "--json", "--fleet-rate", "sidak")  # fmt: skip
    stats = json.loads(result.out)["statistics"]
    assert stats["correction"] == "sidak"
    assert stats["fleet_faults"] <= stats["faults"]
    injected = {u for u, t in fleet20.truth.items() if t["fault_kind"]}
    ranked = {r["unit"] for r in json.loads(result.out)["ranking"]}
    assert injected <= ranked  # faults of a few percent stay far beyond the fleet-wide rate
    assert result.code == (1 if stats["fleet_faults"] else 0)


_PROBE = """
import contextlib, io, json, sys
from sysdiag.cli.main import run
with contextlib.redirect_stdout(io.StringIO()):
    code = run(sys.argv[1:])
print(json.dumps({"code": code, "loaded": sorted({m.split(".")[0] for m in sys.modules})}))
"""


@pytest.mark.parametrize(
    "args", [("--help",), ("fleet", "--help"), ("fleet", "diagnose", "--help")], ids=" ".join
)
def test_help_imports_no_dask(args):
    proc = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True, text=True,
                          cwd=ROOT, check=True)  # fmt: skip
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    assert report["code"] == 0
    assert not {"dask", "distributed"} & set(report["loaded"])


@pytest.mark.slow
def test_a_local_cluster_gives_the_same_artifacts(fleet20, tmp_path):
    result = _run("fleet", "diagnose", fleet20.manifest, "-c", CONFIG, "-o", tmp_path / "out",
                  "--workers", 2)  # fmt: skip
    assert result.code == 1, result.err
    assert (tmp_path / "out" / "fleet.json").read_bytes() == (
        fleet20.out / "fleet.json"
    ).read_bytes()
    for unit in fleet20.truth:
        a = tmp_path / "out" / "units" / unit / "diagnosis.json"
        assert a.read_bytes() == (fleet20.out / "units" / unit / "diagnosis.json").read_bytes()


@pytest.mark.slow
def test_an_unreachable_scheduler_is_exit_2(fleet20, tmp_path):
    result = _run("fleet", "diagnose", fleet20.manifest, "-c", CONFIG, "-o", tmp_path / "out",
                  "--scheduler", "tcp://127.0.0.1:9")  # fmt: skip
    assert result.code == 2
    assert "--scheduler tcp://127.0.0.1:9: cannot connect" in result.err
