"""Physical templates estimated from time data by linear least squares: the rigid stage.

Signals and derivatives
-----------------------
Every channel a template uses goes through the same zero-phase low-pass filter (Butterworth of
order ``PREFILTER_ORDER``, ``scipy.signal.sosfiltfilt``, cut-off ``cutoff_hz``, default
``DEFAULT_CUTOFF_FRACTION`` of the sampling frequency): a common linear filter keeps the
template equation true for the filtered signals, so smoothing does not bias the parameters.
Derivatives of the filtered channels are short Savitzky-Golay stencils
(``scipy.signal.savgol_filter``, ``window`` samples, polynomial order ``polyorder``, ``delta =
ts``; the defaults 5 and 4 are the five-point central differences, within 1e-5 of the exact
derivative below a twentieth of the sampling frequency). Long smoothing Savitzky-Golay windows
are not used: their derivative and smoothing responses differ in the band, which biases
templates whose terms nearly cancel (a lightly damped resonance). The first and last
``edge`` samples of each record (filter transients: ``EDGE_PERIODS`` periods of the cut-off,
at least ``window // 2``) are dropped. Signals are taken as samples of continuous signals. An
input applied through a zero-order hold (a DAC, or :func:`sysdiag.plants.simulate.simulate`) is a
staircase lagging its samples by half a sample; ``zoh_inputs=True`` replaces each sample of
the input channels by the staircase's mean over the sample-centred interval, ``(u[k-1] +
u[k]) / 2``, which removes that lag. Sampled-data effects grow with the excitation bandwidth:
keep the excitation and the cut-off well below the Nyquist frequency (a tenth or less).

Uncertainty
-----------
Least squares ``theta = argmin ||y - X theta||`` (column-scaled). The low-pass filter
correlates the residuals over about ``fs / cutoff`` samples, so the covariance is the Newey-West
(Bartlett-kernel, ``hac_lags`` lags, default ``HAC_PERIODS * fs / cutoff``) sandwich ``(X^T
X)^-1 S (X^T X)^-1`` rather than ``sigma^2 (X^T X)^-1`` (given in ``info["ols_std"]`` for
comparison). Intervals are ``value +/- 1.96 std``. :func:`bootstrap_intervals` gives percentile
intervals by resampling contiguous segments instead.

User templates linear in their parameters are in :mod:`sysdiag.params.user_template`, the segment
bootstrap in :mod:`sysdiag.params.bootstrap`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, savgol_filter, sosfiltfilt

from sysdiag.data import IOData, check_records
from sysdiag.errors import ConfigError, EstimationError, InputDataError
from sysdiag.model.delta import Z95
from sysdiag.params.result import PhysicalParameters

#: Default Savitzky-Golay differentiator: window (samples, odd) and polynomial order.
SAVGOL_WINDOW = 5
SAVGOL_POLYORDER = 4
#: Default low-pass cut-off as a fraction of the sampling frequency, and the filter order.
DEFAULT_CUTOFF_FRACTION = 0.05
PREFILTER_ORDER = 4
#: Samples dropped at each record end: this many periods of the cut-off frequency.
EDGE_PERIODS = 3.0
#: Default Newey-West lags: this many periods of the cut-off frequency.
HAC_PERIODS = 2.0
#: Rigid stage: samples with ``|v| <= V_DEADBAND * rms(v)`` are left out (the sign of v is
#: unreliable there and stiction is not in the model).
V_DEADBAND = 0.05
#: Scaled condition number above which a regression is declared singular.
MAX_CONDITION = 1e10

POSITION_QUANTITIES = ("displacement", "angle")
VELOCITY_QUANTITIES = ("velocity", "angular_velocity")


def as_records(data: IOData | list[IOData]) -> list[IOData]:
    """One record or several as a list, checked for equal channels and sample time.

    The channel counts and sample times are checked by :func:`sysdiag.data.check_records`
    (records numbered from 1); the templates find channels by name, so the names must agree too.
    """
    recs = [data] if isinstance(data, IOData) else list(data)
    if not recs:
        raise InputDataError("no data records given")
    check_records(recs)
    names = [c.name for c in recs[0].channels]
    for k, r in enumerate(recs[1:], 2):
        if [c.name for c in r.channels] != names:
            raise InputDataError(
                f"record {k}: channels {', '.join(c.name for c in r.channels)} differ from "
                f"record 1's {', '.join(names)}"
            )
    return recs


def channel_values(rec: IOData, name: str) -> np.ndarray:
    """Samples of the input or output channel `name` (InputDataError when absent)."""
    for k, c in enumerate(rec.inputs):
        if c.name == name:
            return rec.u[:, k]
    for k, c in enumerate(rec.outputs):
        if c.name == name:
            return rec.y[:, k]
    names = ", ".join(c.name for c in rec.channels)
    raise InputDataError(f"no channel '{name}' in the data (channels: {names})")


def _zoh_mean(u: np.ndarray) -> np.ndarray:
    """Mean of a zero-order-held staircase over ``[k - 1/2, k + 1/2]`` sample periods."""
    out = np.array(u, dtype=float)
    out[1:] = 0.5 * (out[1:] + out[:-1])
    return out


def raw_signal(rec: IOData, name: str, zoh_inputs: bool) -> np.ndarray:
    """A channel before filtering; inputs ZOH-averaged when `zoh_inputs` (module docstring)."""
    x = channel_values(rec, name)
    if zoh_inputs and any(c.name == name for c in rec.inputs):
        return _zoh_mean(x)
    return x


def _find(rec: IOData, name: str | None, quantities: tuple[str, ...]) -> str | None:
    if name is not None:
        channel_values(rec, name)
        return name
    for c in [*rec.outputs, *rec.inputs]:
        if c.quantity in quantities:
            return c.name
    return None


@dataclass(frozen=True)
class Conditioner:
    """The common low-pass filter and the differentiator of one estimation."""

    ts: float
    cutoff_hz: float | None
    window: int
    polyorder: int

    @classmethod
    def make(cls, ts, cutoff_hz, prefilter, window, polyorder) -> Conditioner:
        """Validated settings (ConfigError for an even or too short window, a bad cut-off)."""
        if window % 2 == 0 or window <= polyorder or polyorder < 2:
            raise ConfigError(
                f"Savitzky-Golay window {window} must be odd and larger than polyorder "
                f"{polyorder} (polyorder >= 2 for second derivatives)"
            )
        fs = 1.0 / ts
        fc = None
        if prefilter:
            fc = DEFAULT_CUTOFF_FRACTION * fs if cutoff_hz is None else float(cutoff_hz)
            if not 0 < fc < 0.5 * fs:
                raise ConfigError(f"cut-off {fc} Hz must be between 0 and fs/2 = {fs / 2} Hz")
        return cls(ts, fc, window, polyorder)

    @property
    def edge(self) -> int:
        """Samples dropped at each record end."""
        half = self.window // 2
        if self.cutoff_hz is None:
            return half
        return max(half, int(np.ceil(EDGE_PERIODS / (self.cutoff_hz * self.ts))))

    def default_lags(self) -> int:
        """Newey-West lags covering the filter's correlation length."""
        if self.cutoff_hz is None:
            return self.window
        return max(self.window, int(np.ceil(HAC_PERIODS / (self.cutoff_hz * self.ts))))

    def check_length(self, n: int) -> None:
        """A record must be longer than four edges."""
        if n <= 4 * self.edge:
            raise InputDataError(
                f"a record of {n} samples is too short for the filter (needs more than "
                f"{4 * self.edge})",
                hint="use longer records or a higher cut-off frequency",
            )

    def describe(self) -> dict:
        """Settings for the result's ``info``."""
        return {
            "lowpass_hz": self.cutoff_hz,
            "lowpass_order": PREFILTER_ORDER if self.cutoff_hz is not None else None,
            "savgol": {"window": self.window, "polyorder": self.polyorder},
            "edge_samples": self.edge,
        }

    def lowpass(self, x: np.ndarray) -> np.ndarray:
        """The common zero-phase low-pass filter (identity without prefilter)."""
        if self.cutoff_hz is None:
            return np.asarray(x, dtype=float)
        sos = butter(PREFILTER_ORDER, self.cutoff_hz, fs=1.0 / self.ts, output="sos")
        return sosfiltfilt(sos, x)

    def __call__(self, x: np.ndarray, deriv: int = 0) -> np.ndarray:
        """The filtered signal (``deriv=0``) or its first or second derivative."""
        x = self.lowpass(x)
        if deriv == 0:
            return np.asarray(x, dtype=float)
        return savgol_filter(x, self.window, self.polyorder, deriv=deriv, delta=self.ts)


def _hac(x: np.ndarray, e: np.ndarray, mask: np.ndarray, lags: int) -> np.ndarray:
    """Newey-West middle matrix S of one record (rows outside ``mask`` contribute zero)."""
    g = x * (e * mask)[:, None]
    s = g.T @ g
    for lag in range(1, lags + 1):
        w = 1.0 - lag / (lags + 1.0)
        gamma = g[lag:].T @ g[:-lag]
        s += w * (gamma + gamma.T)
    return s


@dataclass
class HacFit:
    """Least-squares estimate with its Newey-West covariance and OLS standard errors."""

    theta: np.ndarray
    cov: np.ndarray
    ols_std: np.ndarray
    rms_residual: float
    n_used: int


def least_squares_hac(xs, ys, masks, names, lags: int, what: str) -> HacFit:
    """Least squares over several records with a Newey-West covariance.

    Parameters
    ----------
    xs, ys, masks : list of ndarray
        Per record: regressors ``(n, d)``, target ``(n,)`` and the rows used ``(n,)`` bool.
    names : list of str
        Parameter names, for messages.
    lags : int
        Bartlett-kernel lags.
    what : str
        Template name, for messages.

    Returns
    -------
    HacFit

    Raises
    ------
    EstimationError
        Too few rows, an identically zero regressor, or dependent regressors.
    """
    x = np.vstack([xi[m] for xi, m in zip(xs, masks, strict=True)])
    y = np.concatenate([yi[m] for yi, m in zip(ys, masks, strict=True)])
    d = x.shape[1]
    if y.size <= d:
        raise EstimationError(f"{what}: {y.size} usable samples for {d} parameters")
    scale = np.linalg.norm(x, axis=0)
    zero = scale == 0
    if np.any(zero):
        bad = ", ".join(n for n, z in zip(names, zero, strict=True) if z)
        raise EstimationError(f"{what}: the regressor of {bad} is identically zero")
    xs_ = x / scale
    sv = np.linalg.svd(xs_, compute_uv=False)
    if sv[-1] <= sv[0] / MAX_CONDITION:
        raise EstimationError(
            f"{what}: the regressors are linearly dependent (scaled condition "
            f"{sv[0] / max(sv[-1], 1e-300):.3g}): {', '.join(names)} cannot all be estimated",
            hint="excite the system so that the regressors vary independently",
        )
    theta = np.linalg.lstsq(xs_, y, rcond=None)[0] / scale
    xtx_inv = np.linalg.inv(xs_.T @ xs_) / np.outer(scale, scale)
    s = np.zeros((d, d))
    sse = 0.0
    for xi, yi, m in zip(xs, ys, masks, strict=True):
        e = yi - xi @ theta
        s += _hac(xi, e, m.astype(float), lags)
        sse += float(np.sum(e[m] ** 2))
    cov = xtx_inv @ s @ xtx_inv
    sigma2 = sse / (y.size - d)
    ols_std = np.sqrt(np.diag(sigma2 * xtx_inv))
    return HacFit(theta, cov, ols_std, float(np.sqrt(sse / y.size)), int(y.size))


def fit_result(template, names, units, fit: HacFit, method: str, info: dict) -> PhysicalParameters:
    """A :class:`PhysicalParameters` from a fit: values, units, intervals and the covariance."""
    out = PhysicalParameters(template=template)
    std = np.sqrt(np.clip(np.diag(fit.cov), 0.0, None))
    for n, v, sd in zip(names, fit.theta, std, strict=True):
        out.add(n, v, units.get(n, ""), sd, method)
    out.info = {
        **info,
        "n_samples_used": fit.n_used,
        "rms_residual": fit.rms_residual,
        "ols_std": {n: float(v) for n, v in zip(names, fit.ols_std, strict=True)},
        "covariance": {
            "names": list(names),
            "matrix": fit.cov.tolist(),
            "kind": "Newey-West (Bartlett) sandwich",
        },
        "z95": Z95,
    }
    return out


# --- rigid stage ------------------------------------------------------------------------------


def rigid_stage_from_data(
    data: IOData | list[IOData],
    force: str | None = None,
    position: str | None = None,
    velocity: str | None = None,
    cutoff_hz: float | None = None,
    prefilter: bool = True,
    window: int = SAVGOL_WINDOW,
    polyorder: int = SAVGOL_POLYORDER,
    v_deadband: float = V_DEADBAND,
    offset: bool = True,
    hac_lags: int | None = None,
    zoh_inputs: bool = False,
) -> PhysicalParameters:
    """Rigid mass with viscous and Coulomb friction: ``M a = F - Fv v - Fc sign(v) - F0``.

    Parameters
    ----------
    data : IOData or list of IOData
        Records with a force channel and a position or velocity channel.
    force, position, velocity : str, optional
        Channel names; by default the first channel with quantity ``force`` (else the first
        input), ``displacement``/``angle`` and ``velocity``/``angular_velocity``. With a
        velocity channel the acceleration is its derivative, otherwise both come from the
        position.
    cutoff_hz : float, optional
        Cut-off of the common zero-phase low-pass filter (default ``DEFAULT_CUTOFF_FRACTION``
        of the sampling frequency).
    prefilter : bool, optional
        Apply the low-pass filter (False: raw samples and differentiator only).
    window, polyorder : int, optional
        Savitzky-Golay differentiator (see the module docstring).
    v_deadband : float, optional
        Samples with ``|v| <= v_deadband * rms(v)`` are not used.
    offset : bool, optional
        Estimate the force offset ``F0``.
    hac_lags : int, optional
        Newey-West lags (default ``HAC_PERIODS`` periods of the cut-off).
    zoh_inputs : bool, optional
        The input channels were applied through a zero-order hold (module docstring).

    Returns
    -------
    PhysicalParameters
        ``M``, ``Fv``, ``Fc`` (and ``F0``) with intervals; checks flag negative mass or
        friction.

    Raises
    ------
    InputDataError
        Missing channels, or records too short for the window.
    EstimationError
        Too few samples or dependent regressors (e.g. the velocity never changes sign, so
        Coulomb friction and the offset cannot be told apart).
    """
    recs = as_records(data)
    r0 = recs[0]
    f_name = force or _find(r0, None, ("force", "torque")) or r0.inputs[0].name
    channel_values(r0, f_name)
    v_name = _find(r0, velocity, VELOCITY_QUANTITIES)
    x_name = None if v_name is not None else _find(r0, position, POSITION_QUANTITIES)
    if v_name is None and x_name is None:
        raise InputDataError(
            "the rigid-stage template needs a position or velocity channel",
            hint="give position= or velocity=, or set the channel quantity",
        )
    cond = Conditioner.make(r0.ts, cutoff_hz, prefilter, window, polyorder)
    e = cond.edge
    xs, ys, masks = [], [], []
    for rec in recs:
        cond.check_length(rec.n_samples)
        f = cond(raw_signal(rec, f_name, zoh_inputs))
        if v_name is not None:
            sig = raw_signal(rec, v_name, zoh_inputs)
            v, a = cond(sig), cond(sig, 1)
        else:
            sig = raw_signal(rec, x_name, zoh_inputs)
            v, a = cond(sig, 1), cond(sig, 2)
        sgn = cond.lowpass(np.sign(v))  # the filter after the nonlinearity (module docstring)
        cols = [a, v, sgn] + ([np.ones_like(v)] if offset else [])
        xs.append(np.column_stack(cols)[e:-e])
        ys.append(f[e:-e])
        masks.append(v[e:-e])
    v_all = np.concatenate(masks)
    thr = v_deadband * float(np.sqrt(np.mean(v_all**2)))
    masks = [np.abs(v) > thr for v in masks]
    names = ["M", "Fv", "Fc"] + (["F0"] if offset else [])
    fit = least_squares_hac(xs, ys, masks, names, hac_lags or cond.default_lags(), "rigid stage")
    rec_ch = {c.name: c for c in r0.channels}
    fu = rec_ch[f_name].unit
    pos_ch = rec_ch[v_name or x_name]
    pu = pos_ch.unit
    if v_name is not None:
        pu = pu[:-2] if pu.endswith("/s") else (f"{pu}*s" if pu else "")
    if fu == "N" and pu == "m":
        units = {"M": "kg", "Fv": "N s/m", "Fc": "N", "F0": "N"}
    elif fu == "N m" and pu == "rad":
        units = {"M": "kg m^2", "Fv": "N m s/rad", "Fc": "N m", "F0": "N m"}
    else:
        units = {"M": f"{fu}*s^2/{pu}", "Fv": f"{fu}*s/{pu}", "Fc": fu, "F0": fu}
    info = {
        "force": f_name,
        "position": x_name,
        "velocity": v_name,
        **cond.describe(),
        "zoh_inputs": zoh_inputs,
        "v_deadband": thr,
        "fraction_used": fit.n_used / sum(x.shape[0] for x in xs),
        "equation": "F = M a + Fv v + Fc sign(v)" + (" + F0" if offset else ""),
    }
    out = fit_result("rigid_stage", names, units, fit, "least squares (filtered derivatives)", info)
    out.checks = _positive_checks(out, {"M": "mass", "Fv": "viscous friction",
                                        "Fc": "Coulomb friction"})  # fmt: skip
    return out


def _positive_checks(out: PhysicalParameters, what: dict[str, str]) -> list[str]:
    checks = []
    for name, label in what.items():
        v = out.value(name)
        ci = out.parameters[name]["ci95"]
        if v <= 0:
            checks.append(f"{label} {name} = {v:.4g} <= 0: not physical, flagged")
        elif ci is not None and ci[0] <= 0:
            checks.append(f"the 95 % interval of {name} includes 0: {label} not significant")
    return checks
