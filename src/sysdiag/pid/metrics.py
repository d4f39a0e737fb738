"""Loop metrics: gain and phase margins, maximum sensitivity, step and disturbance metrics.

The definitions are python-control's, so each number can be checked against it:

* margins (:func:`loop_margins`) as ``control.stability_margins`` of the loop ``L = C_y P``:
  the phase crossovers are the frequencies in ``[0, pi / ts)`` where ``L`` is real and
  negative, the gain margin ``1 / |L|`` is the one whose log is nearest zero; the gain
  crossovers are where ``|L| = 1``, the phase margin ``mod(arg L, 360) - 180`` is the one
  smallest in magnitude. ``Ms = 1 / min |1 + L|`` (python-control's stability margin ``sm``
  is ``1 / Ms``). Crossings are bracketed on a dense log-and-linear grid and refined by
  Brent's method to ``XTOL`` relative; the minimum of ``|1 + L|`` by bounded scalar
  minimisation.
* step metrics (:func:`step_metrics`) as ``control.step_info``: rise time between the first
  samples at 10 % and 90 % of the final value, settling time at the first sample after the
  last one outside the 2 % band, overshoot and undershoot in percent, peak and peak time.
"""

from __future__ import annotations

import math

import numpy as np

from sysdiag.pid.loop import LoopRun, Pid
from sysdiag.pid.plant import LoopPlant

#: Relative tolerance of refined crossover frequencies.
XTOL = 1e-13
#: Grid points per decade (log part) and linear points up to Nyquist.
GRID_PER_DECADE = 400
GRID_LINEAR = 4000
#: Lowest grid frequency relative to Nyquist.
GRID_DECADES = 6
#: Rise-time limits and settling band of ``control.step_info``.
RISE_LIMITS = (0.1, 0.9)
SETTLE_TOL = 0.02
#: Slack on the actuator limits when checking that they were respected (relative).
LIMIT_SLACK = 1e-9


def controller_response(pid: Pid, w: np.ndarray, setpoint: bool = False) -> np.ndarray:
    """``C_y`` (or ``C_r``) at ``exp(j w ts)``."""
    z = np.exp(1j * np.asarray(w, dtype=float) * pid.ts)
    a_d, b_d = pid.derivative_coeffs()
    kp, c = (pid.kp * pid.b, pid.c) if setpoint else (pid.kp, 1.0)
    out = kp + np.zeros_like(z)
    if pid.ki != 0.0:
        out = out + pid.ki * pid.ts / (z - 1.0)
    if pid.kd != 0.0:
        out = out + c * b_d * (z - 1.0) / (z - a_d)
    return out


def frequency_grid(ts: float) -> np.ndarray:
    """Dense grid in rad/s on ``(0, pi / ts)``: log-spaced plus linear, sorted."""
    wn = math.pi / ts
    logs = np.geomspace(wn * 10.0**-GRID_DECADES, wn, GRID_DECADES * GRID_PER_DECADE + 1)
    lin = np.linspace(0.0, wn, GRID_LINEAR + 1)[1:]
    w = np.unique(np.concatenate([logs, lin]))
    return w[w < wn * (1.0 - 1e-12)]


def loop_margins(plant: LoopPlant, pid: Pid, w: np.ndarray | None = None) -> dict:
    """Gain margin, phase margin and maximum sensitivity of ``L = C_y P``.

    Returns
    -------
    dict
        ``gm`` (ratio, inf when the phase never crosses -180 deg), ``gm_db``, ``pm_deg``,
        ``ms``, ``sm = 1 / ms``, the frequencies ``w_pc``, ``w_gc``, ``w_ms`` (rad/s, nan
        when undefined), and every crossing found (``phase_crossovers``, ``gain_crossovers``).
    """
    from scipy import optimize

    w = frequency_grid(plant.ts) if w is None else np.asarray(w, dtype=float)

    def loop(x):
        x = np.atleast_1d(x)
        return controller_response(pid, x) * plant.freq_response(x)

    lw = loop(w)
    pcs = [
        optimize.brentq(lambda x: loop(x)[0].imag, w[i], w[i + 1], xtol=1e-300, rtol=XTOL)
        for i in _sign_changes(lw.imag)
        if min(lw[i].real, lw[i + 1].real) < 0
    ]
    pcs = [x for x in pcs if loop(x)[0].real <= 0.0]
    dc = _dc_loop(plant, pid)
    if dc is not None and dc < 0:
        pcs.insert(0, 0.0)
    gcs = [
        optimize.brentq(lambda x: abs(loop(x)[0]) - 1.0, w[i], w[i + 1], xtol=1e-300, rtol=XTOL)
        for i in _sign_changes(np.abs(lw) - 1.0)
    ]
    gms = np.array([1.0 / abs(dc if x == 0.0 else loop(x)[0].real) for x in pcs])
    pms = np.array([np.remainder(np.angle(loop(x)[0], deg=True), 360.0) - 180.0 for x in gcs])
    i_ms = int(np.argmin(np.abs(1.0 + lw)))
    lo, hi = w[max(i_ms - 1, 0)], w[min(i_ms + 1, w.size - 1)]
    res = optimize.minimize_scalar(
        lambda x: abs(1.0 + loop(x)[0]),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": XTOL * hi},
    )
    w_ms, sm = (
        (res.x, float(res.fun))
        if res.fun < abs(1 + lw[i_ms])
        else (w[i_ms], float(abs(1 + lw[i_ms])))
    )
    out = {
        "gm": math.inf,
        "gm_db": math.inf,
        "w_pc": math.nan,
        "pm_deg": math.inf,
        "w_gc": math.nan,
        "ms": 1.0 / sm,
        "sm": sm,
        "w_ms": float(w_ms),
        "phase_crossovers": [float(x) for x in pcs],
        "gain_crossovers": [float(x) for x in gcs],
    }
    if gms.size and not np.all(np.isinf(gms)):
        i = int(np.argmin(np.abs(np.log(gms))))
        out.update(gm=float(gms[i]), gm_db=float(20 * np.log10(gms[i])), w_pc=float(pcs[i]))
    if pms.size:
        i = int(np.argmin(np.abs(pms)))
        out.update(pm_deg=float(pms[i]), w_gc=float(gcs[i]))
    return out


def _sign_changes(x: np.ndarray) -> np.ndarray:
    s = np.sign(x)
    return np.flatnonzero(s[:-1] * s[1:] < 0)


def _dc_loop(plant: LoopPlant, pid: Pid) -> float | None:
    """``L(1)`` when finite (no integrator in the loop), else None."""
    if pid.ki != 0.0 or plant.kind() == "integrating":
        return None
    n = plant.n_states
    try:
        p1 = (plant.C @ np.linalg.solve(np.eye(n) - plant.A, plant.B))[0, 0]
    except np.linalg.LinAlgError:
        return None
    return float(pid.kp * p1)


def sensitivity_peak(lw: np.ndarray) -> float:
    """``max |1 / (1 + L)|`` over given loop values (grid estimate)."""
    return float(1.0 / np.min(np.abs(1.0 + lw)))


def step_metrics(
    t: np.ndarray, y: np.ndarray, final: float, settle_tol: float = SETTLE_TOL
) -> dict:
    """Step-response metrics with ``control.step_info``'s definitions (module docstring).

    Parameters
    ----------
    t, y : ndarray
        Time and response.
    final : float
        The final (steady-state) value, non-zero.
    settle_tol : float
        Settling band, relative to ``final``.

    Returns
    -------
    dict
        ``rise_time``, ``settling_time`` (nan when not settled), ``settling_min``,
        ``settling_max``, ``overshoot_pct``, ``undershoot_pct``, ``peak``, ``peak_time``,
        ``steady_state``.
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    sgn = np.sign(final)
    lo_hits = np.flatnonzero(sgn * (y - RISE_LIMITS[0] * final) >= 0)
    hi_hits = np.flatnonzero(sgn * (y - RISE_LIMITS[1] * final) >= 0)
    nan = math.nan
    rise = float(t[hi_hits[0]] - t[lo_hits[0]]) if hi_hits.size and lo_hits.size else nan
    outside = np.flatnonzero(np.abs(y / final - 1.0) >= settle_tol)
    settled = 0 if outside.size == 0 else outside[-1] + 1
    settling = float(t[settled]) if settled < t.size else nan
    after = y[hi_hits[0] :] if hi_hits.size else y
    dy = abs((sgn * y).max()) - abs(final)
    y_us = y[int((sgn * y).argmin())]
    i_pk = int(np.abs(y).argmax())
    return {
        "rise_time": rise,
        "settling_time": settling,
        "settling_min": float(min(after.min(), final)),
        "settling_max": float(max(after.max(), final)),
        "overshoot_pct": float(abs(100.0 * dy / final)) if dy > 0 else 0.0,
        "undershoot_pct": float(-100.0 * y_us / final) if sgn * y_us < 0 else 0.0,
        "peak": float(abs(y[i_pk])),
        "peak_time": float(t[i_pk]),
        "steady_state": float(final),
    }


def actuator_metrics(run: LoopRun, pid: Pid) -> dict:
    """Peak actuator effort, time in saturation and whether the limits held."""
    v = run.v
    ok = True
    if pid.u_max is not None:
        ok &= bool(np.all(v <= pid.u_max + LIMIT_SLACK * (1 + abs(pid.u_max))))
    if pid.u_min is not None:
        ok &= bool(np.all(v >= pid.u_min - LIMIT_SLACK * (1 + abs(pid.u_min))))
    max_rate = float(np.max(np.abs(np.diff(np.concatenate([[0.0], v]))))) / pid.ts
    if pid.rate_limit is not None:
        ok &= max_rate <= pid.rate_limit * (1 + LIMIT_SLACK)
    return {
        "peak_effort": float(np.max(np.abs(v))),
        "peak_rate": max_rate,
        "time_limited_s": float(run.limited.sum() * pid.ts),
        "limits_respected": bool(ok),
    }


def disturbance_metrics(run: LoopRun, settle_tol: float = SETTLE_TOL) -> dict:
    """A load-disturbance step from rest at ``r = 0``: peak deviation, its time, IAE and the
    recovery time (after which ``|y|`` stays within ``settle_tol`` of the peak)."""
    y, t = run.y, run.t
    i_pk = int(np.argmax(np.abs(y)))
    peak = float(abs(y[i_pk]))
    outside = np.flatnonzero(np.abs(y) > settle_tol * peak) if peak > 0 else np.zeros(0, int)
    k = 0 if outside.size == 0 else outside[-1] + 1
    return {
        "peak_deviation": peak,
        "peak_time": float(t[i_pk]),
        "iae": float(np.sum(np.abs(y)) * (t[1] - t[0])) if t.size > 1 else 0.0,
        "recovery_time": float(t[k]) if k < t.size else math.nan,
        "final_deviation": float(y[-1]),
    }
