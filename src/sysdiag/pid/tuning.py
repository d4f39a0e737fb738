"""Tuning rules: SIMC and IMC from a fitted low-order model, Ziegler-Nichols from the ultimate gain.

Low-order fit
-------------
The plant's step response at the sample times is fitted by least squares (the zero-order hold
is step invariant, so these are the continuous plant's step response samples):

* stable plant: ``K exp(-theta s) / ((tau1 s + 1)(tau2 s + 1))`` (SOPTD, ``tau1 >= tau2``) and
  ``K exp(-theta s) / (tau s + 1)`` (FOPTD), ``K`` the static gain;
* integrating plant: ``k' exp(-theta s) / (s (tau s + 1))``, ``k'`` the velocity gain.

Half a sample is added to ``theta`` for the sampled controller (its hold). The tuning rules
then give series-form PIDs, converted to the parallel form of :class:`sysdiag.pid.loop.Pid`:

* SIMC (Skogestad 2003): SOPTD ``Kc = tau1 / (K (tau_c + theta))``, ``Ti = min(tau1,
  4 (tau_c + theta))``, ``Td = tau2``; integrating ``Kc = 1 / (k' (tau_c + theta))``,
  ``Ti = 4 (tau_c + theta)``, ``Td = tau``.
* IMC-PID (Rivera, Morari and Skogestad 1986) on the FOPTD, ``lambda = tau_c``:
  ``Kp = (2 tau + theta) / (K (2 lambda + theta))``, ``Ti = tau + theta / 2``,
  ``Td = tau theta / (2 tau + theta)``; integrating (Chien and Fruehauf 1990, with the lag
  counted as delay ``theta' = theta + tau``): ``Kp = (2 lambda + theta') / (k' (lambda +
  theta' / 2)^2)``, ``Ti = 2 lambda + theta'``, ``Td = (lambda theta' + theta'^2 / 4) / (2
  lambda + theta')``.
* Ziegler-Nichols: ``Kp = 0.6 Ku``, ``Ti = Tu / 2``, ``Td = Tu / 8``, with ``Ku`` the smallest
  proportional gain at which the loop loses stability and ``Tu = 2 pi / w180`` its period.

``tau_c`` is ``pid.simc.tau_c`` or, when not given, the first of ``theta * ladder^k`` whose
loop is stable with ``Ms <= pid.ms_max``. A loop with a negative plant gain is tuned on
``-P`` and gets negative gains (reverse acting, :func:`direction`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sysdiag.errors import EstimationError, InputDataError
from sysdiag.model.poles import slowest_time_constant
from sysdiag.pid.config import PidConfig
from sysdiag.pid.loop import Pid, is_stable
from sysdiag.pid.metrics import frequency_grid, sensitivity_peak
from sysdiag.pid.plant import LoopPlant, require_tunable

#: The fitted response covers this many time constants of the slowest non-integrating pole.
FIT_TIME_CONSTANTS = 10.0
FIT_MAX_SAMPLES = 20000
#: Largest number of tau_c ladder steps tried.
LADDER_STEPS = 40
#: Relative step across the ultimate gain when confirming the stability boundary.
ULTIMATE_STEP = 1e-3


@dataclass
class Tuning:
    """A tuned controller and how it was obtained."""

    method: str
    pid: Pid
    info: dict = field(default_factory=dict)


def make_pid(cfg: PidConfig, plant: LoopPlant, kp: float, ki: float, kd: float) -> Pid:
    """A :class:`Pid` with the gains and the config's filter, weights, limits, anti-windup."""
    lo, hi = cfg.output_limits if cfg.output_limits is not None else (None, None)
    return Pid(
        kp,
        ki,
        kd,
        plant.ts,
        cfg.derivative_filter,
        cfg.setpoint_weight,
        cfg.derivative_setpoint_weight,
        lo,
        hi,
        plant.rate_limit,
        cfg.anti_windup,
        cfg.tracking_time,
    )


def direction(plant: LoopPlant) -> float:
    """+1 for a direct-acting loop, -1 for a reverse-acting one: the sign of the static (or
    velocity) gain, or for an unstable plant that of its first non-zero Markov parameter
    (the high-frequency gain a stabilising loop acts through)."""
    if plant.kind() == "unstable":
        x = plant.B[:, 0]
        for _ in range(plant.n_states):
            h = float(plant.C[0] @ x)
            if h != 0.0:
                return 1.0 if h > 0 else -1.0
            x = plant.A @ x
        raise InputDataError("pid: the plant's Markov parameters are all zero")
    g = plant.dc_gain()
    if g == 0.0 or not math.isfinite(g):
        raise InputDataError("pid: the plant's static (or velocity) gain is zero or undefined")
    return 1.0 if g > 0 else -1.0


def _slow_time(plant: LoopPlant) -> float:
    p = plant.poles()
    return slowest_time_constant(p[np.abs(p - 1.0) > 1e-6], plant.ts)


def step_response(plant: LoopPlant, n: int) -> np.ndarray:
    """Unit-step response of the plant from rest, ``n`` samples."""
    x = np.zeros(plant.n_states)
    y = np.zeros(n)
    a, b, c = plant.A, plant.B[:, 0], plant.C[0]
    for k in range(n):
        y[k] = c @ x
        x = a @ x + b
    return y


def fit_low_order(plant: LoopPlant) -> dict:
    """Fit SOPTD and FOPTD (stable) or integrator-lag-delay (integrating) models.

    Returns
    -------
    dict
        ``kind``, ``gain`` (K or k'), ``tau1``, ``tau2``, ``theta`` (SOPTD or integrating),
        ``fo_tau``, ``fo_theta`` (FOPTD), ``rms_error`` of each fit, ``horizon_s``.
    """
    from scipy import optimize

    kind = plant.kind()
    g = abs(plant.dc_gain())
    sgn = direction(plant)
    n = int(
        min(FIT_MAX_SAMPLES, max(50, math.ceil(FIT_TIME_CONSTANTS * _slow_time(plant) / plant.ts)))
    )
    t = np.arange(n) * plant.ts
    y = sgn * step_response(plant, n)
    scale = max(np.max(np.abs(y)), 1e-300)
    t63 = float(t[np.argmax(y >= 0.632 * y[-1])]) if kind == "stable" else _slow_time(plant)
    tau0 = max(t63, plant.ts)

    def model(x, order):
        tau1, tau2, theta = math.exp(x[0]), (math.exp(x[1]) if order == 2 else 0.0), x[-1]
        s = np.clip(t - theta, 0.0, None)
        if kind == "integrating":
            return g * (s - tau1 * (1.0 - np.exp(-s / tau1)))
        if order == 1 or tau2 < 1e-12 * tau1:
            return g * (1.0 - np.exp(-s / tau1))
        if abs(tau1 - tau2) < 1e-9 * tau1:
            tau2 = tau1 * (1 - 1e-6)
        return g * (1.0 - (tau1 * np.exp(-s / tau1) - tau2 * np.exp(-s / tau2)) / (tau1 - tau2))

    def fit(order, x0):
        lb = [-np.inf] * (len(x0) - 1) + [0.0]
        res = optimize.least_squares(
            lambda x: (model(x, order) - y) / scale, x0, bounds=(lb, np.inf), xtol=1e-12
        )
        return res.x, float(np.sqrt(np.mean(res.fun**2)))

    if kind == "integrating":
        x, err = fit(1, [math.log(tau0), plant.ts])
        return {
            "kind": kind,
            "gain": g,
            "tau1": math.exp(x[0]),
            "tau2": 0.0,
            "theta": float(x[-1]),
            "fo_tau": math.exp(x[0]),
            "fo_theta": float(x[-1]),
            "rms_error": err,
            "fo_rms_error": err,
            "horizon_s": float(t[-1]),
        }
    x2, err2 = fit(2, [math.log(tau0), math.log(0.2 * tau0), plant.ts])
    x1, err1 = fit(1, [math.log(tau0), plant.ts])
    tau1, tau2 = sorted([math.exp(x2[0]), math.exp(x2[1])], reverse=True)
    return {
        "kind": kind,
        "gain": g,
        "tau1": tau1,
        "tau2": tau2,
        "theta": float(x2[-1]),
        "fo_tau": math.exp(x1[0]),
        "fo_theta": float(x1[-1]),
        "rms_error": err2,
        "fo_rms_error": err1,
        "horizon_s": float(t[-1]),
    }


def _series_to_parallel(kc: float, ti: float, td: float) -> tuple[float, float, float]:
    return kc * (1.0 + td / ti), kc / ti, kc * td


def simc_gains(fit: dict, tau_c: float, ts: float) -> tuple[float, float, float]:
    """SIMC PID (parallel gains, positive direction) for a fitted model."""
    theta = fit["theta"] + ts / 2
    if fit["kind"] == "integrating":
        kc = 1.0 / (fit["gain"] * (tau_c + theta))
        return _series_to_parallel(kc, 4.0 * (tau_c + theta), fit["tau1"])
    kc = fit["tau1"] / (fit["gain"] * (tau_c + theta))
    return _series_to_parallel(kc, min(fit["tau1"], 4.0 * (tau_c + theta)), fit["tau2"])


def imc_gains(fit: dict, lam: float, ts: float) -> tuple[float, float, float]:
    """IMC-PID (parallel gains, positive direction) for a fitted model."""
    if fit["kind"] == "integrating":
        th = fit["fo_theta"] + ts / 2 + fit["fo_tau"]
        kp = (2 * lam + th) / (fit["gain"] * (lam + th / 2) ** 2)
        ti, td = 2 * lam + th, (lam * th + th * th / 4) / (2 * lam + th)
        return kp, kp / ti, kp * td
    tau, th = fit["fo_tau"], fit["fo_theta"] + ts / 2
    kp = (2 * tau + th) / (fit["gain"] * (2 * lam + th))
    ti, td = tau + th / 2, tau * th / (2 * tau + th)
    return kp, kp / ti, kp * td


def _robust_enough(plant: LoopPlant, pid: Pid, ms_max: float, pw: np.ndarray, w) -> tuple:
    from sysdiag.pid.metrics import controller_response

    stable, _ = is_stable(plant, pid)
    ms = sensitivity_peak(controller_response(pid, w) * pw) if stable else math.inf
    return stable and ms <= ms_max, ms


def tune_rule(plant: LoopPlant, cfg: PidConfig, method: str) -> Tuning:
    """SIMC or IMC with ``tau_c`` from the config or the Ms ladder (module docstring)."""
    require_tunable(plant, method)
    sgn = direction(plant)
    fit = fit_low_order(plant)
    rule = simc_gains if method == "simc" else imc_gains
    theta = fit["theta"] + plant.ts / 2
    w = frequency_grid(plant.ts)
    pw = plant.freq_response(w)
    if cfg.simc.tau_c is not None:
        tau_c, ladder = cfg.simc.tau_c, [cfg.simc.tau_c]
    else:
        ladder = [theta * cfg.simc.ladder**k for k in range(LADDER_STEPS)]
    ms = math.inf
    for tau_c in ladder:
        kp, ki, kd = rule(fit, tau_c, plant.ts)
        pid = make_pid(cfg, plant, sgn * kp, sgn * ki, sgn * kd)
        ok, ms = _robust_enough(plant, pid, cfg.ms_max, pw, w)
        if ok:
            break
    info = {"fit": fit, "tau_c": tau_c, "theta_used": theta, "ms_met": bool(ms <= cfg.ms_max)}
    return Tuning(method, pid, info)


def ultimate_gain(plant: LoopPlant) -> tuple[float, float]:
    """``(Ku, Tu)``: the smallest proportional gain at which the loop loses stability.

    Raises
    ------
    EstimationError
        The phase never crosses -180 degrees at a gain that destabilises the loop.
    """
    from scipy import optimize

    sgn = direction(plant)
    w = frequency_grid(plant.ts)
    pw = sgn * plant.freq_response(w)
    cands = []
    s = np.sign(pw.imag)
    for i in np.flatnonzero(s[:-1] * s[1:] < 0):
        if min(pw[i].real, pw[i + 1].real) >= 0:
            continue
        x = optimize.brentq(
            lambda v: (sgn * plant.freq_response(v)).imag, w[i], w[i + 1], rtol=1e-13
        )
        re = float((sgn * plant.freq_response(x)).real)
        if re < 0:
            cands.append((-1.0 / re, x))

    def stable(k):
        return np.max(np.abs(np.linalg.eigvals(plant.A - sgn * k * plant.B @ plant.C))) < 1.0

    for ku, w180 in sorted(cands):
        if stable(ku * (1 - ULTIMATE_STEP)) and not stable(ku * (1 + ULTIMATE_STEP)):
            return ku, 2 * math.pi / w180
    raise EstimationError(
        "pid.method 'zn': no ultimate gain: no proportional gain brings the loop to the "
        "stability boundary at a -180 degree crossing",
        hint="use pid.method=simc or optimize",
    )


def tune_zn(plant: LoopPlant, cfg: PidConfig) -> Tuning:
    """Classic Ziegler-Nichols PID from the ultimate gain and period."""
    require_tunable(plant, "zn")
    sgn = direction(plant)
    ku, tu = ultimate_gain(plant)
    kp, ti, td = 0.6 * ku, tu / 2.0, tu / 8.0
    pid = make_pid(cfg, plant, sgn * kp, sgn * kp / ti, sgn * kp * td)
    return Tuning("zn", pid, {"ku": ku, "tu": tu})
