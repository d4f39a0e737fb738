"""Discrete poles as continuous modes: natural frequency, damping ratio, time constant."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PoleModes:
    """Continuous-equivalent view of discrete poles (arrays of one shape).

    Attributes
    ----------
    s : ndarray of complex
        ``ln(z) / ts`` on the principal branch (a pole on the negative real axis maps to the
        Nyquist line).
    wn_rad_s : ndarray
        Natural frequency ``|s|`` in rad/s.
    fn_hz : ndarray
        Natural frequency in Hz.
    zeta : ndarray
        Damping ratio ``-Re(s) / |s|`` (``nan`` for a pole at ``s = 0``).
    tau_s : ndarray
        Time constant ``-1 / Re(s)`` in s (``inf`` on the imaginary axis, negative when unstable).
    """

    s: np.ndarray
    wn_rad_s: np.ndarray
    fn_hz: np.ndarray
    zeta: np.ndarray
    tau_s: np.ndarray


def continuous_poles(z, ts: float) -> np.ndarray:
    """``s = ln(z) / ts`` (principal branch) for discrete poles ``z`` and sample time ``ts``."""
    return np.log(np.asarray(z, dtype=complex)) / ts


def pole_modes(z, ts: float) -> PoleModes:
    """Natural frequency, damping ratio and time constant of discrete poles.

    Parameters
    ----------
    z : complex or array_like of complex
        Poles in the z-plane.
    ts : float
        Sample time in s.

    Returns
    -------
    PoleModes
        One entry per pole, arrays of the shape of ``z``.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        s = continuous_poles(z, ts)
        wn = np.abs(s)
        zeta = np.where(wn > 0, -s.real / np.where(wn > 0, wn, 1.0), np.nan)
        tau = np.where(s.real != 0, -1.0 / np.where(s.real != 0, s.real, 1.0), np.inf)
    return PoleModes(s=s, wn_rad_s=wn, fn_hz=wn / (2 * np.pi), zeta=zeta, tau_s=tau)


def frequency_damping(p: complex, ts: float) -> tuple[complex, float, float]:
    """Continuous-equivalent pole, natural frequency and damping ratio of one discrete pole.

    Takes ``abs`` of the scalar (the C library's ``hypot``), not the vectorised ``|s|`` of
    :func:`pole_modes`, which can differ from it in the last bit: these values feed finite
    differences (the delta method of :mod:`sysdiag.modal.analysis`,
    :func:`sysdiag.diagnosis.isolation.mode_changes`) and shaper designs, which magnify it.

    Parameters
    ----------
    p : complex
        Pole in the z-plane (not at the origin).
    ts : float
        Sample time in s.

    Returns
    -------
    s : complex
        ``ln(p) / ts``.
    wn : float
        ``|s|`` in rad/s.
    zeta : float
        ``-Re(s) / |s|``.
    """
    s = complex(continuous_poles(p, ts))
    wn = abs(s)
    return s, wn, -s.real / wn


def slowest_time_constant(z, ts: float) -> float:
    """Time constant ``-ts / ln|z|`` of the slowest decaying pole (``0 < |z| < 1``).

    Returns ``ts`` when no pole decays (all at the origin, on or outside the unit circle): the
    shortest time a sampled response can settle in.
    """
    mags = np.abs(np.asarray(z, dtype=complex))
    mags = mags[(mags > 0) & (mags < 1)]
    return float(-ts / np.log(mags.max())) if mags.size else ts
