"""``sysdiag validate`` through the command line, on the twin rotor of configs/trms.yaml:
the paper's ARX(2,2,1) fails whiteness, ARMAX(4,4,1,1) passes and cross-validates on the 3211
and doublet inputs close to the true plant; the artifact, plots and bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sysdiag.artifacts.dataset import read_dataset
from sysdiag.cli.main import run
from sysdiag.model.simulate import evaluation_start, simulate
from sysdiag.model.types import Model, PolyBlock

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
EXIT_OK, EXIT_VERDICT, EXIT_USAGE = 0, 1, 2
TRMS_A = [1.0, -3.0077, 3.5001, -1.8096, 0.3407]  # the paper's eq. 11
TRMS_B = [0.0097, -0.0086, 0.006, 0.0284]
VALIDATION = ("validation_3211", "validation_doublet")
#: Free-run fit of the ARMAX model against the true plant's on the same validation record, in
#: points. Measured on the configured seeds (estimation 11, validation 12 and 13): +1.14 (3211,
#: 94.53 % against 93.39 %) and +0.70 (doublet, 91.41 % against 90.72 %). Over 20 other noise
#: seeds (test_armax_passes_and_arx_fails_over_seeds..., marked slow) the gap has median -0.47,
#: lies within 3 points on 38 of the 40 records and is -4.27 at worst (seed 19, 3211): the
#: estimation error of a 300-sample record.
FIT_GAP_TOL = 3.0
#: The true plant scores about 90 % at 20 dB SNR.
TRUE_FIT_RANGE = (87.0, 95.0)
N_SEEDS = 20
#: The residual tests' false alarms: ARMAX(4,4,1,1) failed on 2 of 90 seeds (15 and 55).
ARMAX_PASS_MIN_SHARE = 0.9
GAP_WITHIN_3_MIN_SHARE = 0.85
WORST_GAP = 5.0


def _run(*args) -> int:
    return run([str(a) for a in args])


@pytest.fixture(scope="module")
def trms(tmp_path_factory):
    """The three experiments of configs/trms.yaml and the ARX(2,2,1) and ARMAX(4,4,1,1) models."""
    d = tmp_path_factory.mktemp("trms")
    cfg = CONFIGS / "trms.yaml"
    paths = {"config": cfg}
    for exp in ("estimation", *VALIDATION):
        paths[exp] = d / f"{exp}.h5"
        assert _run("acquire", "-c", cfg, "-e", exp, "-o", paths[exp], "-q") == EXIT_OK
    paths["armax"] = d / "armax.json"
    assert _run("identify", paths["estimation"], "-c", cfg, "-o", paths["armax"], "-q") == 0
    paths["arx"] = d / "arx.json"
    arx_flags = ("--structure", "arx", "--na", "2", "--nb", "2", "--nk", "1")
    code = _run("identify", paths["estimation"], "-c", cfg, *arx_flags, "-o", paths["arx"], "-q")
    assert code == EXIT_OK
    return paths


def _validate(sysdiag, trms, model, out, *extra):
    data = [trms["estimation"], *(trms[v] for v in VALIDATION)]
    return sysdiag("validate", trms[model], *data, "-c", trms["config"], "-o", out, *extra)


def _true_fit(path, initial_state: str) -> float:
    """Free-run fit of eq. 11 (C = 1: the deterministic part) on a validation record, scored
    exactly as validate scores a model."""
    data = read_dataset(path)
    block = PolyBlock(TRMS_A, [TRMS_B], [1.0], [1.0], [[1.0]], [1])
    truth = Model("poly", 0.2, data.inputs, data.outputs, poly=[block])
    y_sim = simulate(truth, data, initial_state=initial_state)
    s0 = evaluation_start(truth, initial_state, 0, data.n_samples)
    y = data.y[s0:]
    return float(100 * (1 - np.linalg.norm(y - y_sim[s0:]) / np.linalg.norm(y - y.mean())))


def test_arx_221_fails_whiteness_with_lag_one_outside_the_band(sysdiag, trms, tmp_path):
    out = tmp_path / "arx_validation.json"
    r = _validate(sysdiag, trms, "arx", out)
    assert r.code == EXIT_VERDICT
    assert len(r.err_lines) == 1 and "whiteness" in r.err and str(out) in r.err
    payload = json.loads(out.read_text())  # written before the verdict exit
    assert payload["verdict"] == "fail" and "whiteness" in payload["failed_tests"]
    white = payload["tests"]["whiteness"]
    assert white["passed"] is False and white["required"] is True
    assert abs(white["lag1"]) > white["band"] and 1 in white["lags_outside"]
    assert white["statistic"] > white["threshold"]
    est = next(d for d in payload["datasets"] if d["role"] == "estimation")
    assert est["name"] == "estimation" and est["in_residual_tests"]  # recognised by content
    # the colour shows on every record, validation records included
    for d in payload["datasets"]:
        w = d["whiteness"]["pitch"]
        assert not w["passed"] and abs(w["lag1"]) > w["band"]


def test_armax_4411_passes_and_cross_validates_like_the_true_plant(sysdiag, trms, tmp_path):
    out = tmp_path / "armax_validation.json"
    r = _validate(sysdiag, trms, "armax", out, "--plot", tmp_path / "plots")
    assert r.code == EXIT_OK, r.err
    assert "PASS" in r.out and "whiteness" in r.out
    payload = json.loads(out.read_text())
    assert payload["verdict"] == "pass" and payload["failed_tests"] == []
    assert payload["tests"]["whiteness"]["passed"] and payload["tests"]["independence"]["passed"]
    assert payload["tests"]["feedback"]["passed"]
    fits = payload["tests"]["fit"]["simulation_percent"]
    assert set(fits) == set(VALIDATION)
    for name in VALIDATION:
        truth = _true_fit(trms[name], payload["envelope"]["config"]["validate"]["initial_state"])
        assert TRUE_FIT_RANGE[0] < truth < TRUE_FIT_RANGE[1]
        assert abs(fits[name][0] - truth) <= FIT_GAP_TOL, (name, fits[name][0], truth)
    assert payload["sampling"]["diagnosis"] == "adequate"  # 5 Hz, about 10 x the bandwidth
    assert any("non-minimum phase" in n for n in payload["notes"])
    pngs = sorted(p.name for p in (tmp_path / "plots").glob("*.png"))
    assert {"residual_acf.png", "residual_ccf.png", "pole_zero.png"} <= set(pngs)
    assert "output_validation_3211.png" in pngs and "psd_validation_doublet.png" in pngs
    assert all((tmp_path / "plots" / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)


def test_artifact_envelope_flags_and_byte_identical_reruns(sysdiag, trms, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    flags = ("--max-lag", "20", "--horizon", "5", "--min-fit", "50", "-q")
    assert _validate(sysdiag, trms, "armax", a, *flags).code == EXIT_OK
    assert _validate(sysdiag, trms, "armax", b, *flags).code == EXIT_OK
    assert a.read_bytes() == b.read_bytes()
    payload = json.loads(a.read_text())
    env = payload["envelope"]
    assert env["kind"] == "validation"
    names = ["trms.yaml", "armax.json", "estimation.h5", *(f"{v}.h5" for v in VALIDATION)]
    assert [p["path"].rsplit("/", 1)[-1] for p in env["inputs"]] == names
    assert all(len(p["sha256"]) == 64 for p in env["inputs"])
    section = env["config"]["validate"]
    assert section["max_lag"] == 20 and section["horizon"] == 5
    assert section["min_fit_percent"] == 50 and section["require"] == ["whiteness", "independence"]
    fit = payload["tests"]["fit"]
    assert fit["required"] and fit["reference_source"] == "estimation record"
    assert fit["threshold"] == pytest.approx(max(50, fit["reference_percent"][0] - 20))
    assert len(payload["tests"]["whiteness"]["acf"]) == 20
    assert payload["datasets"][0]["fit"]["horizon"] == 5


def test_json_output_and_explicit_estimation_data(sysdiag, trms, tmp_path):
    out = tmp_path / "v.json"
    est = ("--estimation", trms["estimation"])
    r = sysdiag("validate", trms["armax"], trms["validation_3211"], *est, "-o", out, "--json")
    assert r.code == EXIT_OK, r.err
    payload = json.loads(r.out)
    assert payload["path"] == out.as_posix() and payload["verdict"] == "pass"
    assert [d["role"] for d in payload["datasets"]] == ["validation", "estimation"]
    assert payload["residual_datasets"] == ["estimation"]


def test_only_the_estimation_data_is_a_usage_error(sysdiag, trms, tmp_path):
    r = sysdiag("validate", trms["armax"], trms["estimation"], "-o", tmp_path / "v.json")
    assert r.code == EXIT_USAGE and len(r.err_lines) == 1 and "estimation data" in r.err
    assert not (tmp_path / "v.json").exists()


@pytest.mark.parametrize(
    ("args", "expect"),
    [
        (("{est}", "{est}", "-o", "{tmp}/v.json"), "expected a model"),
        (("{model}", "{est}", "-o", "{tmp}/v.csv"), ".json"),
        (("{model}", "{val}", "-o", "{tmp}/v.json", "--set", "validate.requir=[fit]"), "require"),
        (("{model}", "{val}", "-o", "{tmp}/v.json", "--set", "validate.require=[bogus]"), "bogus"),
        (("{model}", "{val}", "-o", "{model}/v.json"), "is a file, not a folder"),
        (("{model}", "{val}", "-o", "{tmp}/v.json", "--max-lag", "0"), "max_lag"),
    ],
    ids=[
        "dataset-as-model",
        "csv-output",
        "unknown-key",
        "unknown-test",
        "file-as-folder",
        "max-lag",
    ],
)
def test_bad_input_is_exit_2_with_one_line(sysdiag, trms, tmp_path, args, expect):
    subs = {
        "est": str(trms["estimation"]),
        "model": str(trms["armax"]),
        "val": str(trms["validation_3211"]),
        "tmp": str(tmp_path),
    }
    r = sysdiag("validate", *(a.format(**subs) for a in args))
    assert r.code == EXIT_USAGE, r.err
    assert len(r.err_lines) == 1 and expect in r.err


def test_data_without_the_models_channels_is_exit_2(sysdiag, trms, tmp_path):
    sig = tmp_path / "signal.h5"
    flags = ("--signal", "prbs", "--duration", "20", "--ts", "0.2")
    assert sysdiag("acquire", *flags, "-o", sig, "-q").code == EXIT_OK
    r = sysdiag("validate", trms["armax"], sig, "-o", tmp_path / "v.json")
    assert r.code == EXIT_USAGE and "output(s)" in r.err


def test_help_has_an_example(sysdiag):
    r = sysdiag("validate", "--help")
    assert r.code == EXIT_OK and "$ sysdiag validate" in r.out


@pytest.mark.slow
def test_armax_passes_and_arx_fails_over_seeds_and_fit_gap_distribution(tmp_path):
    """Robustness over noise seeds (core calls on the same config experiments)."""
    from sysdiag.config.loader import load_config
    from sysdiag.identify.config import IdentifyConfig
    from sysdiag.identify.registry import fit
    from sysdiag.pipeline.acquire import run_acquire
    from sysdiag.validation.validate import validate

    gaps, passes = [], 0
    for seed in range(N_SEEDS):
        experiments = ("estimation", *VALIDATION)
        seeds = [
            f"acquire.experiments.{e}.seed={seed + 100 * k}" for k, e in enumerate(experiments)
        ]
        cfg = load_config(CONFIGS / "trms.yaml", seeds)
        recs = {}
        for exp in ("estimation", *VALIDATION):
            run_acquire(cfg, tmp_path / f"{exp}.h5", exp)
            recs[exp] = read_dataset(tmp_path / f"{exp}.h5")
        armax = fit(recs["estimation"], cfg.identify).model
        arx = fit(recs["estimation"], IdentifyConfig(structure="arx", na=2, nb=2, nk=1)).model
        vals = [recs[v] for v in VALIDATION]
        rep = validate(armax, vals, cfg.validate_, recs["estimation"], list(VALIDATION))
        passes += rep.verdict == "pass"
        rep_arx = validate(arx, vals, cfg.validate_, recs["estimation"], list(VALIDATION))
        white = rep_arx.tests["whiteness"]
        assert not white.passed and 1 in white.details["lags_outside"], seed
        for name in VALIDATION:
            truth = _true_fit(tmp_path / f"{name}.h5", cfg.validate_.initial_state)
            gaps.append(rep.tests["fit"].details["simulation_percent"][name][0] - truth)
    assert passes >= ARMAX_PASS_MIN_SHARE * N_SEEDS  # 88 of 90 seeds measured
    gaps = np.asarray(gaps)
    assert abs(np.median(gaps)) < 1.5
    assert np.mean(np.abs(gaps) <= FIT_GAP_TOL) >= GAP_WITHIN_3_MIN_SHARE
    assert np.all(np.abs(gaps) <= WORST_GAP)


def test_the_models_preprocessing_is_applied_to_the_validation_data(sysdiag, trms, tmp_path):
    model = tmp_path / "armax_mean.json"
    prep = ("--set", "identify.preprocess.remove_mean=true")
    r = sysdiag("identify", trms["estimation"], "-c", trms["config"], *prep, "-o", model, "-q")
    assert r.code == EXIT_OK, r.err
    out = tmp_path / "v.json"
    data = [trms["estimation"], *(trms[v] for v in VALIDATION)]
    r = sysdiag("validate", model, *data, "-o", out, "-q")
    assert r.code == EXIT_OK, r.err
    payload = json.loads(out.read_text())
    assert payload["preprocessing"]["remove_mean"] is True
    assert payload["residual_datasets"] == ["estimation"]  # still recognised by content
