"""Continuous-time models: an s-domain transfer function or a grey-box state space.

A :class:`ContinuousModel` is the part of a :class:`~sysdiag.model.types.Model` that an engineer
writes on paper. It holds its own parameter vector (with covariance) and rebuilds from it

``kind="tf"``
    one input, one output: ``G(s) = (b_0 s^m + ... + b_m) / (s^n + a_1 s^(n-1) + ... + a_n)``,
    times ``exp(-s tau)`` with the input delay ``tau`` (seconds). Parameters ``a_1..a_n,
    b_0..b_m`` and, when the delay is estimated, ``tau``.
``kind="greybox"``
    the continuous matrices ``A, B, C, D`` (or a transfer function) written as expressions of
    named physical parameters (see :mod:`sysdiag.identify.greybox.model`); the parameter
    vector holds the free (not fixed) ones.

The :class:`Model` around it carries the exact discretisation for the input's inter-sample
behaviour (``hold``: ``"zoh"``, the input held constant between samples, or ``"foh"``,
interpolated linearly), so simulation, prediction and every command that works on discrete
models use it unchanged; the discrete parameters' covariance is the continuous one mapped
through the Jacobian of the discretisation (delta method). The frequency response is evaluated
from the continuous model itself at ``s = j w`` (:func:`continuous_response`).

ZOH with a delay ``tau = d ts + eps`` (``0 <= eps < ts``): over a sample interval the delayed
input is ``u[k-1]`` for ``eps`` seconds and ``u[k]`` after, so (Astrom & Wittenmark, sec. 2.3)
``x[k+1] = Phi x[k] + Gamma_0 u[k] + Gamma_1 u[k-1]`` with ``Gamma_0 = int_0^(ts-eps) e^(As) ds B``
and ``Gamma_1 = e^(A (ts-eps)) int_0^eps e^(As) ds B``, and the whole delayed by ``d`` samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import linalg, signal

from sysdiag.errors import InputDataError

HOLDS = ("zoh", "foh")
KINDS = ("tf", "greybox")
#: Relative step of the central differences of the discretisation's Jacobian.
JACOBIAN_STEP = 1e-6


@dataclass
class ContinuousModel:
    """A continuous-time model with its parameters (see the module docstring).

    Parameters
    ----------
    kind : {"tf", "greybox"}
    hold : {"zoh", "foh"}
        Inter-sample behaviour of the input of the discretisation.
    names : list of str
        Names of the parameter vector's entries.
    values : ndarray
        The parameter vector.
    covariance : ndarray, optional
        Its covariance.
    units : list of str, optional
        Unit of each parameter ("" when not known).
    n_poles, n_zeros : int
        Transfer function: degrees of the denominator and numerator.
    delay : float
        Transfer function: input delay in seconds (its value when not estimated).
    spec : dict, optional
        Grey box: the ``identify.model`` block (parameters and expressions) as plain data; the
        fixed parameters' values come from it.
    """

    kind: str
    hold: str
    names: list[str]
    values: np.ndarray
    covariance: np.ndarray | None = None
    units: list[str] = field(default_factory=list)
    n_poles: int = 0
    n_zeros: int = 0
    delay: float = 0.0
    spec: dict | None = None

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"continuous model kind must be one of {KINDS}, not {self.kind!r}")
        if self.hold not in HOLDS:
            raise ValueError(f"hold must be one of {HOLDS}, not {self.hold!r}")
        self.values = np.asarray(self.values, dtype=float).ravel()
        if self.covariance is not None:
            self.covariance = np.asarray(self.covariance, dtype=float)
            n = self.values.size
            if self.covariance.shape != (n, n):
                raise ValueError(f"continuous covariance must be {n} x {n}")
        if len(self.names) != self.values.size:
            raise ValueError("continuous parameter names and values differ in length")
        self.units = list(self.units) or [""] * self.values.size
        if self.kind == "tf" and self.values.size not in (
            self.n_poles + self.n_zeros + 1,
            self.n_poles + self.n_zeros + 2,
        ):
            raise ValueError("transfer-function parameters do not match n_poles and n_zeros")

    # --- the parameterisation ------------------------------------------------------------

    @property
    def delay_estimated(self) -> bool:
        """Whether the transfer function's delay is a parameter (its last one)."""
        return self.kind == "tf" and self.values.size == self.n_poles + self.n_zeros + 2

    def standard_errors(self) -> np.ndarray | None:
        """Square roots of the covariance diagonal, or None."""
        if self.covariance is None:
            return None
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None))

    def tf(self, theta=None) -> tuple[np.ndarray, np.ndarray, float]:
        """``(num, den, delay)`` in descending powers of ``s`` (transfer functions; a grey box
        written as a transfer function too)."""
        theta = self.values if theta is None else np.asarray(theta, dtype=float)
        if self.kind == "greybox":
            return _greybox(self.spec).tf(theta)
        n, m = self.n_poles, self.n_zeros
        den = np.concatenate([[1.0], theta[:n]])
        num = np.asarray(theta[n : n + m + 1], dtype=float)
        delay = float(theta[n + m + 1]) if self.delay_estimated else float(self.delay)
        return num, den, delay

    @property
    def is_state_space(self) -> bool:
        """A grey box written as state-space matrices (otherwise a transfer function)."""
        return self.kind == "greybox" and _greybox(self.spec).is_state_space

    def matrices(self, theta=None) -> tuple[np.ndarray, ...]:
        """Continuous ``(A, B, C, D)`` (a transfer function: its controllable realisation)."""
        theta = self.values if theta is None else np.asarray(theta, dtype=float)
        if self.is_state_space:
            return _greybox(self.spec).matrices(theta)
        num, den, _ = self.tf(theta)
        return tuple(np.atleast_2d(x) for x in signal.tf2ss(num, den))

    # --- discretisation -----------------------------------------------------------------

    def discretize(self, ts: float, theta=None):
        """The exact discretisation: a list with one OE ``PolyBlock`` (transfer functions) or a
        ``StateSpaceBlock`` (state-space grey box, Kalman gain zero: output error)."""
        from sysdiag.model.types import PolyBlock, StateSpaceBlock

        theta = self.values if theta is None else np.asarray(theta, dtype=float)
        if self.is_state_space:
            a, b, c, d = self.matrices(theta)
            ad, bd, cd, dd = discretize_ss(a, b, c, d, ts, self.hold)
            return StateSpaceBlock(ad, bd, cd, dd, np.zeros((ad.shape[0], cd.shape[0])))
        num, den, delay = self.tf(theta)
        bq, fq, nk = discretize_tf(num, den, ts, self.hold, delay, self.has_delay)
        return [PolyBlock([1.0], [bq], [1.0], [1.0], [fq], [nk])]

    @property
    def has_delay(self) -> bool:
        """Whether the discretisation needs the extra coefficient of a fractional delay."""
        return self.kind == "tf" and (self.delay_estimated or self.delay > 0)

    def discrete_covariance(self, ts: float) -> np.ndarray | None:
        """Covariance of the discretised model's parameter vector (delta method)."""
        if self.covariance is None:
            return None
        jac = self.discrete_jacobian(ts)
        return jac @ self.covariance @ jac.T

    def discrete_jacobian(self, ts: float) -> np.ndarray:
        """Central-difference Jacobian of the discrete parameter vector (that of
        :meth:`Model.parameter_vector`, or the state space's ``vec(A, B, C, D, K)``) with
        respect to the continuous parameters, the sample delay held."""
        base = self._discrete_vector(ts, self.values)
        jac = np.zeros((base.size, self.values.size))
        for k in range(self.values.size):
            h = JACOBIAN_STEP * max(abs(self.values[k]), 1e-8)
            up, down = self.values.copy(), self.values.copy()
            up[k] += h
            down[k] -= h
            jac[:, k] = (self._discrete_vector(ts, up) - self._discrete_vector(ts, down)) / (2 * h)
        return jac

    def _discrete_vector(self, ts: float, theta) -> np.ndarray:
        block = self.discretize(ts, theta)
        if isinstance(block, list):
            return block[0].parameter_vector()
        from sysdiag.model.ss_parameters import ss_parameter_vector

        return ss_parameter_vector(block)

    # --- frequency response ---------------------------------------------------------------

    def response(self, freq_hz, theta=None) -> np.ndarray:
        """``G(j w)`` of the continuous model, shape ``(n, ny, nu)``."""
        theta = self.values if theta is None else np.asarray(theta, dtype=float)
        s = 2j * np.pi * np.asarray(freq_hz, dtype=float)
        if self.is_state_space:
            a, b, c, d = self.matrices(theta)
            from sysdiag.model.statespace import state_space_response

            return state_space_response(a, b, c, d, s)
        num, den, delay = self.tf(theta)
        g = np.polyval(num, s) / np.polyval(den, s) * np.exp(-s * delay)
        return g[:, None, None]

    def response_jacobian(self, freq_hz) -> np.ndarray:
        """``dG/dtheta`` at every frequency, shape ``(n, ny, nu, p)`` (central differences)."""
        base = self.response(freq_hz)
        jac = np.zeros((*base.shape, self.values.size), dtype=complex)
        for k in range(self.values.size):
            h = JACOBIAN_STEP * max(abs(self.values[k]), 1e-8)
            up, down = self.values.copy(), self.values.copy()
            up[k] += h
            down[k] -= h
            jac[..., k] = (self.response(freq_hz, up) - self.response(freq_hz, down)) / (2 * h)
        return jac

    # --- artifact form ----------------------------------------------------------------------

    def to_dict(self) -> dict:
        """Plain form for the model artifact (``num``/``den`` in ``s`` for a transfer
        function, ``A, B, C, D`` for a state space, and the parameters with covariance)."""
        d: dict[str, Any] = {
            "kind": self.kind,
            "hold": self.hold,
            "parameters": {
                "names": list(self.names),
                "values": self.values,
                "std": self.standard_errors(),
                "units": list(self.units),
            },
            "covariance": self.covariance,
        }
        if self.is_state_space:
            a, b, c, dd = self.matrices()
            d["state_space"] = {"A": a, "B": b, "C": c, "D": dd}
        else:
            num, den, delay = self.tf()
            d.update(num=num, den=den, delay=delay)
        if self.kind == "tf":
            d.update(
                n_poles=self.n_poles, n_zeros=self.n_zeros, delay_estimated=self.delay_estimated
            )
        if self.spec is not None:
            d["spec"] = self.spec
        return d

    @classmethod
    def from_dict(cls, d: dict) -> ContinuousModel:
        """Inverse of :meth:`to_dict`."""
        p = d["parameters"]
        cov = d.get("covariance")
        return cls(
            kind=d["kind"],
            hold=d["hold"],
            names=list(p["names"]),
            values=np.asarray(p["values"], dtype=float),
            covariance=None if cov is None else np.asarray(cov, dtype=float),
            units=list(p.get("units") or []),
            n_poles=int(d.get("n_poles", 0)),
            n_zeros=int(d.get("n_zeros", 0)),
            delay=float(d.get("delay", 0.0)) if not d.get("delay_estimated") else 0.0,
            spec=d.get("spec"),
        )


def _greybox(spec: dict):
    from sysdiag.model.greybox import GreyboxModel

    return GreyboxModel.from_spec(spec)


# --- discretisation of matrices and transfer functions ------------------------------------------


def hold_integrals(a: np.ndarray, b: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """``(e^(A t), int_0^t e^(A s) ds B)`` from one matrix exponential."""
    n, m = a.shape[0], b.shape[1]
    big = np.zeros((n + m, n + m))
    big[:n, :n] = a * t
    big[:n, n:] = b * t
    e = linalg.expm(big)
    return e[:n, :n], e[:n, n:]


def discretize_ss(a, b, c, d, ts: float, hold: str = "zoh") -> tuple[np.ndarray, ...]:
    """Exact ZOH or FOH discretisation ``(Ad, Bd, Cd, Dd)`` of a continuous state space."""
    a, b, c, d = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (a, b, c, d))
    if hold == "zoh":
        phi, gamma = hold_integrals(a, b, ts)
        return phi, gamma, c, d
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, d), ts, method="foh")
    return ad, bd, cd, dd


def discretize_tf(
    num, den, ts: float, hold: str = "zoh", delay: float = 0.0, fractional: bool = False
) -> tuple[np.ndarray, np.ndarray, int]:
    """The exact discretisation of ``num(s) / den(s) exp(-s delay)`` in sysdiag's OE form.

    Parameters
    ----------
    num, den : array_like
        Descending powers of ``s``; ``den`` monic, ``len(num) <= len(den)``.
    ts : float
        Sample time.
    hold : {"zoh", "foh"}
    delay : float
        Input delay in seconds (FOH: a whole number of samples).
    fractional : bool
        Keep the extra coefficient a fractional delay needs (so the orders do not change with
        the delay's value).

    Returns
    -------
    (B, F, nk)
        ``B`` in ``q^-1`` from lag ``nk``, ``F`` monic in ``q^-1``, the delay ``nk``.
    """
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    n = den.size - 1
    if delay < 0 or not math.isfinite(delay):
        raise InputDataError(f"the input delay must be a finite number >= 0, not {delay}")
    d_samples = int(math.floor(delay / ts + 1e-9))
    eps = delay - d_samples * ts
    if eps < 1e-9 * ts:
        eps = 0.0
    strictly_proper = num.size < den.size
    if n == 0:
        bq = np.array([num[-1] / den[0]])
        return bq, np.ones(1), d_samples
    a, b, c, dd = (np.atleast_2d(x) for x in signal.tf2ss(num, den))
    if hold == "foh":
        if eps > 0:
            raise InputDataError("a first-order hold needs a delay of whole samples")
        ad, bd, cd, ddd = discretize_ss(a, b, c, dd, ts, "foh")
        nq, fq = signal.ss2tf(ad, bd, cd, ddd)
        full = np.concatenate([np.ravel(nq), [0.0]])
    else:
        phi, gamma_full = hold_integrals(a, b, ts)
        if eps == 0.0:
            nq, fq = signal.ss2tf(phi, gamma_full, c, dd)
            full = np.concatenate([np.ravel(nq), [0.0]])
        else:
            phi_rest, gamma0 = hold_integrals(a, b, ts - eps)
            _, gamma_eps = hold_integrals(a, b, eps)
            gamma1 = phi_rest @ gamma_eps
            n0, fq = signal.ss2tf(phi, gamma0, c, np.zeros_like(dd))
            n1, _ = signal.ss2tf(phi, gamma1, c, dd)
            full = np.concatenate([np.ravel(n0), [0.0]]) + np.concatenate([[0.0], np.ravel(n1)])
    fq = np.ravel(fq) / np.ravel(fq)[0]
    first = 1 if (strictly_proper and hold == "zoh") else 0
    last = n + 2 if (fractional and hold == "zoh") else n + 1
    return full[first:last].copy(), fq, d_samples + first


# --- the model-level hooks -----------------------------------------------------------------------


def continuous_response_with_band(model, freq_hz, band: str | None, z: float):
    """The continuous response of ``model.continuous`` at ``freq_hz`` and, for ``band="delta"``,
    the standard deviations of ``|G|`` and of its phase (radians) from the continuous
    covariance.

    Returns
    -------
    (ndarray, ndarray or None, ndarray or None)
        Response ``(n, ny, nu)``, ``std_mag``, ``std_phase``.
    """
    cm: ContinuousModel = model.continuous
    g = cm.response(freq_hz)
    if band != "delta" or cm.covariance is None:
        return g, None, None
    jac = cm.response_jacobian(freq_hz)
    jr, ji = jac.real, jac.imag
    p = cm.covariance
    var_rr = np.einsum("...k,kl,...l->...", jr, p, jr)
    var_ii = np.einsum("...k,kl,...l->...", ji, p, ji)
    cov_ri = np.einsum("...k,kl,...l->...", jr, p, ji)
    mag = np.abs(g)
    with np.errstate(divide="ignore", invalid="ignore"):
        gr, gi = g.real / mag, g.imag / mag
        var_mag = gr**2 * var_rr + gi**2 * var_ii + 2 * gr * gi * cov_ri
        pr, pi = -g.imag / mag**2, g.real / mag**2
        var_ph = pr**2 * var_rr + pi**2 * var_ii + 2 * pr * pi * cov_ri
    return g, np.sqrt(np.clip(var_mag, 0, None)), np.sqrt(np.clip(var_ph, 0, None))


def continuous_poles(model) -> np.ndarray:
    """Poles of the continuous model in ``s`` (rad/s)."""
    cm: ContinuousModel = model.continuous
    if cm.is_state_space:
        return np.linalg.eigvals(cm.matrices()[0])
    return np.roots(cm.tf()[1])
