"""``sysdiag identify data.h5`` with no structure flags chooses the model (issue 14, items 3-4).

The no-config pipeline of a new user: a nozzle record exported to CSV, imported with flags only,
identified without any structure or order, then read for m, k, c and used as the diagnosis
baseline. Before the automatic mode this fitted ARX(2,2,1), whose real poles (0.91, 0.85) gave
no m, k, c and a diagnosis that called healthy records faulty.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from sysdiag.artifacts.dataset import write_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.cli.main import run
from sysdiag.data import Channel, IOData

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
TRUTH = {"m": 2.0, "k": 6000.0, "c": 5.0}
#: m, k, c of the automatic model against the plant. The OE(2,2,1)/(3,2,0) model the automatic
#: mode chooses on a 20 s record at 30 dB SNR is within 0.1 % (its own 95 % intervals are
#: about +/- 0.1 %, c's +/- 0.2 %); 1 % leaves room for other seeds without hiding a wrong
#: structure (ARX(2,2,1) gives no m, k, c at all).
PARAM_RTOL = 0.01
EXIT_OK, EXIT_FAULT, EXIT_USAGE = 0, 1, 2
VARIANTS = {
    "displacement": ("nozzle-displacement.yaml", "disp_m", "OE nb=2 nf=2 nk=1"),
    "acceleration": ("nozzle.yaml", "accel_m_s2", "OE nb=3 nf=2 nk=0"),
}
#: (unit, quantity) the column names' suffixes give the output channel.
OUTPUT_UNITS = {"displacement": ("m", "displacement"), "acceleration": ("m/s^2", "acceleration")}


def _run_ok(*args) -> None:
    code = run([str(a) for a in args])
    assert code == EXIT_OK, f"{args}: exit {code}"


def _imported(tmp: Path, cfg: Path, experiment: str, output: str) -> Path:
    """A record exported to CSV and imported with flags alone (no config)."""
    csv, h5 = tmp / f"{experiment}.csv", tmp / f"{experiment}.h5"
    _run_ok("acquire", "-c", cfg, "-e", experiment, "-o", csv, "-q")
    _run_ok("acquire", "--from", csv, "--input", "force_N", "--output", output, "-o", h5, "-q")
    return h5


@pytest.fixture(scope="module", params=sorted(VARIANTS))
def nozzle(request, tmp_path_factory):
    name = request.param
    cfg_name, output, label = VARIANTS[name]
    tmp = tmp_path_factory.mktemp(name)
    cfg = CONFIGS / cfg_name
    records = {
        e: _imported(tmp, cfg, e, output) for e in ("estimation", "validation", "stiffness_fault")
    }
    return {"tmp": tmp, "records": records, "label": label, "output": OUTPUT_UNITS[name]}


def test_no_flags_pipeline_gives_m_k_c_and_a_working_baseline(nozzle, sysdiag):
    tmp, recs = nozzle["tmp"], nozzle["records"]
    model, params = tmp / "m.json", tmp / "p.json"
    r = sysdiag("identify", recs["estimation"], "-o", model)
    assert r.code == EXIT_OK, r.err
    assert "automatic structure choice" in r.out and nozzle["label"] in r.out
    assert "penalised" in r.out and "in-sample" in r.out  # the table says how it scored
    art = json.loads(model.read_text())
    (inp,), (out,) = art["inputs"], art["outputs"]
    assert (inp["unit"], inp["quantity"]) == ("N", "force")
    assert (out["unit"], out["quantity"]) == nozzle["output"]
    auto = art["info"]["auto"]
    assert art["structure"] == "oe" and auto["chosen"] == nozzle["label"]
    assert sum(c["selected"] for c in auto["candidates"]) == 1 and auto["reason"]

    assert sysdiag("extract-params", model, "-o", params, "-q").code == EXIT_OK
    values = json.loads(params.read_text())["parameters"]
    for name, true in TRUTH.items():
        assert values[name]["value"] == pytest.approx(true, rel=PARAM_RTOL), name

    healthy = sysdiag("diagnose", "--baseline", model, recs["validation"], "-o", tmp / "h.json")
    assert healthy.code == EXIT_OK, healthy.err
    fault = sysdiag(
        "diagnose", "--baseline", model, recs["stiffness_fault"], "-o", tmp / "f.json", "-q"
    )
    assert fault.code == EXIT_FAULT
    faults = json.loads((tmp / "f.json").read_text())["faults"]
    assert any(f["kind"] == "stiffness" for f in faults)


def test_json_summary_carries_the_candidates(nozzle, sysdiag):
    r = sysdiag(
        "identify", nozzle["records"]["estimation"], "-o", nozzle["tmp"] / "j.json", "--json"
    )
    assert r.code == EXIT_OK
    auto = json.loads(r.out)["info"]["auto"]
    statuses = {c["status"] for c in auto["candidates"]}
    assert "ok" in statuses and "summary" in statuses
    assert auto["delay"]["nk"] == (0 if "nk=0" in nozzle["label"] else 1)
    assert auto["scheme"] == "penalised" and "BIC factor" in auto["rule"]


def test_candidates_flag_narrows_and_checks_names(nozzle, sysdiag):
    data, tmp = nozzle["records"]["estimation"], nozzle["tmp"]
    r = sysdiag("identify", data, "--candidates", "arx,moesp", "-o", tmp / "c.json", "--json")
    assert r.code == EXIT_OK
    out = json.loads(r.out)
    assert {c["structure"] for c in out["info"]["auto"]["candidates"]} <= {"arx", "moesp"}
    assert out["structure"] in ("arx", "ss")
    old = sysdiag(
        "identify", data, "--candidates", "arx", "--set", "identify.auto.scheme=holdout",
        "-o", tmp / "h.json", "--json",
    )  # fmt: skip
    assert old.code == EXIT_OK, old.err
    auto = json.loads(old.out)["info"]["auto"]
    assert auto["scheme"] == "holdout" and "held out" in auto["holdout"]
    bad = sysdiag("identify", data, "--candidates", "oe,ssest", "-o", tmp / "x.json")
    assert bad.code == EXIT_USAGE and "candidates" in bad.err
    assert not (tmp / "x.json").exists()


def test_orders_without_a_structure_still_mean_arx(nozzle, sysdiag):
    data, out = nozzle["records"]["estimation"], nozzle["tmp"] / "arx.json"
    r = sysdiag("identify", data, "--na", "2", "--nb", "2", "--nk", "1", "-o", out, "--json")
    assert r.code == EXIT_OK
    model = json.loads(r.out)
    assert model["structure"] == "arx" and "auto" not in model["info"]


def _oe3_dataset(path: Path, seed: int) -> Path:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(2000)
    y0 = lfilter([0.0, 1.0, -0.8, 0.5], np.poly([0.9, 0.6 + 0.6j, 0.6 - 0.6j]).real, u)
    y = y0 + rng.standard_normal(2000) * y0.std() * 0.1  # 20 dB
    data = IOData(
        u[:, None], y[:, None], 1.0, [Channel("u", "V", "voltage", "input")],
        [Channel("y", "V", "voltage", "output")],
    )  # fmt: skip
    write_dataset(path, data, make_envelope("dataset", [], {}, seed))
    return path


def test_grid_for_oe_selects_the_true_orders(sysdiag, tmp_path):
    data = _oe3_dataset(tmp_path / "oe3.h5", seed=1)
    out = tmp_path / "m.json"
    r = sysdiag("identify", data, "--grid", "--structure", "oe", "-o", out, "--json")
    assert r.code == EXIT_OK, r.err
    summary = json.loads(r.out)
    assert summary["info"]["order_selection"]["chosen"] == {"nb": 3, "nf": 3, "nk": 1}
    assert summary["info"]["order_selection"]["criterion"] == "bic"
    assert len(summary["grid"]) == 16 and sum(row["selected"] for row in summary["grid"]) == 1
    table = sysdiag("identify", data, "--grid", "--structure", "oe", "-o", out)
    assert "order search" in table.out and "nf" in table.out
