"""A sampled PID controller and its closed loop: linear forms and the simulation with limits.

The controller (parallel form, sample time ``h``) at sample ``k``::

    P[k] = kp (b r[k] - y[k])
    D[k] = Tf / (Tf + h) D[k-1] + kd / (Tf + h) (q[k] - q[k-1]),   q = c r - y,  Tf = Td / N
    u[k] = P[k] + I[k] + D[k]
    v[k] = actuator(u[k])                     (saturation, then slew-rate limit)
    I[k+1] = I[k] + ki h (r[k] - y[k]) + h / Tt (v[k] - u[k])      (back-calculation)

with ``Td = kd / kp``: a backward-difference derivative with a first-order filter and a
forward-Euler integral (Astrom and Hagglund, *Advanced PID control*, ch. 13). ``clamping``
anti-windup skips the integral update while the actuator is limited and the error drives it
further; ``none`` never corrects it. The plant ``x+ = A x + B (v + d)``, ``y = C x`` starts
at rest. Without active limits the loop is linear and equals :func:`closed_loop`, whose
transfer functions are

    C_y(z) = kp + ki h / (z - 1) + b_d (z - 1) / (z - a_d)        (from -y)
    C_r(z) = kp b + ki h / (z - 1) + c b_d (z - 1) / (z - a_d)    (from r)

with ``a_d = Tf / (Tf + h)``, ``b_d = kd / (Tf + h)``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from sysdiag.pid.plant import LoopPlant


@dataclass(frozen=True)
class Pid:
    """PID gains and settings (see the module docstring).

    Parameters
    ----------
    kp, ki, kd : float
        Parallel-form gains (negative for a reverse-acting loop).
    ts : float
        Sample time (s).
    n_filter : float
        Derivative filter ratio N (``Tf = Td / N``).
    b, c : float
        Setpoint weights of the proportional and derivative terms.
    u_min, u_max : float, optional
        Output limits.
    rate_limit : float, optional
        Actuator slew limit (units/s).
    anti_windup : str
        ``back_calculation``, ``clamping`` or ``none``.
    tracking_time : float, optional
        ``Tt`` of back-calculation; default ``sqrt(Ti Td)`` (``Ti`` without derivative).
    """

    kp: float
    ki: float
    kd: float
    ts: float
    n_filter: float = 10.0
    b: float = 1.0
    c: float = 0.0
    u_min: float | None = None
    u_max: float | None = None
    rate_limit: float | None = None
    anti_windup: str = "back_calculation"
    tracking_time: float | None = None

    @property
    def tf_filter(self) -> float:
        """Derivative filter time constant ``Tf = kd / (kp N)`` (``ts`` when ``kp = 0``)."""
        if self.kd == 0.0:
            return 0.0
        if self.kp == 0.0:
            return self.ts
        return abs(self.kd / (self.kp * self.n_filter))

    @property
    def ti(self) -> float:
        """Integral time ``kp / ki`` (inf without integral action)."""
        return math.inf if self.ki == 0.0 else self.kp / self.ki

    @property
    def td(self) -> float:
        """Derivative time ``kd / kp`` (0 when ``kp = 0``)."""
        return 0.0 if self.kp == 0.0 else self.kd / self.kp

    @property
    def tt(self) -> float:
        """Back-calculation tracking time."""
        if self.tracking_time is not None:
            return self.tracking_time
        ti = abs(self.ti)
        if not math.isfinite(ti):
            return math.inf
        td = abs(self.td)
        return math.sqrt(ti * td) if td > 0 else ti

    def derivative_coeffs(self) -> tuple[float, float]:
        """``(a_d, b_d)`` of the filtered derivative."""
        tf = self.tf_filter
        return tf / (tf + self.ts), self.kd / (tf + self.ts)

    def to_dict(self) -> dict:
        """Gains and settings, with ``Ti``, ``Td``, ``Tf`` and ``Tt``."""
        d = asdict(self)
        d.update(ti=self.ti, td=self.td, tf=self.tf_filter, tt=self.tt)
        return d

    def tf_y(self):
        """``C_y(z)`` as a ``control.TransferFunction``."""
        return _controller_tf(self, self.kp, 1.0)

    def tf_r(self):
        """``C_r(z)`` as a ``control.TransferFunction``."""
        return _controller_tf(self, self.kp * self.b, self.c)

    def tf_ff(self):
        """``C_r(z) - C_y(z) = kp (b - 1) + (c - 1) b_d (z - 1) / (z - a_d)``: the setpoint
        feedforward without the integrator, so that ``T = C_y P / (1 + C_y P) + F P / (1 +
        C_y P)`` needs no cancellation of the controller's pole at ``z = 1``."""
        import control

        a_d, b_d = self.derivative_coeffs()
        out = control.tf([self.kp * (self.b - 1.0)], [1.0], self.ts)
        if self.kd != 0.0 and self.c != 1.0:
            out = out + control.tf(
                [(self.c - 1.0) * b_d, -(self.c - 1.0) * b_d], [1.0, -a_d], self.ts
            )
        return out


def _controller_tf(pid: Pid, kp: float, c: float):
    import control

    h = pid.ts
    a_d, b_d = pid.derivative_coeffs()
    z = control.tf([1.0, 0.0], [1.0], h)
    out = control.tf([kp], [1.0], h)
    if pid.ki != 0.0:
        out = out + control.tf([pid.ki * h], [1.0, -1.0], h)
    if pid.kd != 0.0 and c != 0.0:
        out = out + c * b_d * (z - 1) / (z - a_d)
    return out


def closed_loop(plant: LoopPlant, pid: Pid) -> dict[str, np.ndarray]:
    """Linear closed-loop state space with inputs ``[r, d]`` and outputs ``[y, u]``.

    The state is ``[x, I, D[k-1], q[k-1]]`` (module docstring), from rest.

    Returns
    -------
    dict
        ``A``, ``B`` (columns r, d), ``C`` (rows y, u), ``D``.
    """
    a, b, c = plant.A, plant.B, plant.C
    n = plant.n_states
    a_d, b_d = pid.derivative_coeffs()
    h, kp, ki = pid.ts, pid.kp, pid.ki
    # u = -(kp + b_d) C x + I + a_d Dp - b_d qp + (kp b + b_d c) r
    ku_x = -(kp + b_d) * c
    ku = np.concatenate([ku_x.ravel(), [1.0, a_d, -b_d]])
    ku_r = kp * pid.b + b_d * pid.c
    acl = np.zeros((n + 3, n + 3))
    acl[:n] = b @ ku[None, :]
    acl[:n, :n] += a
    acl[n, :n] = -ki * h * c
    acl[n, n] = 1.0
    acl[n + 1, :n] = -b_d * c
    acl[n + 1, n + 1], acl[n + 1, n + 2] = a_d, -b_d
    acl[n + 2, :n] = -c
    bcl = np.zeros((n + 3, 2))
    bcl[:n, 0] = b[:, 0] * ku_r
    bcl[:n, 1] = b[:, 0]
    bcl[n, 0] = ki * h
    bcl[n + 1, 0] = b_d * pid.c
    bcl[n + 2, 0] = pid.c
    ccl = np.zeros((2, n + 3))
    ccl[0, :n] = c
    ccl[1] = ku
    dcl = np.array([[0.0, 0.0], [ku_r, 0.0]])
    return {"A": acl, "B": bcl, "C": ccl, "D": dcl}


def is_stable(plant: LoopPlant, pid: Pid) -> tuple[bool, float]:
    """Whether the linear closed loop is stable, and its largest pole modulus."""
    rho = float(np.max(np.abs(np.linalg.eigvals(closed_loop(plant, pid)["A"]))))
    return rho < 1.0, rho


@dataclass
class LoopRun:
    """A simulated closed-loop run: time, setpoint, disturbance, output, controller output
    ``u``, applied actuator ``v`` and a flag per sample where the actuator limited ``u``."""

    t: np.ndarray
    r: np.ndarray
    d: np.ndarray
    y: np.ndarray
    u: np.ndarray
    v: np.ndarray
    limited: np.ndarray


def _actuator(u: float, v_prev: float, pid: Pid) -> float:
    v = u
    if pid.u_max is not None and v > pid.u_max:
        v = pid.u_max
    if pid.u_min is not None and v < pid.u_min:
        v = pid.u_min
    if pid.rate_limit is not None:
        step = pid.rate_limit * pid.ts
        v = min(max(v, v_prev - step), v_prev + step)
    return v


def simulate_loop(
    plant: LoopPlant, pid: Pid, r: np.ndarray, d: np.ndarray | None = None
) -> LoopRun:
    """Simulate the loop with its actuator limits and anti-windup (module docstring).

    Parameters
    ----------
    plant : LoopPlant
        The plant (starts at rest).
    pid : Pid
        The controller.
    r : ndarray, shape (N,)
        Setpoint samples.
    d : ndarray, shape (N,), optional
        Load disturbance added to the actuator output at the plant input.

    Returns
    -------
    LoopRun
    """
    r = np.asarray(r, dtype=float)
    n = r.size
    d = np.zeros(n) if d is None else np.asarray(d, dtype=float)
    a, b, c = plant.A, plant.B[:, 0], plant.C[0]
    a_d, b_d = pid.derivative_coeffs()
    h, kp, ki = pid.ts, pid.kp, pid.ki
    tt = pid.tt
    track = 0.0 if pid.anti_windup != "back_calculation" or not math.isfinite(tt) else h / tt
    x = np.zeros(plant.n_states)
    integ = d_prev = q_prev = v_prev = 0.0
    out = {k: np.zeros(n) for k in ("y", "u", "v")}
    limited = np.zeros(n, dtype=bool)
    for k in range(n):
        y = float(c @ x)
        q = pid.c * r[k] - y
        dterm = a_d * d_prev + b_d * (q - q_prev)
        e = r[k] - y
        u = kp * (pid.b * r[k] - y) + integ + dterm
        v = _actuator(u, v_prev, pid)
        lim = v != u
        if pid.anti_windup == "clamping" and lim and (u - v) * e * ki > 0:
            pass  # conditional integration: hold while the error drives the limit further
        else:
            integ += ki * h * e + track * (v - u)
        x = a @ x + b * (v + d[k])
        d_prev, q_prev, v_prev = dterm, q, v
        out["y"][k], out["u"][k], out["v"][k] = y, u, v
        limited[k] = lim
    t = np.arange(n) * h
    return LoopRun(t, r, d, out["y"], out["u"], out["v"], limited)


def linear_steps(plant: LoopPlant, pid: Pid, n: int) -> dict[str, np.ndarray]:
    """Linear unit-step responses of the closed loop, ``n`` samples from rest.

    Evaluated in closed form from the eigendecomposition ``A = V diag(lambda) V^-1`` of the
    closed loop: the response of mode i to a unit step is ``beta_i (1 - lambda_i^k) / (1 -
    lambda_i)``; the state recursion is used when the eigenvectors are ill-conditioned or a
    pole sits at ``z = 1``. For the optimiser: the verification runs use :func:`simulate_loop`.

    Returns
    -------
    dict
        ``y_r``, ``u_r`` (unit setpoint step) and ``y_d``, ``u_d`` (unit load step).
    """
    cl = closed_loop(plant, pid)
    lam, vec = np.linalg.eig(cl["A"])
    if np.linalg.cond(vec) < EIG_COND_MAX and np.all(np.abs(1.0 - lam) > UNIT_POLE_TOL):
        beta = np.linalg.solve(vec, cl["B"].astype(complex))  # (m, 2)
        gam = cl["C"] @ vec  # (2, m)
        powers = np.ones((lam.size, n), dtype=complex)
        if n > 1:
            powers[:, 1:] = np.cumprod(np.broadcast_to(lam[:, None], (lam.size, n - 1)), axis=1)
        modes = (1.0 - powers) / (1.0 - lam[:, None])  # (m, n)
        resp = {}
        for col, name in ((0, "r"), (1, "d")):
            out = (gam * beta[:, col][None, :]) @ modes
            out = out.real + cl["D"][:, col][:, None]
            resp[f"y_{name}"], resp[f"u_{name}"] = out[0], out[1]
        return resp
    x = np.zeros((cl["A"].shape[0], 2))
    ys = np.zeros((2, 2, n))
    for i in range(n):
        ys[:, :, i] = cl["C"] @ x + cl["D"]
        x = cl["A"] @ x + cl["B"]
    return {"y_r": ys[0, 0], "u_r": ys[1, 0], "y_d": ys[0, 1], "u_d": ys[1, 1]}


#: Largest eigenvector condition number for the closed-form path of :func:`linear_steps`.
EIG_COND_MAX = 1e8
#: Closed-loop poles this close to ``z = 1`` take the state recursion instead.
UNIT_POLE_TOL = 1e-12
