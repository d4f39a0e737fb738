"""The plant of a PID loop: a discrete SISO state space at the controller's sample time.

It comes from an identified model (:class:`sysdiag.model.types.Model`, at the model's ``ts``)
or from
the ``pid.plant`` description: any plant of :mod:`sysdiag.plants.simulate`, or the ``gimbal`` of
:class:`sysdiag.pid.config.GimbalPlant`, realised in continuous time with the states

    [servo torque tau_m, gimbal angle theta, gimbal rate omega, nozzle angle phi, nozzle rate]

    tau_m' = (servo_gain u - tau_m) / servo_tau
    theta' = omega,          inertia omega' = tau_m - friction omega
    m phi'' = k (theta - phi) + c (theta' - phi')      (the nozzle's flexible mode)
    y = phi   (theta without ``flex``)

and sampled by an exact zero-order hold. The servo's slew ``rate_limit`` acts on the torque
command ahead of the lag (it is applied by the loop simulation, :mod:`sysdiag.pid.loop`).

A plant is ``stable`` (every pole inside the unit circle), ``integrating`` (one pole at
``z = 1``, the others inside) or ``unstable``; the tuning rules need one of the first two.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from sysdiag.errors import ConfigError, InputDataError
from sysdiag.pid.config import GimbalPlant, PidConfig

#: ``|z - 1| <= INTEGRATOR_TOL``: a pole counts as an integrator.
INTEGRATOR_TOL = 1e-6
#: ``|z| < 1 - STABLE_TOL`` is stable (poles closer to the circle are marginal).
STABLE_TOL = 1e-9
#: Largest eigenvector condition number for the modal frequency response.
MODAL_COND_MAX = 1e8


@dataclass
class LoopPlant:
    """A discrete SISO plant ``x+ = A x + B u``, ``y = C x`` (strictly proper).

    Attributes
    ----------
    A, B, C : ndarray
        ``(n, n)``, ``(n, 1)``, ``(1, n)``.
    ts : float
        Sample time (s).
    rate_limit : float, optional
        Actuator slew rate (units/s) from the plant description.
    input_name, output_name, input_unit, output_unit : str
        Channel names for tables and plots.
    source : str
        ``"model"`` or ``"config"``.
    info : dict
        Plant parameters for the report.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    ts: float
    rate_limit: float | None = None
    input_name: str = "u"
    output_name: str = "y"
    input_unit: str = ""
    output_unit: str = ""
    source: str = "config"
    info: dict = field(default_factory=dict)

    @property
    def n_states(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    def poles(self) -> np.ndarray:
        """Eigenvalues of ``A``."""
        return np.linalg.eigvals(self.A)

    def kind(self) -> str:
        """``"stable"``, ``"integrating"`` or ``"unstable"`` (see the module docstring)."""
        p = self.poles()
        at_one = np.abs(p - 1.0) <= INTEGRATOR_TOL
        rest = p[~at_one]
        if np.any(np.abs(rest) >= 1.0 - STABLE_TOL):
            return "unstable"
        if at_one.sum() == 0:
            return "stable"
        return "integrating" if at_one.sum() == 1 else "unstable"

    def unstable_poles(self) -> np.ndarray:
        """Poles on or outside the unit circle other than one integrator."""
        p = self.poles()
        out = p[np.abs(p) >= 1.0 - STABLE_TOL]
        at_one = np.flatnonzero(np.abs(out - 1.0) <= INTEGRATOR_TOL)
        if at_one.size == 1:
            out = np.delete(out, at_one)
        return out

    def freq_response(self, w: np.ndarray) -> np.ndarray:
        """``P(exp(j w ts))`` at angular frequencies ``w`` (rad/s).

        Evaluated in modal form ``sum_i g_i / (z - lambda_i)`` when the eigenvectors of ``A``
        are well conditioned, else by one linear solve per frequency.
        """
        w = np.asarray(w, dtype=float)
        z = np.exp(1j * w * self.ts)
        lam, vec = np.linalg.eig(self.A)
        if np.linalg.cond(vec) < MODAL_COND_MAX:
            g = (self.C @ vec)[0] * np.linalg.solve(vec, self.B.astype(complex))[:, 0]
            return np.sum(g[:, None] / (z.ravel()[None, :] - lam[:, None]), axis=0).reshape(z.shape)
        eye = np.eye(self.n_states)
        flat = [(self.C @ np.linalg.solve(zi * eye - self.A, self.B))[0, 0] for zi in z.ravel()]
        return np.asarray(flat, dtype=complex).reshape(z.shape)

    def dc_gain(self) -> float:
        """Static gain (stable plants); the velocity gain ``lim (z - 1) P(z) / ts`` of an
        integrating plant."""
        if self.kind() == "integrating":
            w, v = np.linalg.eig(self.A)
            i = int(np.argmin(np.abs(w - 1.0)))
            left = np.linalg.inv(v)[i]
            return float(np.real((self.C @ v[:, i]) * (left @ self.B)).item() / self.ts)
        n = self.n_states
        return float((self.C @ np.linalg.solve(np.eye(n) - self.A, self.B))[0, 0])

    def to_control(self):
        """The plant as a discrete ``control.StateSpace``."""
        import control

        return control.ss(self.A, self.B, self.C, np.zeros((1, 1)), self.ts)


def gimbal_matrices(p: GimbalPlant) -> tuple[np.ndarray, ...]:
    """Continuous ``(A, B, C, D)`` of the gimbal (module docstring), D = 0."""
    n = 5 if p.flex is not None else 3
    a = np.zeros((n, n))
    a[0, 0] = -1.0 / p.servo_tau
    a[1, 2] = 1.0
    a[2, 0] = 1.0 / p.inertia
    a[2, 2] = -p.friction / p.inertia
    b = np.zeros((n, 1))
    b[0, 0] = p.servo_gain / p.servo_tau
    c = np.zeros((1, n))
    if p.flex is None:
        c[0, 1] = 1.0
    else:
        m, k, d = p.flex.m, p.flex.k, p.flex.c
        a[3, 4] = 1.0
        a[4, 1], a[4, 2], a[4, 3], a[4, 4] = k / m, d / m, -k / m, -d / m
        c[0, 3] = 1.0
    return a, b, c, np.zeros((1, 1))


def _gimbal_info(p: GimbalPlant) -> dict:
    info = {"type": "gimbal", "mechanical_pole_rad_s": p.friction / p.inertia}
    if p.flex is not None:
        wn = float(np.sqrt(p.flex.k / p.flex.m))
        info["flex_freq_hz"] = wn / (2 * np.pi)
        info["flex_damping_ratio"] = p.flex.c / (2.0 * np.sqrt(p.flex.k * p.flex.m))
    return info


def plant_from_config(cfg: PidConfig) -> LoopPlant:
    """Discretise ``pid.plant`` at ``pid.ts`` (a discrete plant brings its own ``ts``).

    Raises
    ------
    ConfigError
        No plant, no sample time for a continuous plant, or a plant that is not SISO.
    """
    from scipy import signal

    from sysdiag.plants.simulate import discretize

    p = cfg.plant
    if p is None:
        raise ConfigError(
            "pid.plant: no plant described and no model given",
            hint="pass a model file or describe the plant under pid.plant",
        )
    ts = cfg.ts if cfg.ts is not None else getattr(p, "ts", None)
    if ts is None:
        raise ConfigError("pid.ts: a continuous plant needs the controller's sample time")
    if isinstance(p, GimbalPlant):
        ad, bd, cd, dd, _ = signal.cont2discrete(gimbal_matrices(p), ts, method="zoh")
        info, rate, units = _gimbal_info(p), p.rate_limit, ("torque", "N m", "nozzle", "rad")
    else:
        sys = discretize(p, ts)
        ad, bd, cd, dd = sys.A, sys.B, sys.C, sys.D
        info, rate, units = {"type": p.type}, None, ("u", "", "y", "")
    if bd.shape[1] != 1 or cd.shape[0] != 1:
        raise ConfigError(
            f"pid.plant: a PID loop needs a SISO plant, got {cd.shape[0]}x{bd.shape[1]}"
        )
    plant = _strictly_proper(ad, bd, cd, dd, ts, "pid.plant")
    plant.rate_limit = cfg.rate_limit if cfg.rate_limit is not None else rate
    plant.input_name, plant.input_unit, plant.output_name, plant.output_unit = units
    plant.info = info
    return plant


def plant_from_model(model, cfg: PidConfig, source: str = "model") -> LoopPlant:
    """The first input -> first output channel of an identified model as a loop plant.

    Raises
    ------
    InputDataError
        A model that is not SISO or has direct feedthrough (the loop would be algebraic).
    """
    if model.n_inputs != 1 or model.n_outputs != 1:
        raise InputDataError(
            f"{source}: a PID loop needs a SISO model, got {model.n_outputs}x{model.n_inputs}"
        )
    from scipy import signal

    num, den = model.transfer(0, 0)
    num = np.trim_zeros(np.asarray(num, dtype=float), "f")  # the delay's leading zeros
    a, b, c, d = signal.tf2ss(num if num.size else np.zeros(1), den)
    plant = _strictly_proper(a, b, c, d, model.ts, source)
    plant.rate_limit = cfg.rate_limit
    plant.source = "model"
    inp, out = model.inputs[0], model.outputs[0]
    plant.input_name, plant.input_unit = inp.name, inp.unit
    plant.output_name, plant.output_unit = out.name, out.unit
    plant.info = {"type": "model", "structure": model.structure}
    return plant


def _strictly_proper(a, b, c, d, ts, where: str) -> LoopPlant:
    a, b, c = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (a, b, c))
    d = np.atleast_2d(np.asarray(d, dtype=float))
    if a.size == 0:
        raise InputDataError(f"{where}: the plant has no dynamics (a static gain)")
    if np.any(d != 0.0):
        raise InputDataError(
            f"{where}: the plant has direct feedthrough (D = {d.ravel()[0]:.6g})",
            hint="a sampled loop needs at least one sample of delay (nk >= 1)",
        )
    return LoopPlant(a, b.reshape(-1, 1), c.reshape(1, -1), float(ts))


def require_tunable(plant: LoopPlant, method: str) -> str:
    """The plant's kind, or an error when a tuning rule cannot use it.

    Raises
    ------
    InputDataError
        The plant is unstable (or has more than one integrator).
    """
    kind = plant.kind()
    if kind == "unstable":
        bad = ", ".join(f"{z.real:.4g}{z.imag:+.4g}j" for z in plant.unstable_poles()[:4])
        raise InputDataError(
            f"pid.method '{method}': the plant is unstable (poles on or outside the unit "
            f"circle: {bad}); {method.upper()} needs a stable or integrating plant",
            hint="use pid.method=optimize, or stabilise the plant first",
        )
    return kind
