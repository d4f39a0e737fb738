"""``sysdiag extract-params`` through the command line, each result against a known truth.

The datasets and models are built through the CLI (acquire -> identify [-> bode]) once per
module; the truth is the config's simulated plant.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sysdiag.artifacts.envelope import sha256_file
from sysdiag.cli.main import run

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
EXIT_USAGE, EXIT_ESTIMATION = 2, 3
TRUTH = {"m": 2.0, "k": 6000.0, "c": 5.0}
#: The exact pole/gain map on an OE model of 10 000 samples at 30 dB SNR.
MODEL_TOL = 0.005
#: The paper's FRF reading of the model's FRF (read on its continuous equivalent: as close as
#: the pole/gain map; the raw ZOH model's -90/+90 degree crossing lay 0.13 % below fn).
FRF_READING_TOL = 0.005
#: The reading of a measured H1 estimate (three Welch averages of 5000 samples).
MEASURED_FRF_TOL = 0.02
#: LSCF on a noise-free model FRF: frequency and damping ratio of the mode.
LSCF_FREQ_TOL, LSCF_DAMPING_TOL = 1e-3, 0.01
#: The twin rotor's modal values (noise-free ARMAX on its own structure: exact).
TRMS_FREQ_HZ, TRMS_FREQ_TOL = 0.342, 0.002
TRMS_ZETA, TRMS_ZETA_TOL = 0.041, 0.003
TRMS_POLES, TRMS_POLE_TOL = (0.753, 0.469), 0.002
TRMS_ZEROS, TRMS_ZERO_TOL = (complex(0.980, 1.328), complex(0.980, -1.328), -1.074), 0.002
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run_ok(*args) -> None:
    code = run([str(a) for a in args])
    assert code == 0, f"{args}: exit {code}"


@pytest.fixture(scope="module")
def nozzle(tmp_path_factory):
    """``variant -> (config, data.h5, model.json)`` for the acceleration and displacement rigs."""
    out = {}
    for variant, cfg in (
        ("acceleration", "nozzle.yaml"),
        ("displacement", "nozzle-displacement.yaml"),
    ):
        tmp = tmp_path_factory.mktemp(variant)
        data, model = tmp / "data.h5", tmp / "model.json"
        _run_ok("acquire", "-c", CONFIGS / cfg, "-e", "estimation", "-o", data, "-q")
        _run_ok("identify", data, "-c", CONFIGS / cfg, "-o", model, "-q")
        out[variant] = (CONFIGS / cfg, data, model)
    return out


@pytest.fixture(scope="module")
def trms_model(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("trms")
    data, model = tmp / "data.h5", tmp / "model.json"
    cfg = CONFIGS / "trms.yaml"
    _run_ok(
        "acquire", "-c", cfg, "-e", "estimation", "--set", "acquire.noise=null", "-o", data, "-q"
    )
    _run_ok("identify", data, "-c", cfg, "-o", model, "-q")
    return cfg, model


@pytest.fixture(scope="module")
def first_order_model(nozzle):
    cfg, data, model = nozzle["acceleration"]
    path = model.parent / "arx111.json"
    _run_ok(
        "identify",
        data,
        "-c",
        cfg,
        "--structure",
        "arx",
        "--na",
        "1",
        "--nb",
        "1",
        "--nk",
        "1",
        "-o",
        path,
        "-q",
    )
    return cfg, path


@pytest.fixture(scope="module")
def displacement_frfs(nozzle):
    """(model frf, data frf) of the displacement rig from ``sysdiag bode``."""
    cfg, data, model = nozzle["displacement"]
    frf = model.parent / "frf.csv"
    _run_ok("bode", model, "-c", cfg, "--data", data, "--nperseg", "5000", "-o", frf, "-q")
    return cfg, frf, model.parent / "frf_data.csv"


def _assert_within(params: dict, tol: float, names=("m", "k", "c"), ci: bool = True) -> None:
    for name in names:
        p, truth = params[name], TRUTH[name]
        assert abs(p["value"] - truth) <= tol * truth, (name, p["value"])
        if ci:
            assert p["ci95"][0] <= truth <= p["ci95"][1], (name, p["ci95"])


def _files(folder: Path) -> set[str]:
    return {p.relative_to(folder).as_posix() for p in folder.rglob("*")}


# --- 1. the nozzle: m, k, c by both methods -----------------------------------------------------


@pytest.mark.parametrize("variant", ["acceleration", "displacement"])
def test_nozzle_sdof_both_methods_recover_the_truth(sysdiag, nozzle, tmp_path, variant):
    cfg, _, model = nozzle[variant]
    out = tmp_path / "params.json"
    r = sysdiag("extract-params", model, "-c", cfg, "-o", out, "--json")
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    assert payload == json.loads(out.read_text())
    assert payload["template"] == "sdof" and payload["method"] == "both"
    assert payload["quantity"] == variant
    _assert_within(payload["parameters"], MODEL_TOL)
    assert payload["parameters"]["m"]["unit"] == "kg"
    assert set(payload["parameters"]["m"]) >= {"value", "unit", "ci95", "method", "std"}
    reading = payload["frf_reading"]
    _assert_within(reading["parameters"], FRF_READING_TOL, ci=False)
    assert "peak_ratio" in reading["readings"] and "f_phase_crossing_hz" in reading["readings"]
    assert payload["truth"]["values"]["m"] == TRUTH["m"]
    errors = payload["truth"]["error_percent"]
    assert abs(errors["parameters"]["k"]) < 100 * MODEL_TOL
    assert abs(errors["frf_reading"]["k"]) < 100 * FRF_READING_TOL
    assert len(payload["modal"]["channels"]) == 1


def test_sdof_table_shows_both_methods_and_the_truth(sysdiag, nozzle, tmp_path):
    cfg, _, model = nozzle["acceleration"]
    r = sysdiag("extract-params", model, "-c", cfg, "-o", tmp_path / "p.json")
    assert r.code == 0, r.err
    header = next(line for line in r.out.splitlines() if "parameter" in line)
    assert header.split() == ["parameter", "unit", "truth", "model", "frf-reading"]
    rows = {line.split()[0]: line.split() for line in r.out.splitlines() if line.strip()}
    for name in ("m", "k", "c", "fn_hz", "zeta"):
        assert name in rows
    assert rows["m"][1:3] == ["kg", "2"] and rows["k"][2] == "6000"
    assert "modal analysis accel/force" in r.out and "mode 1" in r.out
    assert r.err == ""


def test_artifact_envelope_and_byte_identical_reruns(sysdiag, nozzle, tmp_path):
    cfg, _, model = nozzle["displacement"]
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    for out in (a, b):
        assert sysdiag("extract-params", model, "-c", cfg, "-o", out, "-q").code == 0
    assert a.read_bytes() == b.read_bytes()
    env = json.loads(a.read_text())["envelope"]
    assert env["kind"] == "params"
    assert env["inputs"][0] == {"path": model.name, "sha256": sha256_file(model)}
    assert env["config"]["extract_params"]["quantity"] == "displacement"  # resolved


# --- 2. the twin rotor: modes, time constants, non-minimum-phase zeros ---------------------------


def test_trms_modal_template(sysdiag, trms_model, tmp_path):
    cfg, model = trms_model
    r = sysdiag(
        "extract-params",
        model,
        "-c",
        cfg,
        "--template",
        "modal",
        "-o",
        tmp_path / "modal.json",
        "--json",
    )
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    (ch,) = payload["modal"]["channels"].values()
    (mode,) = ch["modes"]
    assert abs(mode["freq_hz"] - TRMS_FREQ_HZ) <= TRMS_FREQ_TOL
    assert abs(mode["damping_ratio"] - TRMS_ZETA) <= TRMS_ZETA_TOL
    poles = sorted((p["pole_z"] for p in ch["real_poles"]), reverse=True)
    np.testing.assert_allclose(poles, TRMS_POLES, atol=TRMS_POLE_TOL)
    assert all(p["kind"] == "lag" for p in ch["real_poles"])
    zeros = [complex(*z["zero_z"]) for z in ch["zeros"]]
    for want in TRMS_ZEROS:
        k = int(np.argmin([abs(z - want) for z in zeros]))
        assert abs(zeros[k] - want) <= TRMS_ZERO_TOL, (want, zeros)
        assert ch["zeros"][k]["flags"] == ["non-minimum phase (|z| > 1)"]
    assert ch["delay_samples"] == 1
    params = payload["parameters"]
    assert abs(params["mode1_fn_hz"]["value"] - TRMS_FREQ_HZ) <= TRMS_FREQ_TOL
    assert {"pole1_tau_s", "pole2_tau_s", "delay_s"} <= set(params)
    table = sysdiag(
        "extract-params", model, "-c", cfg, "--template", "modal", "-o", tmp_path / "modal2.json"
    ).out
    assert "non-minimum phase" in table and "lag 1" in table and "truth" in table


# --- 3. estimation and usage failures ------------------------------------------------------------


def test_first_order_model_has_no_mass_spring_damper(sysdiag, first_order_model, tmp_path):
    cfg, model = first_order_model
    r = sysdiag(
        "extract-params", model, "-c", cfg, "-o", tmp_path / "p.json", "--plot", tmp_path / "plots"
    )
    assert r.code == EXIT_ESTIMATION
    assert len(r.err_lines) == 1 and r.out == ""
    assert r.err.startswith("error: ") and "no oscillatory pole pair" in r.err
    assert "arx111.json" in r.err
    assert _files(tmp_path) == set()


def test_quantity_that_contradicts_the_model_is_exit_2(sysdiag, nozzle, tmp_path):
    cfg, _, model = nozzle["acceleration"]
    r = sysdiag(
        "extract-params", model, "-c", cfg, "--quantity", "displacement", "-o", tmp_path / "p.json"
    )
    assert r.code == EXIT_USAGE
    assert len(r.err_lines) == 1
    assert "measures acceleration" in r.err and "displacement" in r.err
    assert _files(tmp_path) == set()


def test_wrong_artifact_kind_or_template_is_exit_2(sysdiag, nozzle, tmp_path):
    cfg, data, model = nozzle["acceleration"]
    params = tmp_path / "params.json"
    assert sysdiag("extract-params", model, "-c", cfg, "-o", params, "-q").code == 0
    cases = [
        ((params,), "is a params artifact"),
        ((data,), "template 'sdof' needs a model or frf"),
        ((model, "--template", "lscf"), "template 'lscf' needs a frf"),
        ((model, "-o", tmp_path / "p.txt"), "written as .json"),
    ]
    for args, message in cases:
        extra = () if "-o" in args else ("-o", tmp_path / "out.json")
        r = sysdiag("extract-params", *args, "-c", cfg, *extra)
        assert r.code == EXIT_USAGE, (args, r.err)
        assert len(r.err_lines) == 1 and message in r.err, r.err
    assert _files(tmp_path) == {"params.json"}


def test_frf_without_coherent_band_is_exit_3(sysdiag, nozzle, tmp_path):
    cfg, _, model = nozzle["acceleration"]
    noisy = tmp_path / "noisy.h5"
    _run_ok(
        "acquire",
        "-c",
        cfg,
        "-e",
        "estimation",
        "--set",
        "acquire.noise.snr_db=-30",
        "-o",
        noisy,
        "-q",
    )
    _run_ok("bode", model, "--data", noisy, "-o", tmp_path / "frf.csv", "-q")
    before = _files(tmp_path)
    r = sysdiag(
        "extract-params",
        tmp_path / "frf_data.csv",
        "--template",
        "lscf",
        "-o",
        tmp_path / "lscf.json",
        "--plot",
        tmp_path / "plots",
    )
    assert r.code == EXIT_ESTIMATION
    assert len(r.err_lines) == 1 and "no coherent band" in r.err
    assert _files(tmp_path) == before


# --- frf inputs ----------------------------------------------------------------------------------


def test_sdof_reading_of_a_measured_frf(sysdiag, displacement_frfs, tmp_path):
    cfg, _, data_frf = displacement_frfs
    r = sysdiag("extract-params", data_frf, "-c", cfg, "-o", tmp_path / "p.json", "--json")
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    assert payload["method"] == "frf-reading" and payload["quantity"] == "displacement"
    assert payload["band"]["from"].startswith("coherent span")
    _assert_within(payload["parameters"], MEASURED_FRF_TOL, ci=False)
    for name in ("k", "c"):  # the Monte Carlo interval of the random-error band
        lo, hi = payload["parameters"][name]["ci95"]
        assert lo <= TRUTH[name] <= hi
    assert "G0_dB" in payload["frf_reading"]["readings"]


def test_method_model_on_a_frf_is_exit_2(sysdiag, displacement_frfs, tmp_path):
    cfg, frf, _ = displacement_frfs
    r = sysdiag("extract-params", frf, "-c", cfg, "--method", "model", "-o", tmp_path / "p.json")
    assert r.code == EXIT_USAGE and "needs a model artifact" in r.err


# --- 4. plots ------------------------------------------------------------------------------------


def test_lscf_on_a_model_frf_with_stabilization_chart(sysdiag, displacement_frfs, tmp_path):
    cfg, frf, _ = displacement_frfs
    plots = tmp_path / "plots"
    r = sysdiag(
        "extract-params",
        frf,
        "-c",
        cfg,
        "--template",
        "lscf",
        "--fmin",
        "1",
        "--fmax",
        "40",
        "-o",
        tmp_path / "lscf.json",
        "--plot",
        plots,
        "--json",
    )
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    (mode,) = payload["lscf"]["selected"]
    fn, zeta = np.sqrt(6000 / 2) / (2 * np.pi), 5 / (2 * np.sqrt(6000 * 2))
    assert abs(mode["freq_hz"] - fn) <= LSCF_FREQ_TOL * fn
    assert abs(mode["damping_ratio"] - zeta) <= LSCF_DAMPING_TOL * zeta
    assert payload["band"] == {"band_hz": [1.0, 40.0], "from": "extract_params.band_hz"}
    png = plots / "lscf_stabilization.png"
    assert payload["plots"] == [png.as_posix()]
    data = png.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 10_000
    assert _files(plots) == {"lscf_stabilization.png"}


def test_model_pole_zero_map_png(sysdiag, trms_model, tmp_path):
    cfg, model = trms_model
    plots = tmp_path / "plots"
    r = sysdiag(
        "extract-params",
        model,
        "-c",
        cfg,
        "--template",
        "modal",
        "-o",
        tmp_path / "modal.json",
        "--plot",
        plots,
        "-q",
    )
    assert r.code == 0, r.err
    data = (plots / "modal_pole_zero.png").read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 10_000
    assert _files(tmp_path) == {"modal.json", "plots", "plots/modal_pole_zero.png"}


def test_help_has_examples(sysdiag):
    r = sysdiag("extract-params", "--help")
    assert r.code == 0
    assert "$ sysdiag extract-params" in r.out and "--template" in r.out


def test_a_failure_while_writing_leaves_no_files(sysdiag, trms_model, tmp_path, monkeypatch):
    import sysdiag.plotting.modal as pm

    def broken(*args, **kwargs):
        raise RuntimeError("renderer exploded")

    monkeypatch.setattr(pm, "plot_pole_zero", broken)
    cfg, model = trms_model
    r = sysdiag(
        "extract-params",
        model,
        "-c",
        cfg,
        "--template",
        "modal",
        "-o",
        tmp_path / "modal.json",
        "--plot",
        tmp_path / "plots",
    )
    assert r.code == 4 and "renderer exploded" in r.err
    assert _files(tmp_path) == set()
