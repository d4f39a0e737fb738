"""PID tuning by optimisation: minimum IAE subject to ``Ms <= ms_max`` (and margin, overshoot).

Stage 1, the gains. The parameters are ``log kp``, ``log ki``, ``log kd`` (the loop's direction
applied; derivative filter, weights and sample time from the config). A candidate is feasible
when its linear closed loop is stable, its maximum sensitivity on the frequency grid of
:func:`sysdiag.pid.metrics.frequency_grid` is at most ``ms_max`` and its phase margin at least
``min_phase_margin`` (both kept ``MS_SAFETY`` / ``PM_SAFETY_DEG`` inside, so that the refined
margins meet them), and its output returns to the setpoint. The cost is the IAE over the
horizon of the linear response to the ``pid.disturbance`` load step (``objective:
disturbance``, the default: Astrom and Hagglund's load-disturbance design), to the
``pid.setpoint`` step (``setpoint``) or their sum (``both``). An infeasible candidate costs
``INFEASIBLE_COST`` plus its violation, which pulls the search back into the feasible set.
Starts: for each of ``optimize.grid`` crossover frequencies ``wc``, ``kp = 1 / |P(wc)|`` with
the ``START_SHAPES`` of ``Ti`` and ``Td``, scaled down until feasible, plus the rule-based
tunings passed in; the ``optimize.starts`` best are refined by Nelder-Mead (deterministic).

Stage 2, the setpoint weight (``optimize.tune_setpoint_weight``). The setpoint response is
affine in b, so b in [0, 1] is chosen exactly on a fine grid, refined by bounded search: the
smallest setpoint IAE whose overshoot is at most ``max_overshoot``. Without stage 2 the
overshoot limit is a constraint of stage 1 at the configured b.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from sysdiag.errors import EstimationError
from sysdiag.pid.config import PidConfig
from sysdiag.pid.loop import Pid, closed_loop, linear_steps
from sysdiag.pid.metrics import frequency_grid, sensitivity_peak
from sysdiag.pid.plant import LoopPlant
from sysdiag.pid.tuning import Tuning, direction, make_pid

#: Cost of an infeasible candidate (feasible costs are IAE values, far below).
INFEASIBLE_COST = 1e6
#: log-gain at or below which a gain is zero.
LOG_FLOOR = -30.0
#: Nelder-Mead tolerances on the log-parameters and the cost.
XATOL, FATOL = 1e-4, 1e-9
#: Margins kept inside the Ms and phase-margin limits (grid peaks fall between points).
MS_SAFETY, PM_SAFETY_DEG = 1e-3, 0.05
#: Gain scale-downs tried to make a grid start feasible.
START_SCALES = (1.0, 0.5, 0.25, 0.125, 0.0625)
#: (Ti * wc, Td * wc) of the grid starts: PI and PID, integral action from fast to slow.
START_SHAPES = ((4.0, 0.0), (4.0, 0.5), (16.0, 0.5), (64.0, 0.5))
#: The output must be back within this fraction of the setpoint over the last 5 % of the run.
RETURN_TOL = 0.01
#: Setpoint-weight grid of stage 2.
B_GRID = 1001


class _Problem:
    """Cost evaluation with the plant's frequency response cached."""

    def __init__(self, plant: LoopPlant, cfg: PidConfig, n: int):
        self.plant, self.cfg, self.n = plant, cfg, n
        self.sgn = direction(plant)
        self.w = frequency_grid(plant.ts)
        self.pw = plant.freq_response(self.w)
        self.z = np.exp(1j * self.w * plant.ts)
        self.integ = plant.ts / (self.z - 1.0) * self.pw
        self.evaluations = 0
        self.overshoot_in_stage1 = not cfg.optimize.tune_setpoint_weight

    def pid(self, x: np.ndarray) -> Pid:
        kp, ki, kd = (math.exp(v) if v > LOG_FLOOR else 0.0 for v in x)
        return make_pid(self.cfg, self.plant, self.sgn * kp, self.sgn * ki, self.sgn * kd)

    def evaluate(self, x: np.ndarray) -> tuple[float, dict]:
        self.evaluations += 1
        pid = self.pid(np.asarray(x, dtype=float))
        rho = float(np.max(np.abs(np.linalg.eigvals(closed_loop(self.plant, pid)["A"]))))
        if rho >= 1.0:
            return INFEASIBLE_COST * 10 + rho, {"stable": False}
        a_d, b_d = pid.derivative_coeffs()
        lw = pid.kp * self.pw + pid.ki * self.integ
        if pid.kd != 0.0:
            lw = lw + b_d * (self.z - 1.0) / (self.z - a_d) * self.pw
        ms, pm = sensitivity_peak(lw), grid_phase_margin(lw)
        steps = linear_steps(self.plant, pid, self.n)
        y, h, objective = steps["y_r"], self.plant.ts, self.cfg.optimize.objective
        overshoot = max(0.0, 100.0 * (float(np.max(y)) - 1.0))
        iae = 0.0
        if objective in ("setpoint", "both"):
            iae += abs(self.cfg.setpoint) * float(np.sum(np.abs(1.0 - y)) * h)
        if objective in ("disturbance", "both"):
            iae += abs(self.cfg.disturbance) * float(np.sum(np.abs(steps["y_d"])) * h)
        viol = max(0.0, ms - self.cfg.ms_max * (1.0 - MS_SAFETY))
        if self.cfg.min_phase_margin is not None:
            viol += max(0.0, self.cfg.min_phase_margin + PM_SAFETY_DEG - pm) / 180.0
        if self.overshoot_in_stage1 and self.cfg.max_overshoot is not None:
            viol += max(0.0, overshoot - self.cfg.max_overshoot) / 100.0
        tail = max(2, self.n // 20)
        viol += max(0.0, abs(1.0 - float(np.mean(y[-tail:]))) - RETURN_TOL)
        info = {"stable": True, "ms": ms, "pm_deg": pm, "overshoot_pct": overshoot, "iae": iae}
        return (INFEASIBLE_COST + viol if viol > 0 else iae), info

    def cost(self, x) -> float:
        return self.evaluate(x)[0]


def grid_phase_margin(lw: np.ndarray) -> float:
    """Phase margin (deg) of loop values on a grid: at each crossing of ``|L| = 1`` (linear
    interpolation in the bracket) ``mod(arg L, 360) - 180``, the smallest in magnitude; inf
    without a crossing."""
    g = np.abs(lw) - 1.0
    idx = np.flatnonzero(np.sign(g[:-1]) * np.sign(g[1:]) < 0)
    if idx.size == 0:
        return math.inf
    f = g[idx] / (g[idx] - g[idx + 1])
    lc = lw[idx] + f * (lw[idx + 1] - lw[idx])
    pms = np.remainder(np.angle(lc, deg=True), 360.0) - 180.0
    return float(pms[np.argmin(np.abs(pms))])


def _log_gains(pid: Pid, sgn: float) -> np.ndarray:
    return np.array(
        [math.log(g) if g > 0 else LOG_FLOOR for g in (sgn * pid.kp, sgn * pid.ki, sgn * pid.kd)]
    )


def _grid_starts(prob: _Problem) -> list[np.ndarray]:
    wn = math.pi / prob.plant.ts
    wcs = np.geomspace(wn * 1e-4, wn * 0.3, prob.cfg.optimize.grid)
    pmag = np.abs(prob.plant.freq_response(wcs))
    starts = []
    for wc, pm in zip(wcs, pmag, strict=True):
        if not pm > 0:
            continue
        for ti, td in START_SHAPES:
            for s in START_SCALES:
                kp = s / pm
                x = np.log([kp, kp * wc / ti, max(kp * td / wc, 1e-300)])
                if td == 0.0:
                    x[2] = LOG_FLOOR
                if prob.cost(x) < INFEASIBLE_COST:
                    starts.append(x)
                    break
    return starts


def _simplex(x: np.ndarray) -> np.ndarray:
    """+20 % steps of each gain around ``x``; a vanished gain restarts at 1e-3 of kp."""
    x = np.where(x <= LOG_FLOOR, x[0] + math.log(1e-3), x)
    return np.array([x] + [x + math.log(1.2) * np.eye(x.size)[i] for i in range(x.size)])


def _refine(prob: _Problem, x0: np.ndarray) -> tuple[np.ndarray, float, int]:
    from scipy import optimize

    x, f, nit = np.asarray(x0, dtype=float), prob.cost(x0), 0
    for _ in range(2):  # a restart from the result re-expands a collapsed simplex
        res = optimize.minimize(
            prob.cost,
            x,
            method="Nelder-Mead",
            options={
                "xatol": XATOL,
                "fatol": FATOL,
                "maxiter": prob.cfg.optimize.max_iter,
                "initial_simplex": _simplex(x),
            },
        )
        nit += int(res.nit)
        if res.fun <= f:
            x, f = res.x, float(res.fun)
    return x, f, nit


def tune_setpoint_weight(plant: LoopPlant, pid: Pid, cfg: PidConfig, n: int) -> tuple[Pid, dict]:
    """Stage 2: the b in [0, 1] of least setpoint IAE within the overshoot limit."""
    from scipy import optimize

    y0 = linear_steps(plant, replace(pid, b=0.0), n)["y_r"]
    y1 = linear_steps(plant, replace(pid, b=1.0), n)["y_r"]
    limit = math.inf if cfg.max_overshoot is None else cfg.max_overshoot

    def cost(b):
        y = y0 + b * (y1 - y0)
        over = max(0.0, 100.0 * (float(np.max(y)) - 1.0))
        return float(np.sum(np.abs(1.0 - y))) * plant.ts + (INFEASIBLE_COST if over > limit else 0)

    bs = np.linspace(0.0, 1.0, B_GRID)
    costs = np.array([cost(b) for b in bs])
    i = int(np.argmin(costs))
    lo, hi = bs[max(i - 1, 0)], bs[min(i + 1, B_GRID - 1)]
    res = optimize.minimize_scalar(cost, bounds=(lo, hi), method="bounded", options={"xatol": 1e-9})
    b = float(res.x) if res.fun <= costs[i] else float(bs[i])
    feasible = cost(b) < INFEASIBLE_COST
    return replace(pid, b=b), {"setpoint_weight": b, "overshoot_met": bool(feasible)}


def tune_optimize(
    plant: LoopPlant, cfg: PidConfig, n: int, seeds: list[Tuning] | None = None
) -> Tuning:
    """Minimise the IAE subject to the Ms, margin and overshoot limits (module docstring).

    Parameters
    ----------
    plant : LoopPlant
        The plant (may be unstable: only the closed loop must be stable).
    cfg : PidConfig
        ``ms_max``, ``min_phase_margin``, ``max_overshoot``, ``optimize`` and the controller
        settings.
    n : int
        Horizon in samples.
    seeds : list of Tuning, optional
        Rule-based tunings used as extra starting points.

    Raises
    ------
    EstimationError
        No feasible start was found.
    """
    prob = _Problem(plant, cfg, n)
    starts = _grid_starts(prob)
    starts += [
        x
        for x in (_log_gains(s.pid, prob.sgn) for s in seeds or [])
        if prob.cost(x) < INFEASIBLE_COST
    ]
    if not starts:
        raise EstimationError(
            f"pid.method 'optimize': no stabilising PID with Ms <= {cfg.ms_max} found on the "
            "starting grid",
            hint="raise pid.ms_max, lower pid.min_phase_margin, or check the plant",
        )
    best_x, best_f, n_iter = None, math.inf, 0
    for x0 in sorted(starts, key=prob.cost)[: cfg.optimize.starts]:
        x, f, nit = _refine(prob, x0)
        n_iter += nit
        if f < best_f:
            best_x, best_f = x, f
    _, info = prob.evaluate(best_x)
    pid = prob.pid(best_x)
    if cfg.optimize.tune_setpoint_weight:
        pid, extra = tune_setpoint_weight(plant, pid, cfg, n)
        info.update(extra)
    info.update(
        evaluations=prob.evaluations,
        iterations=n_iter,
        starts=len(starts),
        objective=cfg.optimize.objective,
        horizon_s=n * plant.ts,
    )
    return Tuning("optimize", pid, info)
