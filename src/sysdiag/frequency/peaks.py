"""What ``bode`` reports of a channel pair: the model's modes, peak and DC gain, the data's peak.

* Modes are the model's complex pole pairs ``z`` (``Im z > 0``), seen as continuous poles
  ``s = ln(z) / ts`` (:func:`sysdiag.model.poles.continuous_poles`): ``fn = |s| / 2 pi``,
  ``zeta = -Re(s) / |s|``, sorted by frequency.
* The model's peak is the largest magnitude on the grid, refined between the neighbouring grid
  points by bounded minimisation on the model itself (relative tolerance :data:`PEAK_XTOL`).
* The DC gain is the response at 0 Hz (``z = 1``), where a real-coefficient model is real: it
  keeps its sign.
* The data's peak is the largest estimated magnitude within the coherent bands when any grid
  point of them is finite, else over the whole estimate.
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
    from scipy.optimize import minimize_scalar

    mag = np.abs(fr.response[:, i, j])
    if not np.any(np.isfinite(mag)):
        return float("nan"), float("nan")
    k = int(np.nanargmax(mag))
    f = fr.freq_hz
    lo, hi = f[max(k - 1, 0)], f[min(k + 1, f.size - 1)]
    best_f, best = float(f[k]), float(mag[k])
    if hi > lo:
        res = minimize_scalar(
            lambda x: -abs(response_at(model, x)[0, i, j]),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": PEAK_XTOL * hi},
        )
        if np.isfinite(res.fun) and -res.fun > best:
            best_f, best = float(res.x), float(-res.fun)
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
    fr: FrequencyResponse, i: int, j: int, bands: Sequence[Sequence[float]]
) -> tuple[float, float]:
    """``(f_hz, mag_db)`` of the largest estimated magnitude, within the coherent bands if any.

    Parameters
    ----------
    fr : FrequencyResponse
        An estimate from data.
    i, j : int
        Output and input index of the pair.
    bands : sequence of (float, float)
        Coherent frequency ranges in Hz; empty for the whole estimate.

    Returns
    -------
    (float, float)
        Frequency in Hz and magnitude in dB (``nan`` when no magnitude is finite).
    """
    mag = fr.magnitude_db()[:, i, j]
    mask = np.isfinite(mag)
    if bands:
        inside = np.zeros_like(mask)
        for lo, hi in bands:
            inside |= (fr.freq_hz >= lo) & (fr.freq_hz <= hi)
        if np.any(inside & mask):
            mask &= inside
    if not np.any(mask):
        return float("nan"), float("nan")
    k = int(np.flatnonzero(mask)[np.argmax(mag[mask])])
    return float(fr.freq_hz[k]), float(mag[k])
