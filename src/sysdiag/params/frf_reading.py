"""The graphical FRF-reading procedure of the nozzle paper, on a model's frequency response.

See :func:`sysdiag.params.sdof.sdof_from_model` (``method="frf-reading"``) for the procedure; the
readings are exact evaluations of the model's FRF on a dense log-spaced grid, refined by
bounded minimisation (peak) and root finding (phase crossing, half-power points).

The FRF read is the model's with the zero-order hold removed (:class:`HoldFreeResponse`): the
discrete model of a ZOH-sampled plant lags the plant by about half a sample (``omega ts / 2``),
which at the nozzle's 8.72 Hz and 2 ms moves the -90 degree crossing by 0.011 Hz (-0.125 %),
some forty times the half-width of the 95 % interval of fn. Reading the continuous equivalent
(the exact inverse of the ZOH map) makes every reading exact on an exact model; its static
level is ``G(0)``, its mass line the feedthrough ``G(oo)``.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import signal
from scipy.linalg import logm
from scipy.optimize import brentq, minimize_scalar

#: Points of the log-spaced FRF grid, and its lowest frequency relative to the Nyquist
#: frequency.
FRF_GRID_POINTS = 20000
FRF_GRID_LOW = 1e-5
#: Relative x-tolerance of the refined readings (peak, phase crossing, half power).
READ_XTOL = 1e-12
#: The matrix logarithm of a ZOH inverse is real when its imaginary part is below this
#: fraction of its largest element.
LOGM_IMAG_TOL = 1e-9
#: The values of an SDOF template, in order.
SDOF_NAMES = ("m", "k", "c", "fn_hz", "zeta", "wn_rad_s", "compliance")


def stiffness_from_static_db(g0_db: float) -> float:
    """``k = 1 / 10^(G0_dB / 20)`` from the static compliance in dB (e.g. -75.4481 -> 5921)."""
    return float(10.0 ** (-g0_db / 20.0))


def damping_from_peak_ratio(q: float, relation: str = "exact") -> float:
    """Damping ratio from the peak-to-static ratio ``Q`` of a second-order resonance.

    Parameters
    ----------
    q : float
        ``|G_peak| / |G(0)|``.
    relation : {"exact", "approximate"}
        ``Q = 1 / (2 zeta sqrt(1 - zeta^2))`` (the smaller root), or ``zeta = 1 / (2 Q)``.

    Returns
    -------
    float
        ``nan`` when ``Q <= 1`` (no resonance peak: ``zeta >= 1 / sqrt(2)``) with the exact
        relation.
    """
    if relation == "approximate":
        return 0.5 / q
    if q <= 1.0:
        return math.nan
    return math.sqrt((1.0 - math.sqrt(1.0 - 1.0 / q**2)) / 2.0)


def damping_from_peak(
    read: dict, g_peak: float, g_ref: float, k: float, m: float, relation: str
) -> tuple[float, float]:
    """``(zeta, c)`` from the peak ratio ``Q = g_peak / g_ref``, recorded as ``peak_ratio``.

    ``zeta`` is :func:`damping_from_peak_ratio`'s and ``c = 2 zeta sqrt(k m)``; ``g_ref`` is the
    static level (displacement) or the mass line (acceleration).
    """
    read["peak_ratio"] = g_peak / g_ref
    zeta = damping_from_peak_ratio(read["peak_ratio"], relation)
    return zeta, 2.0 * zeta * math.sqrt(k * m)


def velocity_parameters(g_peak: float, f1: float, f2: float, wn: float) -> tuple[float, ...]:
    """``(m, k, c, zeta)`` of a velocity frf: ``c = 1 / |G_peak|``, half-power bandwidth
    ``f2 - f1 = c / (2 pi m)``, ``k = m wn^2``, ``zeta = c / (2 sqrt(k m))``."""
    c = 1.0 / g_peak
    m = c / (2 * np.pi * (f2 - f1))
    k = m * wn**2
    return m, k, c, c / (2.0 * math.sqrt(k * m))


def sdof_values(m, k, c, fn, zeta, wn) -> np.ndarray:
    """The :data:`SDOF_NAMES` values as an array (the compliance is ``1 / k``)."""
    return np.array([m, k, c, fn, zeta, wn, 1.0 / k], dtype=float)


def zoh_continuous(num, den, ts: float) -> tuple[np.ndarray, np.ndarray] | None:
    """The continuous transfer function whose zero-order-hold discretisation is ``num / den``.

    The inverse of the ZOH map: with ``(A, B)`` a realisation of ``num / den``, the matrix
    logarithm of ``[[A, B], [0, 1]]`` is ``ts [[Ac, Bc], [0, 0]]``; ``C`` and ``D`` are kept.

    Parameters
    ----------
    num, den : array_like
        Discrete transfer function in descending powers of ``z`` (``num`` not longer).
    ts : float
        Sample time in seconds.

    Returns
    -------
    (ndarray, ndarray) or None
        Numerator and denominator in descending powers of ``s``; None when no real logarithm
        exists (a pole on the negative real axis or at 0).
    """
    num = np.atleast_1d(np.asarray(num, dtype=float))
    lead = int(np.argmax(num != 0)) if np.any(num != 0) else num.size - 1
    a, b, c, d = signal.tf2ss(num[lead:], np.asarray(den, dtype=float))
    n = a.shape[0]
    if n == 0:
        return np.atleast_1d(np.asarray(d, dtype=float).ravel()), np.ones(1)
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:], aug[n, n] = a, b, 1.0
    if np.any(np.abs(np.linalg.eigvals(a)) <= np.finfo(float).eps):
        return None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # scipy's "may be inaccurate" notice
        log = logm(aug)
    if np.iscomplexobj(log):
        if np.max(np.abs(log.imag)) > LOGM_IMAG_TOL * max(1.0, np.max(np.abs(log))):
            return None
        log = log.real
    log = log / ts
    num_s, den_s = signal.ss2tf(log[:n, :n], log[:n, n:], c, d)
    return np.atleast_1d(num_s[0]), np.atleast_1d(den_s)


@dataclass(frozen=True)
class HoldFreeResponse:
    """A model's frequency response with the zero-order hold removed, and its two asymptotes.

    ``num_s, den_s`` (``zoh_continuous``) when the ZOH inverse exists: ``G(j 2 pi f)``, the
    static gain ``G(0)`` and the high-frequency gain ``G(oo)`` (the feedthrough). Otherwise the
    discrete response times ``exp(j pi f ts)`` (the hold's half-sample delay removed), ``G(1)``
    and ``G(-1)`` (Nyquist); ``how`` says which.
    """

    num: np.ndarray
    den: np.ndarray
    ts: float
    continuous: bool

    @classmethod
    def of(cls, num, den, ts: float) -> HoldFreeResponse:
        """The hold-free response of the discrete ``num / den`` (descending powers of z)."""
        cont = zoh_continuous(num, den, ts)
        if cont is None:
            return cls(np.asarray(num, dtype=float), np.asarray(den, dtype=float), ts, False)
        return cls(cont[0], cont[1], ts, True)

    @property
    def how(self) -> str:
        """How the hold was removed, for the readings."""
        if self.continuous:
            return "read on the continuous equivalent (exact inverse of the zero-order hold)"
        return "half-sample delay of the hold removed (no continuous equivalent: pole at z <= 0)"

    def __call__(self, f_hz) -> np.ndarray:
        f = np.asarray(f_hz, dtype=float)
        if self.continuous:
            s = 2j * np.pi * f
            return np.polyval(self.num, s) / np.polyval(self.den, s)
        z = np.exp(2j * np.pi * f * self.ts)
        return np.polyval(self.num, z) / np.polyval(self.den, z) * np.exp(1j * np.pi * f * self.ts)

    def static(self) -> float:
        """``|G(0)|`` (continuous) or ``|G(1)|`` (discrete)."""
        x = 0.0 if self.continuous else 1.0
        return float(abs(np.polyval(self.num, x) / np.polyval(self.den, x)))

    def high(self) -> float:
        """``|G(oo)|`` (continuous: the feedthrough) or ``|G(-1)|`` at Nyquist (discrete)."""
        if self.continuous:  # ss2tf: num and den of one length, num[0] = D
            return float(abs(self.num[0] / self.den[0]))
        return float(abs(np.polyval(self.num, -1.0) / np.polyval(self.den, -1.0)))


_CROSSING_DEG = {"displacement": -90.0, "velocity": 0.0, "acceleration": 90.0}


def _refine_peak(resp, grid: np.ndarray) -> tuple[float, float]:
    mag = np.abs(resp(grid))
    k = int(np.argmax(mag))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = minimize_scalar(
        lambda f: -abs(resp(f)),
        bounds=(lo, hi),
        method="bounded",
        options={"xatol": READ_XTOL * hi},
    )
    return float(res.x), float(-res.fun)


def _phase_crossing(resp, grid: np.ndarray, target_deg: float, f_peak: float):
    rot = np.exp(-1j * np.deg2rad(target_deg))

    def phi(f):
        return float(np.angle(resp(f) * rot))

    ph = np.angle(resp(grid) * rot)
    idx = np.flatnonzero((ph[:-1] > 0) & (ph[1:] <= 0) & (ph[:-1] - ph[1:] < np.pi))
    if idx.size == 0:
        return math.nan
    k = idx[np.argmin(np.abs(grid[idx] - f_peak))]
    return float(brentq(phi, grid[k], grid[k + 1], xtol=READ_XTOL * grid[k + 1]))


def _half_power(resp, grid: np.ndarray, f_peak: float, g_peak: float):
    level = g_peak / math.sqrt(2.0)

    def g(f):
        return float(abs(resp(f)) - level)

    mag = np.abs(resp(grid)) - level
    kp = int(np.argmin(np.abs(grid - f_peak)))
    below = np.flatnonzero(mag[:kp] < 0)
    above = np.flatnonzero(mag[kp:] < 0)
    if below.size == 0 or above.size == 0:
        return math.nan, math.nan
    k1, k2 = below[-1], kp + above[0]
    f1 = brentq(g, grid[k1], grid[k1 + 1], xtol=READ_XTOL * grid[k1 + 1])
    f2 = brentq(g, grid[k2 - 1], grid[k2], xtol=READ_XTOL * grid[k2])
    return float(f1), float(f2)


def frf_reading(num, den, ts: float, quantity: str, relation: str) -> tuple[np.ndarray, dict]:
    """The frf-reading procedure on ``G(z) = num / den`` with the hold removed.

    Parameters
    ----------
    num, den : ndarray
        Transfer function in descending powers of ``z``.
    ts : float
        Sample time in seconds.
    quantity : {"displacement", "velocity", "acceleration"}
        Measured quantity (selects the readings, see :mod:`sysdiag.params.sdof`).
    relation : {"exact", "approximate"}
        Peak-ratio to damping-ratio relation.

    Returns
    -------
    values : ndarray
        ``m, k, c, fn_hz, zeta, wn_rad_s, compliance`` (``nan`` where a reading is missing).
    readings : dict
        ``peak_hz``, ``peak_dB``, ``phase_crossing_deg``, ``f_phase_crossing_hz`` and
        ``G0_dB`` + ``peak_ratio`` (displacement), ``Ginf_dB`` + ``peak_ratio``
        (acceleration) or ``f_half_power_hz`` (velocity); ``hold``, how the zero-order hold
        was removed (:class:`HoldFreeResponse`).
    """
    f_nyq = 0.5 / ts
    grid = np.geomspace(FRF_GRID_LOW * f_nyq, f_nyq * (1 - 1e-9), FRF_GRID_POINTS)
    resp = HoldFreeResponse.of(num, den, ts)
    f_pk, g_pk = _refine_peak(resp, grid)
    target = _CROSSING_DEG[quantity]
    fn = _phase_crossing(resp, grid, target, f_pk)
    wn = 2 * np.pi * fn
    db = 20.0 * math.log10(g_pk) if g_pk > 0 else -math.inf
    read = {
        "peak_hz": f_pk,
        "peak_dB": db,
        "phase_crossing_deg": target,
        "f_phase_crossing_hz": fn,
        "hold": resp.how,
    }
    if quantity == "displacement":
        g0 = resp.static()
        read["G0_dB"] = 20.0 * math.log10(g0)
        k = stiffness_from_static_db(read["G0_dB"])
        m = k / wn**2
        zeta, c = damping_from_peak(read, g_pk, g0, k, m, relation)
    elif quantity == "acceleration":
        ginf = resp.high()
        read["Ginf_dB"] = 20.0 * math.log10(ginf)
        m = 10.0 ** (-read["Ginf_dB"] / 20.0)
        k = m * wn**2
        zeta, c = damping_from_peak(read, g_pk, ginf, k, m, relation)
    else:
        f1, f2 = _half_power(resp, grid, f_pk, g_pk)
        read["f_half_power_hz"] = [f1, f2]
        m, k, c, zeta = velocity_parameters(g_pk, f1, f2, wn)
    return sdof_values(m, k, c, fn, zeta, wn), read
