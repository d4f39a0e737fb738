"""Zeros of a model's channel pairs: inside, on or outside the unit circle, given their uncertainty.

A zero estimated from data never sits exactly on the unit circle. The differentiating zero at
``z = 1`` of an accelerometer or velocity model comes out at 1.0003 or 0.99996, the sampling zero
near ``z = -1`` of a plant of relative degree two sampled through a zero-order hold (truth
-0.9983 for the displacement nozzle) at -1.037: judged by ``|z|`` alone they are non-minimum
phase. Here every zero's radius gets its delta-method standard deviation from the model's
parameter covariance (:func:`sysdiag.model.delta.delta_method`; the perturbed model's zeros are
matched one to one to the nominal ones), and with the allowance ``a = max(UNIT_CIRCLE_SIGMAS
std, RADIUS_TOL)`` a zero is

* ``"outside"`` (non-minimum phase) when ``|z| - 1 > a``;
* ``"unit_circle"`` when ``| |z| - 1 | <= a``: the data cannot tell it from a zero on the
  circle, which is what sampling and differentiating zeros are;
* ``"inside"`` otherwise.

``UNIT_CIRCLE_SIGMAS = 3`` calls a zero that truly lies on the circle non-minimum phase with
probability 0.13 % (one-sided normal). Measured on the nozzle of configs/nozzle.yaml (OE models,
20 s records, 20 noise seeds): the velocity model's zero at ``z = 1`` (std 5e-5) lies within
2.1 std of the circle, the displacement model's sampling zero (std 0.016) within 1.6, the
accelerometer's nearly double zero near 1 (truth 1 and 0.994, std 0.007 to 0.1) within 0.3.
The twin rotor's ARMAX(4,4,1,1) zeros (truth radii 1.651 and 1.074) lie 89 and 32 std outside.
Without a covariance (state-space models, models written by hand) only ``RADIUS_TOL`` counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from sysdiag.model.delta import delta_method
from sysdiag.model.types import Model

#: Standard deviations of the radius within which a zero counts as on the unit circle.
UNIT_CIRCLE_SIGMAS = 3.0
#: Least allowance on ``| |z| - 1 |`` (rounding; models without a covariance).
RADIUS_TOL = 1e-6
#: Zeros with ``|z| <= ORIGIN_TOL`` are at the origin (delays) and left out.
ORIGIN_TOL = 1e-12
#: Leading numerator coefficients below ``ZERO_COEF_TOL * max|coef|`` count as zero
#: (state-space models, whose transfer functions come from ``scipy.signal.ss2tf``).
ZERO_COEF_TOL = 1e-12

INSIDE, UNIT_CIRCLE, OUTSIDE = "inside", "unit_circle", "outside"


@dataclass(frozen=True)
class ZeroClass:
    """One zero of a channel pair and where it lies.

    Attributes
    ----------
    zero : complex
        The zero in the z-plane.
    radius : float
        ``|z|``.
    radius_std : float or None
        Delta-method standard deviation of ``|z|`` (None without a covariance).
    location : str
        ``"inside"``, ``"unit_circle"`` or ``"outside"`` (see the module docstring).
    """

    zero: complex
    radius: float
    radius_std: float | None
    location: str

    @property
    def allowance(self) -> float:
        """``max(UNIT_CIRCLE_SIGMAS * radius_std, RADIUS_TOL)``."""
        std = self.radius_std if self.radius_std is not None else 0.0
        return max(UNIT_CIRCLE_SIGMAS * std, RADIUS_TOL)

    @property
    def margin(self) -> float:
        """``(|z| - 1) / allowance``: above 1 outside, within [-1, 1] on the circle."""
        return (self.radius - 1.0) / self.allowance

    def to_dict(self) -> dict:
        """``zero_z`` as ``[re, im]``, ``magnitude``, ``magnitude_std``, ``location``."""
        return {
            "zero_z": [float(self.zero.real), float(self.zero.imag)],
            "magnitude": float(self.radius),
            "magnitude_std": None if self.radius_std is None else float(self.radius_std),
            "location": self.location,
        }


def _leading_zeros(num: np.ndarray) -> int:
    scale = float(np.max(np.abs(num))) if num.size else 0.0
    if scale == 0.0:
        return num.size
    return int(np.flatnonzero(np.abs(num) > ZERO_COEF_TOL * scale)[0])


def _roots(num: np.ndarray, lead: int) -> np.ndarray:
    trimmed = num[lead:]
    if trimmed.size < 2:
        return np.zeros(0, complex)
    r = np.roots(trimmed)
    return r[np.abs(r) > ORIGIN_TOL]


def pair_zeros(model: Model, i: int, j: int) -> np.ndarray:
    """Finite zeros not at the origin of the pair ``y_i / u_j``, sorted by radius."""
    num = np.asarray(model.transfer(i, j)[0], dtype=float)
    z = _roots(num, _leading_zeros(num))
    return z[np.argsort(np.abs(z), kind="stable")]


def zero_radius_std(model: Model, i: int, j: int, zeros: np.ndarray) -> np.ndarray | None:
    """Delta-method standard deviations of ``|z|`` for the nominal ``zeros`` of ``y_i / u_j``.

    Parameters
    ----------
    model : Model
        A polynomial model with a parameter covariance (else None is returned).
    i, j : int
        Output and input index.
    zeros : ndarray of complex
        :func:`pair_zeros` of the model.

    Returns
    -------
    ndarray or None
        One standard deviation per zero; None without a usable covariance.
    """
    if zeros.size == 0 or model.poly is None or model.covariance is None:
        return None
    lead = _leading_zeros(np.asarray(model.transfer(i, j)[0], dtype=float))

    def radii(mdl: Model) -> np.ndarray:
        r = _roots(np.asarray(mdl.transfer(i, j)[0], dtype=float), lead)
        out = np.full(zeros.size, np.nan)
        if r.size:
            rows, cols = linear_sum_assignment(np.abs(zeros[:, None] - r[None, :]))
            out[rows] = np.abs(r[cols])
        return out

    _, cov = delta_method(model, radii)
    if cov is None:
        return None
    var = np.diag(cov)
    if not np.all(np.isfinite(var)):
        return None
    return np.sqrt(np.clip(var, 0.0, None))


def classify_zeros(model: Model, i: int, j: int) -> list[ZeroClass]:
    """The zeros of ``y_i / u_j`` with their radius uncertainty and location.

    Parameters
    ----------
    model : Model
        Polynomial or state-space model.
    i, j : int
        Output and input index.

    Returns
    -------
    list of ZeroClass
        Sorted by radius (see the module docstring for the rule).
    """
    zeros = pair_zeros(model, i, j)
    std = zero_radius_std(model, i, j, zeros)
    out = []
    for k, z in enumerate(zeros):
        s = None if std is None else float(std[k])
        probe = ZeroClass(complex(z), float(abs(z)), s, INSIDE)
        if probe.margin > 1.0:
            where = OUTSIDE
        elif probe.margin >= -1.0:
            where = UNIT_CIRCLE
        else:
            where = INSIDE
        out.append(ZeroClass(probe.zero, probe.radius, s, where))
    return out
