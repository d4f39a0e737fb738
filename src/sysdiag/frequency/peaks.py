"""What ``bode`` reports of a channel pair: the model's modes, peak and DC gain, the data's peak.

* Modes are the model's complex pole pairs ``z`` (``Im z > 0``), seen as continuous poles
  ``s = ln(z) / ts`` (:func:`sysdiag.model.poles.continuous_poles`): ``fn = |s| / 2 pi``,
  ``zeta = -Re(s) / |s|``, sorted by frequency.
* The model's peak is the largest magnitude on the grid, refined between the neighbouring grid
  points by zooming grids on the model itself (relative tolerance :data:`PEAK_XTOL`).
* The DC gain is the response at 0 Hz (``z = 1``), where a real-coefficient model is real: it
  keeps its sign.
* The data's peak is the largest estimated magnitude within the coherent bands, reported only
  where it is resolved: a local maximum inside a coherent band (not on its edge), interpolated
  between the frequencies of the estimate (:func:`data_peak`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sysdiag.frequency.model import model_frequency_response
from sysdiag.frequency.response import FrequencyResponse
from sysdiag.model.poles import continuous_poles
from sysdiag.model.types import Model

#: Relative tolerance of the refined model peak frequency.
PEAK_XTOL = 1e-10
#: Points of each zoom of the model peak's refinement: the bracket shrinks 32-fold a step, so
#: about five vectorised evaluations of the model reach :data:`PEAK_XTOL` (``scipy.optimize``,
#: which a bounded minimiser would need, costs ``bode`` 0.4 s of imports).
PEAK_ZOOM_POINTS = 65
#: A pole ``z`` belongs to a complex pair when ``Im z`` exceeds this (relative to ``|z|``).
COMPLEX_POLE_TOL = 1e-9


@dataclass(frozen=True)
class Mode:
    """A mode of the model: a complex pole pair.

    Parameters
    ----------
    fn_hz : float
        Natural frequency ``|s| / (2 pi)``.
    zeta : float
        Damping ratio ``-Re(s) / |s|``.
    pole : complex
        The discrete pole ``z`` with positive imaginary part.
    """

    fn_hz: float
    zeta: float
    pole: complex

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"fn_hz": self.fn_hz, "zeta": self.zeta, "pole": [self.pole.real, self.pole.imag]}


def model_modes(model: Model, i: int, j: int) -> list[Mode]:
    """The modes of channel pair ``(i, j)`` from :meth:`Model.poles_zeros`, by frequency.

    Parameters
    ----------
    model : Model
    i, j : int
        Output and input index of the pair.

    Returns
    -------
    list of Mode
        One per pole with ``Im z > COMPLEX_POLE_TOL * |z|``, by increasing frequency.
    """
    key = f"{model.outputs[i].name}/{model.inputs[j].name}"
    poles = [complex(re_, im) for re_, im in model.poles_zeros()[key]["poles"]]
    modes = []
    for z in poles:
        if z.imag <= COMPLEX_POLE_TOL * abs(z):
            continue
        s = continuous_poles(z, model.ts)
        # The scalar abs (hypot), as bode always reported; pole_modes' np.abs may differ in
        # the last bit.
        modes.append(Mode(float(abs(s) / (2 * np.pi)), float(-s.real / abs(s)), z))
    return sorted(modes, key=lambda m: m.fn_hz)


def response_at(model: Model, freq_hz) -> np.ndarray:
    """The model's response ``(n, ny, nu)`` at the given frequencies (no band)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return model_frequency_response(model, np.atleast_1d(freq_hz), band=None).response


def model_peak(model: Model, fr: FrequencyResponse, i: int, j: int) -> tuple[float, float]:
    """``(f_hz, mag_db)`` of the largest magnitude of pair ``(i, j)``, refined on the model.

    Parameters
    ----------
    model : Model
        The model ``fr`` was computed from.
    fr : FrequencyResponse
        Its response on a grid.
    i, j : int
        Output and input index of the pair.

    Returns
    -------
    (float, float)
        Frequency in Hz and magnitude in dB (``nan`` when the response is nowhere finite,
        ``-inf`` dB for a zero peak).
    """
    mag = np.abs(fr.response[:, i, j])
    if not np.any(np.isfinite(mag)):
        return float("nan"), float("nan")
    k = int(np.nanargmax(mag))
    f = fr.freq_hz
    lo, hi = float(f[max(k - 1, 0)]), float(f[min(k + 1, f.size - 1)])
    best_f, best = float(f[k]), float(mag[k])
    tol = PEAK_XTOL * hi
    while hi - lo > tol:
        grid = np.linspace(lo, hi, PEAK_ZOOM_POINTS)
        values = np.abs(response_at(model, grid)[:, i, j])
        if not np.any(np.isfinite(values)):
            break
        m = int(np.nanargmax(values))
        if values[m] > best:
            best_f, best = float(grid[m]), float(values[m])
        lo, hi = float(grid[max(m - 1, 0)]), float(grid[min(m + 1, grid.size - 1)])
    return best_f, float(20 * np.log10(best)) if best > 0 else float("-inf")


def model_dc_gain(model: Model, i: int, j: int) -> tuple[float, float]:
    """``(gain, gain_db)`` of pair ``(i, j)`` at 0 Hz: the signed gain and ``20 log10 |gain|``.

    An integrating pair (infinite gain) reports ``inf`` dB.
    """
    dc = complex(response_at(model, 0.0)[0, i, j])
    with np.errstate(divide="ignore"):
        dc_db = float(20 * np.log10(abs(dc))) if np.isfinite(dc) else float("inf")
    return dc.real, dc_db


def data_peak(
    fr: FrequencyResponse, i: int, j: int, bands: Sequence[Sequence[float]] | None
) -> tuple[float, float, str | None]:
    """``(f_hz, mag_db, note)`` of the data's peak, where the estimate resolves one.

    The candidate is the largest finite magnitude within the coherent bands. It is a resolved
    peak when both neighbouring frequencies lie in the same coherent band (a local maximum
    inside the band, not on its edge, where a coherence dip at a poorly resolved resonance
    would otherwise put it); it is then interpolated by the parabola in frequency through the
    reciprocal squared magnitudes of the three frequencies (exact for the Lorentzian ``|H|^2``
    of a lightly damped mode).

    Parameters
    ----------
    fr : FrequencyResponse
        An estimate from data.
    i, j : int
        Output and input index of the pair.
    bands : sequence of (float, float), or None
        Coherent frequency ranges in Hz (empty: none is coherent); None for an estimate
        without coherence, whose whole span counts as one band.

    Returns
    -------
    (float, float, str or None)
        Frequency in Hz and magnitude in dB of the resolved peak and None, or ``nan, nan``
        and why no peak is resolved.
    """
    f = fr.freq_hz
    mag = np.abs(fr.response[:, i, j])
    spans = [(f[0], f[-1])] if bands is None else [tuple(b) for b in bands]
    if not spans:
        return float("nan"), float("nan"), "no coherent band"
    where = np.full(f.shape, -1)
    for b, (lo, hi) in enumerate(spans):
        where[(f >= lo) & (f <= hi)] = b
    ok = (where >= 0) & np.isfinite(mag)
    if not np.any(ok):
        return float("nan"), float("nan"), "no finite magnitude in the coherent bands"
    k = int(np.flatnonzero(ok)[np.argmax(mag[ok])])
    lo, hi = spans[where[k]]
    inner = 0 < k < f.size - 1 and where[k - 1] == where[k] == where[k + 1]
    if not (inner and np.all(np.isfinite(mag[k - 1 : k + 2])) and mag[k] > 0):
        what = "estimate" if bands is None else "coherent band"
        with np.errstate(divide="ignore"):
            level = 20 * np.log10(mag[k])
        return (
            float("nan"),
            float("nan"),
            f"the largest magnitude ({level:.1f} dB at {f[k]:.4g} Hz) is on the edge of the "
            f"{what} {lo:.4g}-{hi:.4g} Hz: no resolved peak",
        )
    return (*_interpolated_peak(f[k - 1 : k + 2], mag[k - 1 : k + 2]), None)


def _interpolated_peak(f3: np.ndarray, mag3: np.ndarray) -> tuple[float, float]:
    """Vertex of the parabola through ``1 / |H|^2`` at three frequencies (the middle one the
    largest magnitude), as ``(f_hz, mag_db)``; the middle point when it is not a minimum."""
    x = f3 - f3[1]
    a, b, c = np.polyfit(x, 1.0 / mag3**2, 2)
    if a <= 0:
        return float(f3[1]), float(20 * np.log10(mag3[1]))
    xv = float(np.clip(-b / (2 * a), x[0], x[2]))
    p = float(np.polyval([a, b, c], xv))
    if not p > 0:
        return float(f3[1]), float(20 * np.log10(mag3[1]))
    return float(f3[1] + xv), float(-10 * np.log10(p))
