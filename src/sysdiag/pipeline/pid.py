"""``pid`` as a pure function of files and config: tune, verify, compare, write the pid artifact.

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
loop with its limits.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.errors import SysdiagError
from sysdiag.pid.loop import Pid, closed_loop, is_stable, simulate_loop
from sysdiag.pid.metrics import actuator_metrics, disturbance_metrics, loop_margins, step_metrics
from sysdiag.pid.plant import LoopPlant
from sysdiag.pid.tuning import Tuning, fit_low_order, tune_rule, tune_zn

#: Default horizon: this many times the fitted model's tau1 + tau2 + theta.
HORIZON_FACTOR = 40.0
MIN_SAMPLES, MAX_SAMPLES = 100, 200_000
REPORT_KIND = "pid"


def horizon_samples(plant: LoopPlant, cfg: SysdiagConfig) -> int:
    """Simulated samples: ``pid.duration`` or ``HORIZON_FACTOR`` fitted time scales."""
    if cfg.pid.duration is not None:
        n = int(round(cfg.pid.duration / plant.ts))
    else:
        try:
            fit = fit_low_order(plant)
            scale = fit["tau1"] + fit["tau2"] + fit["theta"]
        except SysdiagError:
            scale = 100 * plant.ts
        n = int(math.ceil(HORIZON_FACTOR * scale / plant.ts))
    return int(min(MAX_SAMPLES, max(MIN_SAMPLES, n)))


def tune(plant: LoopPlant, cfg: SysdiagConfig, method: str, n: int, seeds: list[Tuning]) -> Tuning:
    """One tuning by name."""
    from sysdiag.pid.optimize import tune_optimize
    from sysdiag.pid.tuning import make_pid

    pc = cfg.pid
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


def verify(plant: LoopPlant, tuning: Tuning, cfg: SysdiagConfig, n: int) -> tuple[dict, dict]:
    """Margins, linear and limited setpoint steps, disturbance step (module docstring).

    Returns
    -------
    (dict, dict)
        The JSON-ready verification and the runs (``setpoint``, ``disturbance``).
    """
    from sysdiag.pid.verify import python_control_check

    pc, pid = cfg.pid, tuning.pid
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
    """One row of the comparison table."""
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


def tune_and_verify(plant: LoopPlant, cfg: SysdiagConfig) -> dict:
    """Tune every requested method, verify each, and compose with shaping if asked.

    Returns
    -------
    dict
        ``method`` (the chosen one), ``tunings`` (method -> verification), ``comparison``
        (rows), ``errors`` (method -> message for compare methods that failed),
        ``shaped`` (or None), ``runs`` (for plots), ``sensitivity`` (for plots),
        ``horizon_s``.
    """
    from sysdiag.pid.verify import sensitivity_curve, shaped_setpoints

    pc = cfg.pid
    n = horizon_samples(plant, cfg)
    methods = list(dict.fromkeys([pc.method, *pc.compare]))
    order = sorted(methods, key=lambda m: m == "optimize")  # rules first: they seed the optimiser
    tunings, errors = {}, {}
    for m in order:
        try:
            tunings[m] = tune(plant, cfg, m, n, [t for t in tunings.values()])
        except SysdiagError as exc:
            if m == pc.method:
                raise
            errors[m] = exc.one_line()
    verified, runs = {}, {"setpoint": {}, "disturbance": {}}
    sens = {}
    for m in methods:
        if m not in tunings:
            continue
        verified[m], r = verify(plant, tunings[m], cfg, n)
        runs["setpoint"][m], runs["disturbance"][m] = r["setpoint"], r["disturbance"]
        sens[m] = sensitivity_curve(plant, tunings[m].pid)
    shaped = None
    if pc.shaped_setpoint:
        shaped, runs["shaped"] = shaped_setpoints(plant, tunings[pc.method].pid, cfg, n)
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


def run_pid(cfg: SysdiagConfig, model_path, out_path, config_path=None, plot_dir=None) -> dict:
    """Tune and verify the loop of the model (or ``pid.plant``); write the pid artifact.

    Returns
    -------
    dict
        ``summary`` (JSON-ready), ``result`` (with runs), ``warnings``.
    """
    from sysdiag.artifacts.atomic import check_output_path, check_plot_folder, write_text_atomic
    from sysdiag.artifacts.envelope import make_envelope
    from sysdiag.artifacts.jsonio import dumps
    from sysdiag.errors import OutputPathError
    from sysdiag.pid.plant import plant_from_config, plant_from_model

    check_output_path(out_path)
    if Path(out_path).suffix.lower() != ".json":
        raise OutputPathError(f"{out_path}: the pid result is written as .json")
    if plot_dir is not None:
        check_plot_folder(plot_dir)
    warnings = []
    if model_path is not None:
        from sysdiag.artifacts.model_io import read_model

        model, _ = read_model(model_path)
        plant = plant_from_model(model, cfg.pid, str(model_path))
        if cfg.pid.ts is not None and not math.isclose(cfg.pid.ts, plant.ts, rel_tol=1e-9):
            warnings.append(f"pid.ts = {cfg.pid.ts:g} s ignored: the model's ts is {plant.ts:g} s")
    else:
        plant = plant_from_config(cfg.pid)
    result = tune_and_verify(plant, cfg)
    warnings += [f"pid.compare '{m}': {msg}" for m, msg in result["errors"].items()]
    chosen = result["tunings"][result["method"]]
    summary = {
        "plant": {
            "source": "model" if model_path else "config",
            "ts": plant.ts,
            "kind": plant.kind(),
            "n_states": plant.n_states,
            "poles": plant.poles(),
            "input": plant.input_name,
            "output": plant.output_name,
            **plant.info,
        },
        "method": result["method"],
        "gains": chosen["gains"],
        "margins": chosen["margins"],
        "step": chosen.get("step"),
        "linear_step": chosen.get("linear_step"),
        "disturbance": chosen.get("disturbance"),
        "actuator": chosen["actuator"],
        "comparison": result["comparison"],
        "tunings": result["tunings"],
        "errors": result["errors"],
        "shaped": result["shaped"],
        "horizon_s": result["horizon_s"],
    }
    inputs = [p for p in (config_path, model_path) if p]
    section = {"system": dump_section(cfg.system), "pid": dump_section(cfg.pid)}
    if cfg.pid.shaped_setpoint:
        section["shape"] = dump_section(cfg.shape)
    files = {"pid": Path(out_path).as_posix(), "plots": []}
    if plot_dir is not None:
        from sysdiag.plotting.control import save_pid_plots

        Path(plot_dir).mkdir(exist_ok=True)
        files["plots"] = save_pid_plots(result, plot_dir)
    summary["files"] = files
    env = make_envelope(REPORT_KIND, inputs, section)
    write_text_atomic(out_path, dumps({"envelope": env, **summary}))
    return {"summary": summary, "result": result, "warnings": warnings}
