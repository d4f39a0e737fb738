"""Tune, verify and compare PID loops: what ``sysdiag pid`` computes.

For every method (``pid.method`` first, then ``pid.compare``) the loop is verified by
simulation and by python-control (:mod:`sysdiag.pid.verify`):

* margins and Ms of ``L = C_y P`` (:func:`sysdiag.pid.metrics.loop_margins`);
* the linear step of size ``pid.setpoint`` (no limits): rise, overshoot, settling, peak;
* the same step with the actuator limits and anti-windup: the same metrics, the peak effort,
  the time the actuator spent limited, whether its limits held and the windup overshoot
  (overshoot with limits minus overshoot without);
* the load-disturbance step ``pid.disturbance`` at the plant input, with limits;
* python-control's ``stability_margins`` and ``step_info`` on its own interconnection of the
  same loop, and the largest relative difference to the numbers above.

With ``pid.shaped_setpoint`` the ``shape.shapers`` are designed for the closed loop's modes
(``C_r P / (1 + C_y P)`` of the chosen tuning) and the shaped setpoint steps run through the
loop with its limits (:func:`sysdiag.pid.verify.shaped_setpoints`).

Every run is simulated over :func:`horizon_samples` samples.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from sysdiag.errors import SysdiagError
from sysdiag.pid.config import PidConfig
from sysdiag.pid.loop import Pid, closed_loop, is_stable, simulate_loop
from sysdiag.pid.metrics import actuator_metrics, disturbance_metrics, loop_margins, step_metrics
from sysdiag.pid.plant import LoopPlant
from sysdiag.pid.tuning import Tuning, fit_low_order, tune_rule, tune_zn

#: Default horizon: this many times the fitted model's tau1 + tau2 + theta.
HORIZON_FACTOR = 40.0
MIN_SAMPLES, MAX_SAMPLES = 100, 200_000


def horizon_samples(plant: LoopPlant, pc: PidConfig) -> int:
    """Simulated samples: ``pid.duration`` or ``HORIZON_FACTOR`` fitted time scales.

    Parameters
    ----------
    plant : LoopPlant
    pc : PidConfig

    Returns
    -------
    int
        Between ``MIN_SAMPLES`` and ``MAX_SAMPLES``; a plant whose low-order fit fails counts
        ``100 ts`` as its time scale.
    """
    if pc.duration is not None:
        n = int(round(pc.duration / plant.ts))
    else:
        try:
            fit = fit_low_order(plant)
            scale = fit["tau1"] + fit["tau2"] + fit["theta"]
        except SysdiagError:
            scale = 100 * plant.ts
        n = int(math.ceil(HORIZON_FACTOR * scale / plant.ts))
    return int(min(MAX_SAMPLES, max(MIN_SAMPLES, n)))


def tune(plant: LoopPlant, pc: PidConfig, method: str, n: int, seeds: list[Tuning]) -> Tuning:
    """One tuning by name.

    Parameters
    ----------
    plant : LoopPlant
    pc : PidConfig
    method : {"simc", "imc", "zn", "manual", "optimize"}
    n : int
        Simulated samples (the optimiser's horizon).
    seeds : list of Tuning
        Tunings already found, starting points of the optimiser.
    """
    from sysdiag.pid.optimize import tune_optimize
    from sysdiag.pid.tuning import make_pid

    if method in ("simc", "imc"):
        return tune_rule(plant, pc, method)
    if method == "zn":
        return tune_zn(plant, pc)
    if method == "manual":
        g = pc.gains
        return Tuning("manual", make_pid(pc, plant, g.kp, g.ki, g.kd), {})
    return tune_optimize(plant, pc, n, seeds)


def _dc_gain(plant: LoopPlant, pid: Pid) -> float:
    cl = closed_loop(plant, pid)
    m = cl["A"].shape[0]
    return float(cl["C"][0] @ np.linalg.solve(np.eye(m) - cl["A"], cl["B"][:, 0]))


def verify(plant: LoopPlant, tuning: Tuning, pc: PidConfig, n: int) -> tuple[dict, dict]:
    """Margins, linear and limited setpoint steps, disturbance step (module docstring).

    Returns
    -------
    (dict, dict)
        The JSON-ready verification and the runs (``setpoint``, ``disturbance``).
    """
    from sysdiag.pid.verify import python_control_check

    pid = tuning.pid
    stable, rho = is_stable(plant, pid)
    out = {
        "method": tuning.method,
        "gains": pid.to_dict(),
        "info": tuning.info,
        "stable": stable,
        "max_pole_modulus": rho,
        "margins": loop_margins(plant, pid),
    }
    r = np.full(n, pc.setpoint)
    d = np.full(n, pc.disturbance)
    run_sp = simulate_loop(plant, pid, r)
    run_d = simulate_loop(plant, pid, np.zeros(n), d)
    runs = {"setpoint": run_sp, "disturbance": run_d}
    out["actuator"] = actuator_metrics(run_sp, pid)
    if not stable:
        out.update(linear_step=None, step=None, disturbance=None)
        out["python_control"] = python_control_check(plant, pid, out, run_sp.t, pc)
        return out, runs
    final = _dc_gain(plant, pid) * pc.setpoint
    free = replace(pid, u_min=None, u_max=None, rate_limit=None)
    lin = simulate_loop(plant, free, r)
    out["linear_step"] = step_metrics(lin.t, lin.y, final, pc.settle_tol)
    out["step"] = step_metrics(run_sp.t, run_sp.y, final, pc.settle_tol)
    out["windup_overshoot_pct"] = out["step"]["overshoot_pct"] - out["linear_step"]["overshoot_pct"]
    out["disturbance"] = disturbance_metrics(run_d, pc.settle_tol)
    out["python_control"] = python_control_check(plant, pid, out, lin.t, pc)
    return out, runs


def comparison_row(v: dict) -> dict:
    """One row of the comparison table, from a :func:`verify` result."""
    g, m = v["gains"], v["margins"]
    row = {
        "method": v["method"],
        "kp": g["kp"],
        "ki": g["ki"],
        "kd": g["kd"],
        "b": g["b"],
        "stable": v["stable"],
        "ms": m["ms"],
        "gm_db": m["gm_db"],
        "pm_deg": m["pm_deg"],
    }
    for key, src in (("linear", v.get("linear_step")), ("limited", v.get("step"))):
        for q in ("rise_time", "overshoot_pct", "settling_time"):
            row[f"{key}_{q}"] = None if src is None else src[q]
    row["peak_effort"] = v["actuator"]["peak_effort"]
    row["time_limited_s"] = v["actuator"]["time_limited_s"]
    dist = v.get("disturbance")
    row["disturbance_peak"] = None if dist is None else dist["peak_deviation"]
    row["recovery_time"] = None if dist is None else dist["recovery_time"]
    return row


def tune_and_verify(plant: LoopPlant, pc: PidConfig, shape=None) -> dict:
    """Tune every requested method, verify each, and compose with shaping if asked.

    Parameters
    ----------
    plant : LoopPlant
    pc : PidConfig
        The ``pid`` section.
    shape : ShapeConfig, optional
        The ``shape`` section; needed with ``pid.shaped_setpoint``.

    Returns
    -------
    dict
        ``method`` (the chosen one), ``tunings`` (method -> verification), ``comparison``
        (rows), ``errors`` (method -> message for compare methods that failed),
        ``shaped`` (or None), ``runs`` (for plots), ``sensitivity`` (for plots),
        ``horizon_s``, ``ms_max``.
    """
    from sysdiag.pid.verify import sensitivity_curve, shaped_setpoints

    n = horizon_samples(plant, pc)
    methods = list(dict.fromkeys([pc.method, *pc.compare]))
    order = sorted(methods, key=lambda m: m == "optimize")  # rules first: they seed the optimiser
    tunings, errors = {}, {}
    for m in order:
        try:
            tunings[m] = tune(plant, pc, m, n, [t for t in tunings.values()])
        except SysdiagError as exc:
            if m == pc.method:
                raise
            errors[m] = exc.one_line()
    verified, runs = {}, {"setpoint": {}, "disturbance": {}}
    sens = {}
    for m in methods:
        if m not in tunings:
            continue
        verified[m], r = verify(plant, tunings[m], pc, n)
        runs["setpoint"][m], runs["disturbance"][m] = r["setpoint"], r["disturbance"]
        sens[m] = sensitivity_curve(plant, tunings[m].pid)
    shaped = None
    if pc.shaped_setpoint:
        shaped, runs["shaped"] = shaped_setpoints(plant, tunings[pc.method].pid, pc, shape, n)
    return {
        "method": pc.method,
        "tunings": verified,
        "comparison": [comparison_row(verified[m]) for m in verified],
        "errors": errors,
        "shaped": shaped,
        "runs": runs,
        "sensitivity": sens,
        "horizon_s": n * plant.ts,
        "ms_max": pc.ms_max,
    }
