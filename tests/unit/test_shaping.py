"""Command shaping (sysdiag.shaping.design, sysdiag.shaping.evaluate) against known truths.

The twin-rotor model of the paper's eq. 11 has one complex pole pair (0.3425 Hz, zeta 0.041)
and two real poles. Its "first two modes" here are that mode and the second peak of the
unshaped response's spectrum (the paper read its modes off the response PSD; see
sysdiag.shaping.evaluate). The doublet is 1 s wide (5 samples per half): its spectrum peaks at
0.371 / 1 s = 0.37 Hz, on the mode (shape_run's default rule).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sysdiag.data import Channel
from sysdiag.errors import ConfigError
from sysdiag.model.types import Model, PolyBlock
from sysdiag.shaping.config import ShapeConfig, ShaperSpec
from sysdiag.shaping.design import (
    TargetMode,
    design,
    digital_taps,
    ei_shaper,
    theory_added_time,
    theory_residual,
    undamped_residual,
    zv_family,
)
from sysdiag.shaping.evaluate import (
    evaluate,
    modal_coordinate,
    move_window,
    perturbed_plant,
    residual_ratio,
)
from sysdiag.shaping.simulation import model_plant
from sysdiag.signals.generate import generate

TWIN_A = [1, -3.0077, 3.5001, -1.8096, 0.3407]
TWIN_B = [0.0097, -0.0086, 0.006, 0.0284]
TS = 0.2
MODE_HZ = 0.342475
FREQ_TOL_HZ = 1e-5
DOUBLET = {"type": "doublet", "width": 1.0, "amplitude": 0.2, "start": 2.0, "duration": 150.0}
#: The paper's measured attenuations (dB) at its first two modes.
PAPER_DB = {"lowpass": (5.83, 7.0), "bandstop": (0.83, 1.8)}
#: Done-when limits on the residual vibration (percent of unshaped).
ZV_EXACT_MAX, ZVD_BAND_MAX, ZVDD_BAND_MAX, EI_BAND_MAX = 5.0, 10.0, 5.0, 5.0
BAND = 0.2
#: Undamped theory at +/- 20 %: ZVD 9.5 %, ZVDD 3.0 %, EI 5.0 % (two decimals).
UNDAMPED_EDGES = {"zvd": 9.55, "zvdd": 2.95, "ei": 5.03}
UNDAMPED_TOL = 0.01
#: Exact zeros of the digital shapers, and the agreement of two residual measurements.
ZERO_TOL = 1e-12
RESIDUAL_RTOL = 1e-6
#: The exact triple zero of the digital ZVDD at ts = 0.2 s needs one slightly negative tap.
ZVDD_MIN_TAP = -1e-3


def _twin_model() -> Model:
    return Model(
        "arx",
        TS,
        [Channel("u", role="input")],
        [Channel("y")],
        poly=[PolyBlock(TWIN_A, [TWIN_B], [1], [1], [[1]], [1])],
    )


@pytest.fixture(scope="module")
def plant():
    return model_plant(_twin_model())


@pytest.fixture(scope="module")
def doublet():
    return generate(DOUBLET, TS)


def _evaluate(plant, u, specs):
    cfg = ShapeConfig.model_validate({"shapers": specs})
    shapers = [design(s, plant.modes, TS) for s in cfg.shapers]
    return evaluate(plant, u, shapers, cfg), shapers


def test_eq11_has_one_mode_at_0342_hz(plant):
    assert len(plant.modes) == 1
    assert plant.modes[0].freq_hz == pytest.approx(MODE_HZ, abs=FREQ_TOL_HZ)
    assert plant.modes[0].damping_ratio == pytest.approx(0.0414, abs=1e-3)


def test_paper_filters_lowpass_beats_bandstop_at_both_modes(plant, doublet):
    report, _ = _evaluate(
        plant,
        doublet,
        [
            {"type": "lowpass", "order": 3, "cutoff_hz": 0.1},
            {"type": "bandstop", "order": 3, "band_hz": [0.2, 0.4]},
        ],
    )
    freqs = report["frequencies"]
    assert [f["source"] for f in freqs] == ["mode 1", "response peak"]
    lp, bs = report["shapers"]
    lp_db = [a["attenuation_db"] for a in lp["attenuation_db"]]
    bs_db = [a["attenuation_db"] for a in bs["attenuation_db"]]
    print("\nattenuation dB     first mode   second mode  (sysdiag | paper)")
    for name, ours in (("lowpass", lp_db), ("bandstop", bs_db)):
        paper = PAPER_DB[name]
        print(f"{name:9s} {ours[0]:8.2f} | {paper[0]:5.2f} {ours[1]:8.2f} | {paper[1]:5.2f}")
    print(f"move time s: lowpass {lp['move_time_s']:.1f}, bandstop {bs['move_time_s']:.1f}")
    assert lp_db[0] > bs_db[0] > 0 and lp_db[1] > bs_db[1]
    assert lp["move_time_s"] > bs["move_time_s"]


def test_attenuation_equals_filter_gain_at_the_mode(plant, doublet):
    report, shapers = _evaluate(plant, doublet, [{"type": "lowpass", "cutoff_hz": 0.1}])
    z = np.exp(2j * np.pi * plant.modes[0].freq_hz * TS)
    gain_db = -20 * np.log10(abs(shapers[0].response(z)))
    assert report["shapers"][0]["attenuation_db"][0]["attenuation_db"] == pytest.approx(
        gain_db, rel=1e-6
    )


def test_impulse_shapers_meet_the_robustness_and_move_time_of_theory(plant, doublet):
    kinds = ["zv", "zvd", "zvdd", "ei"]
    report, shapers = _evaluate(plant, doublet, [{"type": k} for k in kinds])
    by = {s["label"]: s for s in report["shapers"]}
    mode = plant.modes[0]
    td = mode.damped_period()
    print("\nshaper  residual% exact  max +/-20%  undamped theory at edges  added s  theory s")
    for k in kinds:
        s, rob = by[k], by[k]["robustness"][0]
        print(
            f"{k:5s} {s['residual_pct'][0]['residual_pct']:12.3g} {rob['max_in_band_pct']:11.3f}"
            f" {rob['undamped_theory_edges_pct'][0]:12.2f} {s['added_move_time_s']:14.2f}"
            f" {s['theory_added_move_time_s']:8.3f}"
        )
        assert abs(s["added_move_time_s"] - s["theory_added_move_time_s"]) <= TS + 1e-9
        assert s["theory_added_move_time_s"] == pytest.approx(
            {"zv": 0.5, "zvd": 1.0, "zvdd": 1.5, "ei": 1.0}[k] * td
        )
        if k in UNDAMPED_EDGES:
            assert rob["undamped_theory_edges_pct"] == pytest.approx(
                [UNDAMPED_EDGES[k]] * 2, abs=UNDAMPED_TOL
            )
    assert by["zv"]["residual_pct"][0]["residual_pct"] <= ZV_EXACT_MAX
    assert by["zvd"]["robustness"][0]["max_in_band_pct"] <= ZVD_BAND_MAX
    assert by["zvdd"]["robustness"][0]["max_in_band_pct"] <= ZVDD_BAND_MAX
    assert by["ei"]["robustness"][0]["max_in_band_pct"] <= EI_BAND_MAX
    assert min(by["zv"]["robustness"][0]["freq_error"]) == pytest.approx(-0.5)


def _free_mode_amplitude(y, poles, k0, mode_pole):
    """Least-squares fit of the free response after k0 by the plant's poles: the mode's
    amplitude at k0 (an independent measurement through the simulated output)."""
    k = np.arange(y.size - k0)
    basis = np.column_stack([p**k for p in poles])
    coef, *_ = np.linalg.lstsq(basis, y[k0:].astype(complex), rcond=None)
    i = int(np.argmin(np.abs(poles - mode_pole)))
    return abs(coef[i])


@pytest.mark.parametrize("kind", ["zv", "zvd", "zvdd", "ei"])
@pytest.mark.parametrize("error", [-0.2, 0.0, 0.2])
def test_residual_through_the_true_plant_output(plant, doublet, kind, error):
    """The mode moved by +/- 20 % in the true plant: the residual from the simulated output's
    free response equals the modal-coordinate measurement of the report."""
    mode = plant.modes[0]
    sh = design(ShaperSpec(type=kind), plant.modes, TS)
    true = perturbed_plant(plant, mode, 1 + error)
    q = complex(np.exp(mode.s * (1 + error) * TS))
    u_s = sh.apply(doublet)
    k_u, k_s = move_window(doublet, 0.02)[1], move_window(u_s, 0.02)[1]
    poles = np.roots(true.den)
    amp_s = _free_mode_amplitude(true.simulate(u_s), poles, k_s, q)
    amp_u = _free_mode_amplitude(true.simulate(doublet), poles, k_u, q)
    assert amp_s / amp_u == pytest.approx(
        residual_ratio(q, u_s, doublet, 0.02), rel=RESIDUAL_RTOL, abs=1e-9
    )


def test_perturbed_plant_moves_the_mode_and_keeps_gain(plant):
    mode = plant.modes[0]
    true = perturbed_plant(plant, mode, 1.2)
    other = model_plant(
        Model(
            "arx",
            TS,
            [Channel("u", role="input")],
            [Channel("y")],
            poly=[PolyBlock(true.den, [true.num], [1], [1], [[1]], [0])],
        )
    )
    assert other.modes[0].freq_hz == pytest.approx(1.2 * mode.freq_hz, rel=1e-9)
    assert other.modes[0].damping_ratio == pytest.approx(mode.damping_ratio, rel=1e-9)
    assert true.final_value(1.0) == pytest.approx(plant.final_value(1.0), rel=1e-12)


@pytest.mark.parametrize("kind,mult", [("zv", 1), ("zvd", 2), ("zvdd", 3)])
def test_digital_zv_family_vanishes_at_the_discrete_pole(plant, kind, mult):
    mode = plant.modes[0]
    sh = design(ShaperSpec(type=kind), plant.modes, TS)
    p = complex(np.exp(mode.s * TS))
    k = np.arange(sh.b.size)
    assert sh.b.sum() == pytest.approx(1.0, abs=ZERO_TOL)
    assert sh.b.min() >= (0.0 if kind != "zvdd" else ZVDD_MIN_TAP)
    assert sh.params["min_tap"] == pytest.approx(sh.b.min())
    for m in range(mult):
        assert abs(np.sum(k**m * sh.b * p ** (-k.astype(float)))) < ZERO_TOL * sh.b.size**m


def test_continuous_theory_of_zv_family_is_zero_at_the_mode():
    mode = TargetMode(1.0, 0.05)
    for n in (1, 2, 3):
        t, a = zv_family(mode, n)
        assert theory_residual(t, a, mode.s)[0] < 1e-12
        assert t[-1] == pytest.approx(n * mode.damped_period() / 2)


def test_ei_undamped_is_the_closed_form():
    v = 0.05
    mode = TargetMode(2.0, 0.0)
    t, a, (lo, hi) = ei_shaper(mode, v)
    np.testing.assert_allclose(a, [(1 + v) / 4, (1 - v) / 2, (1 + v) / 4], atol=1e-7)
    np.testing.assert_allclose(t, [0.0, 0.25, 0.5], atol=1e-7)
    assert theory_residual(t, a, mode.s)[0] == pytest.approx(v, abs=1e-9)
    assert lo < 1 < hi
    assert undamped_residual("ei", 1.0, v) == pytest.approx(v)


def test_digital_taps_on_grid_need_no_correction():
    mode = TargetMode(1.0 / (2 * 0.5), 0.0)  # half period 0.5 s = 5 samples of 0.1 s
    t, a = zv_family(mode, 1)
    taps = digital_taps(t, a, [(complex(np.exp(mode.s * 0.1)), 1)], 0.1)
    np.testing.assert_allclose(taps, [0.5, 0, 0, 0, 0, 0.5], atol=1e-12)


def test_two_modes_convolved():
    modes = [TargetMode(0.3, 0.02, 1), TargetMode(1.1, 0.01, 2)]
    sh = design(ShaperSpec(type="zvd"), modes, 0.05)
    k = np.arange(sh.b.size)
    for m in modes:
        p = complex(np.exp(m.s * 0.05))
        assert abs(np.sum(sh.b * p ** (-k.astype(float)))) < 1e-10
    assert theory_added_time("zvd", modes[0]) + theory_added_time("zvd", modes[1]) == (
        pytest.approx(sum(m.damped_period() for m in modes))
    )


@pytest.mark.parametrize(
    "spec",
    [
        {"type": "lowpass", "cutoff_hz": 0.1, "order": 5},
        {"type": "bandstop", "band_hz": [0.2, 0.4], "order": 2},
        {"type": "notch", "q": 3.0},
        {"type": "zvd"},
    ],
)
def test_shapers_have_unit_static_gain(plant, spec):
    sh = design(ShaperSpec.model_validate(spec), plant.modes, TS)
    assert abs(sh.response(1.0)) == pytest.approx(1.0, rel=1e-9)
    step = sh.apply(np.r_[0.0, np.ones(2000)])
    assert step[-1] == pytest.approx(1.0, abs=1e-6)


def test_modal_coordinate_decays_freely_after_the_command():
    p = 0.9 * np.exp(0.3j)
    u = np.r_[np.ones(5), np.zeros(20)]
    xi = modal_coordinate(p, u)
    np.testing.assert_allclose(xi[6:], xi[5] * p ** np.arange(1, 20), rtol=1e-12)


@pytest.mark.parametrize(
    "spec,match",
    [
        ({"type": "zv", "modes": [2]}, "there is no mode 2"),
        ({"type": "zvd", "freq_hz": [0.8]}, "no mode within 10 % of 0.8 Hz"),
        ({"type": "lowpass", "cutoff_hz": 3.0}, "Nyquist"),
        ({"type": "bandstop", "band_hz": [0.2, 2.6]}, "Nyquist"),
        ({"type": "ei", "freq_hz": [2.5], "damping_ratio": [0.01]}, "Nyquist"),
    ],
)
def test_bad_shaper_specs_name_the_field(plant, spec, match):
    with pytest.raises(ConfigError, match=match) as err:
        design(ShaperSpec.model_validate(spec), plant.modes, TS, 0.1, "shape.shapers[0]")
    assert err.value.exit_code == 2
    assert "shape.shapers[0]" in err.value.message


def test_default_shapers_and_validation():
    cfg = ShapeConfig()
    assert [s.type for s in cfg.shapers] == ["zv", "zvd", "zvdd", "ei"]
    with pytest.raises(ValueError):
        ShapeConfig.model_validate({"shapers": [{"type": "lowpass"}]})
    with pytest.raises(ValueError):
        ShapeConfig.model_validate({"shapers": [{"type": "zv"}, {"type": "zv"}]})
    assert math.isclose(ShapeConfig().robustness.span, 0.5)
