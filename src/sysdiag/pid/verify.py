"""Cross-checks of a PID loop against python-control, sensitivity curves, shaped setpoints.

python-control builds its own loop ``L = C_y P`` and closed loop ``C_r P / (1 + C_y P)`` from
:meth:`sysdiag.pid.loop.Pid.tf_y`, :meth:`~sysdiag.pid.loop.Pid.tf_r` and the plant's state space:

* margins: ``control.stability_margins`` (its polynomial method) on the continuous system
  whose frequency response on the imaginary axis is exactly that of python-control's discrete
  ``L`` on the unit circle (:func:`tustin_equivalent`); the margins are the same numbers, the
  frequencies are warped back by ``w = (2 / T) atan(w_c T / 2)``. The discrete loop is not
  passed directly: the polynomial method solves for the crossings as roots of polynomials of
  degree ``2 n`` in ``z`` whose roots cluster near ``z = 1`` at small sample times and loses
  digits there (at ``ts = 2 ms`` on the nozzle gimbal it misplaced the gain crossover), and
  its frequency-data fallback interpolates by splines that overshoot where ``|L|`` spans
  decades (its ``Ms`` was off by a factor two on the IMC loop at ``ts = 10 ms``);
* step: ``control.step_info`` of ``setpoint * T`` on the same time grid, with ``T = C_y P /
  (1 + C_y P) + F P / (1 + C_y P)``, ``F = C_r - C_y`` (:meth:`sysdiag.pid.loop.Pid.tf_ff`).

Each check reports python-control's numbers and the relative difference to sysdiag's.
"""

from __future__ import annotations

import math

import numpy as np

from sysdiag.pid.loop import Pid, closed_loop, simulate_loop
from sysdiag.pid.metrics import controller_response, frequency_grid, step_metrics
from sysdiag.pid.plant import LoopPlant

#: Points of the sensitivity curve kept for plots.
SENSITIVITY_POINTS = 800
STEP_KEYS = {
    "rise_time": "RiseTime",
    "settling_time": "SettlingTime",
    "overshoot_pct": "Overshoot",
    "undershoot_pct": "Undershoot",
    "peak": "Peak",
    "peak_time": "PeakTime",
    "settling_min": "SettlingMin",
    "settling_max": "SettlingMax",
}


def rel_diff(a: float, b: float) -> float:
    """``|a - b| / |b|`` (``|a - b|`` when ``b = 0``; 0 when both are inf or nan alike)."""
    if a is None or b is None:
        return math.nan
    if (math.isinf(a) and math.isinf(b) and a == b) or (math.isnan(a) and math.isnan(b)):
        return 0.0
    return abs(a - b) / abs(b) if b != 0 else abs(a - b)


def tustin_equivalent(sysd):
    """The continuous system with the same frequency response on the imaginary axis as the
    discrete ``sysd`` on the unit circle: ``z = (1 + s T / 2) / (1 - s T / 2)``, so that
    ``H_c(j (2 / T) tan(w T / 2)) = H(exp(j w T))``. With ``M = (I + A)^-1``, ``a = 2 / T``:
    ``A_c = a M (A - I)``, ``B_c = B``, ``C_c = 2 a C M^2``, ``D_c = D - C M B``."""
    import control

    a, b, c, d = (np.asarray(x, dtype=float) for x in (sysd.A, sysd.B, sysd.C, sysd.D))
    alpha = 2.0 / sysd.dt
    m = np.linalg.inv(np.eye(a.shape[0]) + a)
    return control.ss(alpha * m @ (a - np.eye(a.shape[0])), b, 2 * alpha * c @ m @ m, d - c @ m @ b)


def python_control_check(plant: LoopPlant, pid: Pid, ours: dict, t: np.ndarray, pc) -> dict:
    """python-control's margins and step metrics of the same loop, with relative differences
    (module docstring)."""
    import warnings

    import control

    p = plant.to_control()
    c_y, c_ff = control.ss(pid.tf_y()), control.ss(pid.tf_ff())  # interconnect in state space
    loop = c_y * p
    lc = tustin_equivalent(loop)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # division warnings at w = 0 of integrating loops
        gm, pm, sm, wpc, wgc, wms = control.stability_margins(lc)

    def unwarp(x):
        return float(2.0 / plant.ts * np.arctan(x * plant.ts / 2.0))

    m = ours["margins"]
    margins = {
        "gm": float(gm),
        "pm_deg": float(pm),
        "sm": float(sm),
        "w_pc": unwarp(wpc),
        "w_gc": unwarp(wgc),
        "w_ms": unwarp(wms),
    }
    diffs = {k: rel_diff(m[k], margins[k]) for k in ("gm", "pm_deg", "sm")}
    step = None
    if ours.get("linear_step") is not None:
        step = _step_check(p, c_y, c_ff, loop, ours["linear_step"], t, pc, diffs)
    finite = [v for v in diffs.values() if not math.isnan(v)]
    return {
        "margins": margins,
        "step_info": step,
        "rel_diff": diffs,
        "max_rel_diff": max(finite) if finite else math.nan,
        "method": "stability_margins on the Tustin w-plane equivalent; step_info",
    }


def _step_check(p, c_y, c_ff, loop, linear_step: dict, t, pc, diffs: dict) -> dict:
    import control

    cl = pc.setpoint * (control.feedback(loop, 1) + control.feedback(p, c_y) * c_ff)
    info = control.step_info(cl, T=t, SettlingTimeThreshold=pc.settle_tol)
    step = {k: float(info[v]) for k, v in STEP_KEYS.items()}
    for k in STEP_KEYS:
        diffs[f"step.{k}"] = rel_diff(linear_step[k], step[k])
    return step


def sensitivity_curve(plant: LoopPlant, pid: Pid) -> dict:
    """``|S(e^{j w ts})|`` on a thinned frequency grid (for plots)."""
    w = frequency_grid(plant.ts)
    w = w[np.linspace(0, w.size - 1, SENSITIVITY_POINTS).astype(int)]
    lw = controller_response(pid, w) * plant.freq_response(w)
    return {"w": w, "mag": np.abs(1.0 / (1.0 + lw))}


def closed_loop_model(plant: LoopPlant, pid: Pid):
    """The linear closed loop from setpoint to output as a state-space :class:`Model`."""
    from sysdiag.data import Channel
    from sysdiag.model.types import Model, StateSpaceBlock

    cl = closed_loop(plant, pid)
    ss = StateSpaceBlock(cl["A"], cl["B"][:, :1], cl["C"][:1], cl["D"][:1, :1])
    return Model(
        "ss",
        plant.ts,
        [Channel("setpoint", role="input")],
        [Channel(plant.output_name, plant.output_unit)],
        ss=ss,
    )


def shaped_setpoints(plant: LoopPlant, pid: Pid, pc, sc, n: int) -> tuple[dict, dict]:
    """Every ``shape.shapers`` entry designed for the closed loop's modes, its shaped setpoint
    step run through the loop with limits (module docstring of :mod:`sysdiag.pid.design`).

    Parameters
    ----------
    plant : LoopPlant
    pid : Pid
        The chosen tuning.
    pc : PidConfig
        The ``pid`` section (setpoint, settling tolerance).
    sc : ShapeConfig
        The ``shape`` section (the shapers, their tolerances).
    n : int
        Simulated samples.

    Returns
    -------
    (dict, dict)
        Per shaper (and ``unshaped``): step metrics, added move time and the residual
        vibration of its target modes in percent of the unshaped step's; the runs.
    """
    from sysdiag.shaping.design import design
    from sysdiag.shaping.evaluate import move_window, residual_ratio
    from sysdiag.shaping.simulation import model_plant

    cl = model_plant(closed_loop_model(plant, pid))
    r = np.full(n, pc.setpoint)
    r[0] = 0.0  # the step is at k = 1 so the shaper sees it from rest
    base = simulate_loop(plant, pid, r)
    runs, out = {"unshaped": base}, {"modes": [m.to_dict() for m in cl.modes], "shapers": {}}
    end_u = move_window(r, sc.move_tol)[1]
    out["unshaped"] = step_metrics(base.t, base.y, pc.setpoint, pc.settle_tol)
    for i, spec in enumerate(sc.shapers):
        sh = design(spec, cl.modes, plant.ts, sc.mode_tol, f"shape.shapers[{i}]")
        rs = sh.apply(r)
        run = simulate_loop(plant, pid, rs)
        runs[sh.label] = run
        res = {
            f"mode {m.index}": 100
            * residual_ratio(complex(np.exp(m.s * plant.ts)), rs, r, sc.move_tol)
            for m in sh.modes
        }
        out["shapers"][sh.label] = {
            "step": step_metrics(run.t, run.y, pc.setpoint, pc.settle_tol),
            "added_move_time_s": (move_window(rs, sc.move_tol)[1] - end_u) * plant.ts,
            "residual_pct": res,
            "targets": [m.to_dict() for m in sh.modes],
        }
    return out, runs
