"""PID design and verification (sysdiag.pid.loop*) against known truths and python-control."""

from __future__ import annotations

import math
from dataclasses import replace

import control
import numpy as np
import pytest

from sysdiag.config.loader import load_config
from sysdiag.errors import EstimationError, InputDataError
from sysdiag.pid.config import PidConfig
from sysdiag.pid.design import tune_and_verify
from sysdiag.pid.loop import Pid, closed_loop, linear_steps, simulate_loop
from sysdiag.pid.metrics import controller_response, loop_margins, step_metrics
from sysdiag.pid.plant import LoopPlant, plant_from_config
from sysdiag.pid.tuning import fit_low_order, simc_gains, tune_rule, tune_zn, ultimate_gain
from sysdiag.pid.verify import tustin_equivalent

#: Done-when limits of the optimised nozzle loop.
MS_MAX, PM_MIN, OVERSHOOT_MAX = 1.6, 45.0, 10.0
#: Agreement with python-control (relative), and of two exact computations of the same loop.
PC_RTOL = 1e-6
EXACT = 1e-9
#: Flexible mode of the nozzle's spring-mass-damper (m = 2, k = 6000, c = 5).
FLEX_HZ = math.sqrt(6000 / 2) / (2 * math.pi)
FLEX_ZETA = 5 / (2 * math.sqrt(6000 * 2))


@pytest.fixture(scope="module")
def nozzle(configs_dir_module):
    cfg = load_config(configs_dir_module / "nozzle-gimbal.yaml")
    return cfg, plant_from_config(cfg.pid)


@pytest.fixture(scope="module")
def configs_dir_module():
    from pathlib import Path

    return Path(__file__).resolve().parents[2] / "configs"


@pytest.fixture(scope="module")
def verified(nozzle):
    cfg, plant = nozzle
    return tune_and_verify(plant, cfg.pid, cfg.shape)


def _tf_plant(num, den, ts, **cfg) -> LoopPlant:
    return plant_from_config(
        PidConfig.model_validate({"ts": ts, "plant": {"type": "tf", "num": num, "den": den}, **cfg})
    )


def test_gimbal_plant_has_the_nozzle_mode_and_an_integrator(nozzle):
    _, plant = nozzle
    assert plant.kind() == "integrating"
    s = np.log(plant.poles().astype(complex)) / plant.ts
    flex = s[np.argmax(np.abs(s.imag))]
    assert abs(flex) / (2 * np.pi) == pytest.approx(FLEX_HZ, rel=1e-9)
    assert -flex.real / abs(flex) == pytest.approx(FLEX_ZETA, rel=1e-9)
    assert plant.dc_gain() == pytest.approx(1 / 0.2, rel=1e-9)  # velocity gain 1 / friction


def test_simulation_without_limits_is_the_linear_closed_loop(nozzle):
    _, plant = nozzle
    pid = Pid(1.2, 2.0, 0.03, plant.ts, b=0.7)
    n = 400
    run = simulate_loop(plant, pid, np.ones(n))
    steps = linear_steps(plant, pid, n)
    np.testing.assert_allclose(run.y, steps["y_r"], atol=EXACT)
    np.testing.assert_allclose(run.u, steps["u_r"], atol=EXACT)
    p = plant.to_control()
    c_y, c_ff = control.ss(pid.tf_y()), control.ss(pid.tf_ff())
    cl = control.feedback(c_y * p, 1) + control.feedback(p, c_y) * c_ff
    _, y_pc = control.step_response(cl, T=run.t)
    np.testing.assert_allclose(run.y, y_pc, atol=EXACT)
    dist = simulate_loop(plant, pid, np.zeros(n), np.ones(n))
    np.testing.assert_allclose(dist.y, steps["y_d"], atol=EXACT)


def test_controller_response_is_the_transfer_function(nozzle):
    _, plant = nozzle
    pid = Pid(1.2, 2.0, 0.03, plant.ts, b=0.5, c=0.3)
    w = np.array([0.3, 3.0, 30.0])
    z = np.exp(1j * w * plant.ts)
    np.testing.assert_allclose(controller_response(pid, w), pid.tf_y()(z), rtol=1e-12)
    np.testing.assert_allclose(controller_response(pid, w, True), pid.tf_r()(z), rtol=1e-12)


def test_margins_agree_with_python_control_on_a_textbook_loop():
    plant = _tf_plant([1.0], [1.0, 3.0, 3.0, 1.0], 0.05)
    pid = Pid(2.0, 1.0, 0.5, 0.05)
    ours = loop_margins(plant, pid)
    gm, pm, sm, *_ = control.stability_margins(
        tustin_equivalent(control.ss(pid.tf_y()) * plant.to_control())
    )
    assert ours["gm"] == pytest.approx(gm, rel=PC_RTOL)
    assert ours["pm_deg"] == pytest.approx(pm, rel=PC_RTOL)
    assert ours["sm"] == pytest.approx(sm, rel=PC_RTOL)


def test_step_metrics_are_step_info(nozzle):
    _, plant = nozzle
    pid = Pid(1.0, 1.0, 0.02, plant.ts)
    run = simulate_loop(plant, pid, np.full(600, 0.1))
    ours = step_metrics(run.t, run.y, 0.1)
    info = control.step_info(run.y, T=run.t, yfinal=0.1)
    assert ours["rise_time"] == pytest.approx(info["RiseTime"], rel=PC_RTOL)
    assert ours["settling_time"] == pytest.approx(info["SettlingTime"], rel=PC_RTOL)
    assert ours["overshoot_pct"] == pytest.approx(info["Overshoot"], rel=PC_RTOL)
    assert ours["peak"] == pytest.approx(info["Peak"], rel=PC_RTOL)


def test_optimised_nozzle_loop_meets_the_done_when(verified):
    opt = verified["tunings"]["optimize"]
    assert opt["stable"]
    assert opt["margins"]["ms"] <= MS_MAX
    assert opt["margins"]["pm_deg"] >= PM_MIN
    assert opt["linear_step"]["overshoot_pct"] <= OVERSHOOT_MAX
    assert opt["step"]["overshoot_pct"] <= OVERSHOOT_MAX
    assert opt["actuator"]["limits_respected"]
    assert opt["actuator"]["time_limited_s"] > 0  # the servo did saturate
    assert opt["windup_overshoot_pct"] <= 0.0  # no windup overshoot after saturation


def test_optimiser_settles_no_slower_than_simc_and_zn(verified):
    rows = {r["method"]: r for r in verified["comparison"]}
    print("\nmethod     Ms    PM deg  settling s (linear)  settling s (limited)  stable")
    for m, r in rows.items():
        print(
            f"{m:8s} {r['ms']:6.3f} {r['pm_deg']:7.1f} {r['linear_settling_time']!s:>12}"
            f" {r['limited_settling_time']!s:>20}  {r['stable']}"
        )

    def settling(m, key):
        r = rows[m]
        return r[key] if r["stable"] and r[key] is not None else math.inf

    for key in ("linear_settling_time", "limited_settling_time"):
        assert settling("optimize", key) <= settling("simc", key)
        assert settling("optimize", key) <= settling("zn", key)


def test_every_margin_and_step_metric_agrees_with_python_control(verified):
    for m, v in verified["tunings"].items():
        pc = v["python_control"]
        assert pc["max_rel_diff"] <= PC_RTOL, (m, pc["rel_diff"])
        if v["stable"]:
            assert len([k for k in pc["rel_diff"] if k.startswith("step.")]) == 8


def test_anti_windup_prevents_the_windup_overshoot(nozzle, verified):
    cfg, plant = nozzle
    pid = Pid(
        **{
            k: v
            for k, v in verified["tunings"]["optimize"]["gains"].items()
            if k not in ("ti", "td", "tf", "tt")
        }
    )
    r = np.full(800, cfg.pid.setpoint)
    with_aw = step_metrics(*_ty(simulate_loop(plant, pid, r)), cfg.pid.setpoint)
    clamp = step_metrics(
        *_ty(simulate_loop(plant, replace(pid, anti_windup="clamping"), r)), cfg.pid.setpoint
    )
    none = step_metrics(
        *_ty(simulate_loop(plant, replace(pid, anti_windup="none"), r)), cfg.pid.setpoint
    )
    assert none["overshoot_pct"] > OVERSHOOT_MAX > with_aw["overshoot_pct"]
    assert clamp["overshoot_pct"] <= OVERSHOOT_MAX


def _ty(run):
    return run.t, run.y


def test_shaped_setpoint_cancels_the_closed_loop_flex_mode(verified):
    shaped = verified["shaped"]
    flex = [m for m in shaped["modes"] if abs(m["freq_hz"] - FLEX_HZ) < 0.1 * FLEX_HZ]
    assert len(flex) == 1
    assert shaped["shapers"]["zvd"]["residual_pct"][f"mode {flex[0]['index']}"] < 1e-6
    assert shaped["shapers"]["ei"]["residual_pct"][f"mode {flex[0]['index']}"] <= 5.0


def test_simc_from_a_known_foptd_plant():
    # 2 exp(-0.3 s) / ((1.5 s + 1)(0.4 s + 1)) sampled at 0.05 s: the delay is 6 samples
    ts = 0.05
    num = [2.0]
    den = np.polymul([1.5, 1.0], [0.4, 1.0]).tolist()
    plant = plant_from_config(
        PidConfig.model_validate(
            {"ts": ts, "plant": {"type": "tf", "num": num, "den": den, "delay": 0.3}}
        )
    )
    fit = fit_low_order(plant)
    assert fit["gain"] == pytest.approx(2.0, rel=1e-9)
    assert fit["tau1"] == pytest.approx(1.5, rel=1e-4)
    assert fit["tau2"] == pytest.approx(0.4, rel=1e-3)
    assert fit["theta"] == pytest.approx(0.3, abs=1e-3)
    kp, ki, kd = simc_gains(fit, fit["theta"] + ts / 2, ts)
    kc, tc = 1.5 / (2.0 * 2 * (0.3 + ts / 2)), 2 * (0.3 + ts / 2)
    assert kp / (1 + 0.4 / 1.5) == pytest.approx(kc, rel=2e-3)
    assert ki == pytest.approx(kc / min(1.5, 4 * tc), rel=2e-3)
    assert kd == pytest.approx(kc * 0.4, rel=2e-3)


def test_ziegler_nichols_ultimate_gain_of_a_triple_lag():
    # 1 / (s + 1)^3: Ku = 8 at w = sqrt(3) in continuous time; a small ts shifts it slightly
    plant = _tf_plant([1.0], [1.0, 3.0, 3.0, 1.0], 0.001)
    ku, tu = ultimate_gain(plant)
    assert ku == pytest.approx(8.0, rel=5e-3)
    assert tu == pytest.approx(2 * math.pi / math.sqrt(3), rel=5e-3)


@pytest.mark.parametrize("method", ["simc", "imc", "zn"])
def test_rules_refuse_an_unstable_plant(method):
    plant = _tf_plant([1.0], [1.0, -1.0], 0.01)
    cfg = PidConfig(ts=0.01)
    with pytest.raises(InputDataError, match="unstable") as err:
        tune_zn(plant, cfg) if method == "zn" else tune_rule(plant, cfg, method)
    assert err.value.exit_code == 2


def test_optimiser_stabilises_an_unstable_plant():
    from sysdiag.pid.optimize import tune_optimize

    plant = _tf_plant([1.0], [1.0, -1.0], 0.01)
    cfg = PidConfig.model_validate({"ts": 0.01, "optimize": {"grid": 12, "starts": 1}})
    tuning = tune_optimize(plant, cfg, 500)
    rho = np.max(np.abs(np.linalg.eigvals(closed_loop(plant, tuning.pid)["A"])))
    assert rho < 1.0
    assert loop_margins(plant, tuning.pid)["ms"] <= MS_MAX


def test_infeasible_limits_are_an_estimation_error():
    from sysdiag.pid.optimize import tune_optimize

    plant = _tf_plant([1.0], [1.0, -1.0], 0.01)
    cfg = PidConfig.model_validate({"ts": 0.01, "ms_max": 1.01, "optimize": {"grid": 6}})
    with pytest.raises(EstimationError) as err:
        tune_optimize(plant, cfg, 200)
    assert err.value.exit_code == 3
