"""Reading m, k, c off a measured FRF the way the nozzle paper does, with Monte Carlo intervals.

Used by ``extract-params`` when its input is a frf artifact: the static level, the phase
crossing, the peak ratio (and, for acceleration, the mass line), each read on the measured curve.
"""

from __future__ import annotations

import contextlib
import math

import numpy as np

from sysdiag.errors import ConfigError, EstimationError, InputDataError, SysdiagError
from sysdiag.model.delta import Z95
from sysdiag.params.frf_reading import (
    SDOF_NAMES,
    damping_from_peak,
    sdof_values,
    velocity_parameters,
)
from sysdiag.params.result import PhysicalParameters

SI_UNITS = dict(zip(SDOF_NAMES, ("kg", "N/m", "N s/m", "Hz", "", "rad/s", "m/N"), strict=True))
#: Output-unit suffixes of a frf column name that tell the measured quantity.
UNIT_QUANTITY = (("_m_s2", "acceleration"), ("_m_s", "velocity"), ("_m", "displacement"))
CROSSING_DEG = {"displacement": -90.0, "velocity": 0.0, "acceleration": 90.0}
#: A measured frf's static compliance is read below this fraction of fn, its mass line above
#: this multiple of fn (the damping term of the asymptote is below 1e-3 there for zeta < 0.05).
STATIC_FRACTION = 0.3
MASS_LINE_FACTOR = 3.0
#: A frf reading's Monte Carlo interval is dropped when more draws than this fraction fail.
MAX_FAILED_DRAWS = 0.5


def with_path(exc: SysdiagError, path) -> SysdiagError:
    """The same error with the input file named in front."""
    return type(exc)(f"{path}: {exc.message}", hint=exc.hint)


def frf_quantity(fr, ep, cfg, path) -> str:
    """The measured quantity of a frf's output: from the config, else from its unit suffix."""
    col = fr.outputs[ep.output]
    declared = next(
        (
            c.quantity
            for c in cfg.system.outputs
            if c.to_channel("output").column == col and c.quantity != "other"
        ),
        None,
    )
    if declared is None:
        declared = next((q for suffix, q in UNIT_QUANTITY if col.endswith(suffix)), None)
    if ep.quantity and declared and ep.quantity != declared:
        raise InputDataError(
            f"{path}: the frf output '{col}' measures {declared}, but the sdof template was "
            f"asked for {ep.quantity}",
            hint=f"use quantity '{declared}' or a frf of a {ep.quantity} measurement",
        )
    if not (ep.quantity or declared):
        raise InputDataError(
            f"{path}: cannot tell what the frf output '{col}' measures",
            hint="give --quantity displacement|velocity|acceleration",
        )
    return ep.quantity or declared


def frf_band(fr, ep, path) -> tuple[tuple[float, float], str]:
    """The band of a frf and where it came from (see the module docstring)."""
    f = fr.freq_hz
    if ep.band_hz is not None:
        lo, hi = map(float, ep.band_hz)
        if not lo < hi or np.count_nonzero((f >= lo) & (f <= hi)) < 3:
            raise ConfigError(
                f"extract_params.band_hz: [{lo:g}, {hi:g}] Hz must be low < high and hold 3 or "
                f"more of the frf's frequencies ({f[0]:g} to {f[-1]:g} Hz)"
            )
        return (lo, hi), "extract_params.band_hz"
    if fr.coherence is None and fr.multiple_coherence is None:
        return (float(f[0]), float(f[-1])), "whole response: no coherence"
    from sysdiag.frequency import coherent_band

    try:
        runs = coherent_band(fr, ep.coherence_threshold, min_points=ep.coherence_min_points)
    except EstimationError as exc:
        raise with_path(exc, path) from exc
    return (runs[0][0], runs[-1][1]), f"coherent span: coherence > {ep.coherence_threshold:g}"


def _peak(f: np.ndarray, mag: np.ndarray) -> tuple[float, float]:
    k = int(np.clip(np.argmax(mag), 1, mag.size - 2))
    a, b, c = np.polyfit(f[k - 1 : k + 2], np.log(mag[k - 1 : k + 2]), 2)
    if a >= 0:
        return float(f[k]), float(mag[k])
    fp = float(np.clip(-b / (2 * a), f[k - 1], f[k + 1]))
    return fp, float(np.exp(np.polyval([a, b, c], fp)))


def _crossing(f, h, target_deg: float, f_peak: float) -> float:
    ph = np.angle(h * np.exp(-1j * np.deg2rad(target_deg)))
    idx = np.flatnonzero((ph[:-1] > 0) & (ph[1:] <= 0) & (ph[:-1] - ph[1:] < np.pi))
    if idx.size == 0:
        return math.nan
    i = idx[np.argmin(np.abs(f[idx] - f_peak))]
    return float(f[i] + (f[i + 1] - f[i]) * ph[i] / (ph[i] - ph[i + 1]))


def _half_power(f, mag, f_peak: float, g_peak: float) -> tuple[float, float]:
    level = g_peak / math.sqrt(2.0)
    kp = int(np.argmin(np.abs(f - f_peak)))
    below, above = np.flatnonzero(mag[:kp] < level), kp + np.flatnonzero(mag[kp:] < level)
    if below.size == 0 or above.size == 0:
        return math.nan, math.nan
    i, j = below[-1], above[0]
    f1 = f[i] + (f[i + 1] - f[i]) * (level - mag[i]) / (mag[i + 1] - mag[i])
    f2 = f[j - 1] + (f[j] - f[j - 1]) * (mag[j - 1] - level) / (mag[j - 1] - mag[j])
    return float(f1), float(f2)


def read_frf_sdof(f, h, quantity: str, relation: str = "exact") -> tuple[np.ndarray, dict]:
    """The paper's SDOF reading on a measured (sampled) frf.

    The peak is a parabola through the log-magnitude of the three highest lines; the phase
    crossing (-90, 0, +90 degrees for displacement, velocity, acceleration) and the half-power
    points are interpolated linearly. Displacement reads the static compliance as the mean of
    ``|H| |1 - r^2|`` (``r = f / fn``) over the lines below ``STATIC_FRACTION * fn``,
    acceleration the mass line as the mean of ``|H| |r^2 - 1| / r^2`` above ``MASS_LINE_FACTOR
    * fn`` (undamped asymptotes; the end line when none is there); the rest is
    :func:`sysdiag.params.frf_reading.frf_reading`'s.

    Parameters
    ----------
    f : ndarray, shape (n,)
        Frequencies in Hz, increasing.
    h : ndarray of complex, shape (n,)
        The frf of one channel pair.
    quantity, relation : str
        As for :func:`~sysdiag.params.frf_reading.frf_reading`.

    Returns
    -------
    values, readings
        As for :func:`~sysdiag.params.frf_reading.frf_reading`; the readings add the band of
        the static level or mass line (``G0_band_hz``, ``Ginf_band_hz``).
    """
    mag = np.abs(h)
    f_pk, g_pk = _peak(f, mag)
    fn = _crossing(f, h, CROSSING_DEG[quantity], f_pk)
    wn = 2 * math.pi * fn
    read = {"peak_hz": f_pk, "peak_dB": 20 * math.log10(g_pk), "f_phase_crossing_hz": fn}
    read["phase_crossing_deg"] = CROSSING_DEG[quantity]
    with np.errstate(all="ignore"):
        if quantity == "velocity":
            f1, f2 = _half_power(f, mag, f_pk, g_pk)
            read["f_half_power_hz"] = [f1, f2]
            m, k, c, zeta = velocity_parameters(g_pk, f1, f2, wn)
            return sdof_values(m, k, c, fn, zeta, wn), read
        disp = quantity == "displacement"
        sel = f <= STATIC_FRACTION * fn if disp else f >= MASS_LINE_FACTOR * fn
        sel = sel if np.any(sel) else f == (f[0] if disp else f[-1])
        r2 = (f[sel] / fn) ** 2
        g = float(np.mean(mag[sel] * np.abs(1 - r2) / (1 if disp else r2)))
        key = "G0" if disp else "Ginf"
        read[f"{key}_dB"], read[f"{key}_band_hz"] = 20 * math.log10(g), [f[sel][0], f[sel][-1]]
        k = 1 / g if disp else wn**2 / g
        m = k / wn**2
        zeta, c = damping_from_peak(read, g_pk, g, k, m, relation)
    return sdof_values(m, k, c, fn, zeta, wn), read


def _monte_carlo(fr, ep, h, sel, quantity) -> np.ndarray:
    """Readings of ``n_boot`` frfs redrawn from the random-error band (rows of finite draws)."""
    rng = np.random.default_rng(ep.seed)
    s_mag = np.nan_to_num(fr.std_mag[sel, ep.output, ep.input])
    s_ph = np.deg2rad(np.nan_to_num(fr.std_phase[sel, ep.output, ep.input]))
    draws = []
    for _ in range(ep.n_boot):
        mag = np.maximum(np.abs(h) + s_mag * rng.standard_normal(h.size), np.finfo(float).tiny)
        hb = mag * np.exp(1j * (np.angle(h) + s_ph * rng.standard_normal(h.size)))
        with contextlib.suppress(ValueError, ZeroDivisionError, np.linalg.LinAlgError):
            draws.append(read_frf_sdof(fr.freq_hz[sel], hb, quantity, ep.peak_relation)[0])
    arr = np.array(draws).reshape(-1, len(SDOF_NAMES))
    return arr[np.all(np.isfinite(arr), axis=1)]


def frf_sdof_parameters(fr, ep, sel, quantity) -> PhysicalParameters:
    """m, k, c, fn, zeta read off the frf's selected band, with Monte Carlo intervals."""
    h = fr.response[sel, ep.output, ep.input]
    values, readings = read_frf_sdof(fr.freq_hz[sel], h, quantity, ep.peak_relation)
    std, ci, checks = [None] * len(SDOF_NAMES), None, []
    if fr.std_mag is None or fr.std_phase is None:
        checks.append("no random-error band in the frf: intervals not available")
    else:
        arr = _monte_carlo(fr, ep, h, sel, quantity)
        if arr.shape[0] >= (1 - MAX_FAILED_DRAWS) * ep.n_boot:
            std, ci = np.std(arr, axis=0, ddof=1), np.percentile(arr, [2.5, 97.5], axis=0).T
        else:
            checks.append(f"{arr.shape[0]} of {ep.n_boot} Monte Carlo readings succeeded: no ci")
    si = fr.inputs[ep.input].endswith("_N") and any(
        fr.outputs[ep.output].endswith(sfx) and q == quantity for sfx, q in UNIT_QUANTITY
    )
    label = f"frf-reading of the measured frf ({ep.peak_relation} peak relation)"
    out = PhysicalParameters(template="sdof", checks=checks)
    for k, name in enumerate(SDOF_NAMES):
        unit = SI_UNITS[name] if si or name in ("fn_hz", "zeta", "wn_rad_s") else ""
        out.add(name, values[k], unit, std[k], label)
        if ci is not None:
            out.parameters[name]["ci95"] = [float(ci[k, 0]), float(ci[k, 1])]
        if not np.isfinite(values[k]):
            out.checks.append(f"{name} is not finite: the reading failed")
    interval = f"Monte Carlo on the frf's random-error band, {ep.n_boot} draws, 2.5/97.5 %"
    out.info = {
        "quantity": quantity,
        "method": "frf-reading",
        "readings": readings,
        "interval": None if ci is None else interval,
        "z95": Z95,
    }
    return out
