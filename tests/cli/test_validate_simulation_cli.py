"""``validate`` requires that a model simulate every validation record (issue 11, item 3).

A record the plant answered nonlinearly (the actuator saturating) and an unstable model used to
pass on white residuals alone: the fit test only reported, and a diverging simulation showed
"pass" with statistic "-" and numpy overflow warnings on stderr, or (an unstable OE model) was
refused as bad input. By default the fit on every validation record must now be at least the
estimation fit less ``fit_drop_max`` (20 points) and at least ``min_fit_percent`` (-100 %), and
a diverging simulation fails. Measured here: the twin rotor's ARMAX(4,4,1,1) scores 94.5 % on
its 3211 and 91.4 % on its doublet against 92.6 % on the estimation record (limit 72.6 %); the
3211 with the actuator clipped at half its amplitude 15.5 %; the nozzle's OE model 96.8 % on a
healthy record and 52.4 % with the force clipped at one standard deviation (limit 76.8 %).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from sysdiag.artifacts.model_io import read_model, write_model

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
EXIT_OK, EXIT_VERDICT = 0, 1
#: The default fit rule: the validation fit may fall this many points below the estimation fit.
FIT_DROP = 20.0
#: Pole radii of the diverging variants: the nozzle's OE and ARX poles moved out by 10 % (its
#: 10000-sample records overflow), the twin rotor's ARMAX poles by 20 % (finite on its
#: 150-sample records, but more than a thousand times their RMS).
NOZZLE_SCALE, TRMS_SCALE = 1.1, 1.2
SATURATED = "[{kind: actuator_saturation, limit: %s, at: 0}]"


def _run(sysdiag, *args):
    """The command with every warning an error: a warning would make it exit 4."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        return sysdiag(*args)


def _scaled(src: Path, dst: Path, scale: float, poly: str) -> Path:
    """A copy of a model whose denominator's roots are ``scale`` times farther out."""
    model, envelope = read_model(src)
    block = model.poly[0]
    if poly == "A":
        block.A = block.A * scale ** np.arange(block.A.size)
    else:
        block.F = [f * scale ** np.arange(f.size) for f in block.F]
    write_model(dst, model, envelope)
    return dst


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from sysdiag.cli.main import run

    d = tmp_path_factory.mktemp("sim")
    p: dict = {}

    def ok(*args):
        assert run([str(a) for a in args]) == EXIT_OK, args

    noz, trms = CONFIGS / "nozzle.yaml", CONFIGS / "trms.yaml"
    for key, cfg, exp, extra in (
        ("n_est", noz, "estimation", ()),
        ("n_val", noz, "validation", ()),
        ("n_sat", noz, "validation", ("--set", "acquire.experiments.validation.faults="
                                      + SATURATED % 10)),
        ("t_est", trms, "estimation", ()),
        ("t_3211", trms, "validation_3211", ()),
        ("t_doublet", trms, "validation_doublet", ()),
        ("t_sat", trms, "validation_3211", ("--set", "acquire.experiments.validation_3211.faults="
                                            + SATURATED % 0.1)),
    ):  # fmt: skip
        p[key] = d / f"{key}.h5"
        ok("acquire", "-c", cfg, "-e", exp, *extra, "-o", p[key], "-q")
    p["n_oe"], p["n_arx"], p["t_armax"] = d / "n_oe.json", d / "n_arx.json", d / "t_armax.json"
    ok("identify", p["n_est"], "-c", noz, "-o", p["n_oe"], "-q")
    arx = ("--structure", "arx", "--na", "2", "--nb", "3", "--nk", "0")
    ok("identify", p["n_est"], "-c", noz, *arx, "-o", p["n_arx"], "-q")
    ok("identify", p["t_est"], "-c", trms, "-o", p["t_armax"], "-q")
    p["n_oe_unstable"] = _scaled(p["n_oe"], d / "n_oe_unstable.json", NOZZLE_SCALE, "F")
    p["n_arx_unstable"] = _scaled(p["n_arx"], d / "n_arx_unstable.json", NOZZLE_SCALE, "A")
    p["t_unstable"] = _scaled(p["t_armax"], d / "t_unstable.json", TRMS_SCALE, "A")
    p["noz"], p["trms"] = noz, trms
    return p


def _validate(sysdiag, runs, model, records, config, out):
    r = _run(sysdiag, "validate", runs[model], *(runs[k] for k in records), "-c", runs[config],
             "-o", out)  # fmt: skip
    return r, json.loads(out.read_text())


def test_twin_rotor_armax_simulates_its_3211_and_doublet(sysdiag, runs, tmp_path):
    r, payload = _validate(
        sysdiag, runs, "t_armax", ("t_est", "t_3211", "t_doublet"), "trms", tmp_path / "v.json"
    )
    assert r.code == EXIT_OK, r.err
    fit = payload["tests"]["fit"]
    assert fit["required"] and fit["passed"] and fit["reference_source"] == "estimation record"
    assert fit["threshold"] == pytest.approx(fit["reference_percent"][0] - FIT_DROP)
    assert fit["statistic"] >= fit["threshold"] and "fit_drop_max" in fit["rule"]
    # linearity on new data: the coherence test judges the validation records too
    assert {"t_3211:pitch/main_rotor", "t_doublet:pitch/main_rotor"} <= set(
        payload["tests"]["coherence"]["min_in_band"]
    )


@pytest.mark.parametrize(
    ("model", "records", "config"),
    [
        ("t_armax", ("t_est", "t_sat"), "trms"),
        ("n_oe", ("n_est", "n_sat"), "noz"),
    ],
    ids=["trms-3211-clipped-at-half", "nozzle-force-clipped-at-1-std"],
)
def test_a_saturated_validation_record_fails_the_fit_rule(sysdiag, runs, tmp_path, model, records,
                                                          config):  # fmt: skip
    r, payload = _validate(sysdiag, runs, model, records, config, tmp_path / "v.json")
    assert r.code == EXIT_VERDICT, r.err
    assert len(r.err_lines) == 1 and "fit" in r.err
    fit = payload["tests"]["fit"]
    assert payload["failed_tests"] == ["fit"]  # the residuals of the estimation record are white
    assert fit["statistic"] < fit["threshold"] == pytest.approx(fit["reference_percent"][0] - 20)
    assert any("does not simulate" in n for n in payload["notes"])


@pytest.mark.parametrize(
    ("model", "records", "config", "predictor_diverges"),
    [
        ("n_arx_unstable", ("n_est", "n_val"), "noz", False),
        ("n_oe_unstable", ("n_est", "n_val"), "noz", True),
    ],
    ids=["arx-simulation-overflows", "oe-predictor-diverges"],
)
def test_a_diverging_model_fails_without_warnings(sysdiag, runs, tmp_path, model, records, config,
                                                  predictor_diverges):  # fmt: skip
    r, payload = _validate(sysdiag, runs, model, records, config, tmp_path / "v.json")
    assert r.code == EXIT_VERDICT, r.err
    assert len(r.err_lines) == 1 and "Warning" not in r.err
    fit = payload["tests"]["fit"]
    assert fit["required"] and not fit["passed"]
    assert fit["diverged"] == ["n_val"] and fit["statistic"] is None
    assert not payload["tests"]["stability"]["passed"]
    assert any("simulation diverges" in n for n in payload["notes"])
    assert all(d["fit"]["simulation_diverged"] == [True] for d in payload["datasets"])
    if predictor_diverges:  # OE: the predictor is the simulation
        assert not payload["tests"]["whiteness"]["passed"]
        assert all(d["predictor_diverged"] for d in payload["datasets"])


def test_an_unstable_armax_model_fails_the_fit_rule(sysdiag, runs, tmp_path):
    """Poles at 1.18: the simulation of the 300-sample estimation record diverges, so the
    reference is the fit the model recorded (92.5 %); the estimated initial state keeps the
    150-sample validation runs finite, at 3.6 % and 16 %."""
    records = ("t_est", "t_3211", "t_doublet")
    r, payload = _validate(sysdiag, runs, "t_unstable", records, "trms", tmp_path / "v.json")
    assert r.code == EXIT_VERDICT and "Warning" not in r.err
    fit = payload["tests"]["fit"]
    assert fit["required"] and not fit["passed"] and fit["reference_source"] == "model"
    assert fit["statistic"] < fit["threshold"]
    est = next(d for d in payload["datasets"] if d["role"] == "estimation")
    assert est["fit"]["simulation_diverged"] == [True]
