"""Reading m, k, c off a measured FRF the way the nozzle paper does, with Monte Carlo intervals.

Used by ``extract-params`` when its input is a frf artifact: the static level (or, for
acceleration, the mass line) read on the measured lines, the phase crossing and the peak ratio
(velocity: the peak and the half-power points) read on the SDOF curve fitted to the lines around
the peak through a model of the estimator, which removes the grid's, the hold's and the leakage's
bias (:mod:`sysdiag.params.resonance_fit`). The intervals are the 2.5 / 97.5 % points of the
readings of curves and levels drawn from their random error.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from sysdiag.errors import ConfigError, EstimationError, InputDataError, SysdiagError
from sysdiag.model.delta import Z95
from sysdiag.params.frf_reading import (
    SDOF_NAMES,
    damping_from_peak,
    sdof_values,
    velocity_parameters,
)
from sysdiag.params.resonance_fit import (
    EXACT_LINES,
    QUANTITY_POWER,
    ZETA_BOUNDS,
    LagWindow,
    estimator_lag_window,
    fit_resonance,
    sdof_curve,
    sdof_peak,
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
#: Bands that are the random error of independent estimates per line.
RANDOM_BANDS = ("random_error", "periodic")
#: The few-average factor of a Welch level's variance is held at its value below this n_d.
MIN_LEVEL_AVERAGES = 1.5
#: BLAS threads of the reading: its products are small, and threads only contend on a busy host.
BLAS_THREADS = 1
#: The smallest starting damping ratio of the resonance fit.
MIN_GUESS_ZETA = 1e-3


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
        if lo < hi:  # an open or wide band is the part of it that the frf covers
            lo, hi = max(lo, float(f[0])), min(hi, float(f[-1]))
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


@dataclass(frozen=True)
class FrfSource:
    """How a frf was measured: the std of ``|H|`` per line (None: no band), the sample time, a
    zero-order-held input, the estimator's lag window (:mod:`sysdiag.params.resonance_fit`),
    its effective number of averages, and the replicates (and seed) of a Welch estimate's
    simulated errors (:mod:`sysdiag.params.welch_errors`; 0: first-order errors)."""

    std: np.ndarray | None = None
    ts: float | None = None
    hold: bool = False
    window: LagWindow = EXACT_LINES
    n_averages: float | None = None
    replicates: int = 0
    seed: int = 0


def _guess(f, h, quantity: str) -> tuple[float, float, float]:
    """``(f_peak, fn, zeta)`` from the raw lines: parabolic peak, interpolated crossing and
    half-power bandwidth (the fit's starting point and line selection)."""
    mag = np.abs(h)
    f_pk, g_pk = _peak(f, mag)
    fn = _crossing(f, h, CROSSING_DEG[quantity], f_pk)
    fn = fn if np.isfinite(fn) and f[0] <= fn <= f[-1] else f_pk
    f1, f2 = _half_power(f, mag, f_pk, g_pk)
    spacing = float(np.median(np.diff(f))) if f.size > 1 else f_pk
    zeta = (f2 - f1) / (2 * fn) if np.isfinite(f2 - f1) else math.nan
    zeta = zeta if np.isfinite(zeta) and zeta > 0 else MIN_GUESS_ZETA
    return f_pk, fn, float(np.clip(max(zeta, spacing / (4 * fn)), MIN_GUESS_ZETA, 0.5))


def _level(f, mag, theta, quantity: str, source: FrfSource):
    """The static level (displacement) or mass line (acceleration) read off the lines below
    ``STATIC_FRACTION * fn`` or above ``MASS_LINE_FACTOR * fn`` (the end line when none is
    there), each divided by the fitted curve's shape with unit asymptote (hold included)."""
    fn = theta[1]
    disp = quantity == "displacement"
    sel = f <= STATIC_FRACTION * fn if disp else f >= MASS_LINE_FACTOR * fn
    sel = sel if np.any(sel) else f == (f[0] if disp else f[-1])
    shape = _shape(f[sel], theta, quantity, source)
    return float(np.mean(mag[sel] / shape)), sel, shape


def _shape(f, theta, quantity: str, source: FrfSource) -> np.ndarray:
    p = QUANTITY_POWER[quantity]
    unit = 1.0 if p == 2 else (2 * math.pi * theta[1]) ** 2
    return np.abs(
        sdof_curve((unit, *theta[1:]), f, p, source.ts or 1.0, source.hold and bool(source.ts))
    )


def _values(theta, g_ref: float, quantity: str, relation: str, read: dict | None = None):
    """``SDOF_NAMES`` values from the fitted curve ``theta`` and the level ``g_ref``."""
    fn = float(theta[1])
    wn = 2 * math.pi * fn
    f_pk, g_pk = sdof_peak(theta, quantity)
    read = {} if read is None else read
    read.update(peak_hz=f_pk, peak_dB=20 * math.log10(g_pk), f_phase_crossing_hz=fn)
    with np.errstate(all="ignore"):
        if quantity == "velocity":
            zeta = float(theta[2])
            f1, f2 = fn * (math.sqrt(1 + zeta**2) - zeta), fn * (math.sqrt(1 + zeta**2) + zeta)
            read["f_half_power_hz"] = [f1, f2]
            m, k, c, zeta = velocity_parameters(g_pk, f1, f2, wn)
            return sdof_values(m, k, c, fn, zeta, wn)
        k = 1 / g_ref if quantity == "displacement" else wn**2 / g_ref
        m = k / wn**2
        zeta, c = damping_from_peak(read, g_pk, g_ref, k, m, relation)
    return sdof_values(m, k, c, fn, zeta, wn)


def _read(f, h, quantity: str, relation: str, source: FrfSource):
    """The reading and what its intervals need: ``(values, readings, fit, level)``."""
    guess = _guess(f, h, quantity)
    ts = source.ts or 0.0
    window = source.window if ts > 0 else EXACT_LINES
    hold = source.hold and ts > 0
    try:
        fit = fit_resonance(
            f, h, source.std, quantity, ts or 1.0, hold, window, guess, source.replicates,
            source.seed,
        )  # fmt: skip
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise EstimationError(
            f"the SDOF curve could not be fitted to the lines around the peak at "
            f"{guess[0]:.4g} Hz ({exc})",
            hint="check the frf's band (extract_params.band_hz) and its coherence",
        ) from exc
    mag = np.abs(h)
    read = {
        "phase_crossing_deg": CROSSING_DEG[quantity],
        "lines": {"peak_hz": guess[0], "f_phase_crossing_hz": guess[1]},
    }
    level = None
    if quantity != "velocity":
        g_ref, sel, shape = _level(f, mag, fit.theta, quantity, source)
        key = "G0" if quantity == "displacement" else "Ginf"
        read[f"{key}_dB"], read[f"{key}_band_hz"] = 20 * math.log10(g_ref), [f[sel][0], f[sel][-1]]
        level = (g_ref, sel, shape)
    values = _values(fit.theta, level[0] if level else math.nan, quantity, relation, read)
    read["resonance_fit"] = {
        "band_hz": [float(f[fit.lines[0]]), float(f[fit.lines[-1]])],
        "lines": int(fit.lines.size),
        "fn_hz": float(fit.theta[1]),
        "zeta": float(fit.theta[2]),
        "chi2_over_reference_median": fit.chi2_red,
        "covariance_widened": fit.widened,
        "estimator": window.label,
        "hold": "zero-order hold removed" if fit.model.hold else "no hold",
    }
    return values, read, fit, level


def read_frf_sdof(
    f, h, quantity: str, relation: str = "exact", source: FrfSource | None = None
) -> tuple[np.ndarray, dict]:
    """The paper's SDOF reading on a measured (sampled) frf.

    The resonance -- the phase crossing (-90, 0, +90 degrees for displacement, velocity,
    acceleration), the peak and the half-power points -- is read on the SDOF curve fitted to
    the lines around the peak through a model of the estimator (hold and leakage removed,
    :mod:`sysdiag.params.resonance_fit`). Displacement reads the static compliance as the mean
    of ``|H| / |S|`` over the lines below ``STATIC_FRACTION * fn``, acceleration the mass line
    over the lines above ``MASS_LINE_FACTOR * fn`` (the end line when none is there), with
    ``S`` the fitted curve's shape of unit asymptote; the rest is
    :func:`sysdiag.params.frf_reading.frf_reading`'s.

    Parameters
    ----------
    f : ndarray, shape (n,)
        Frequencies in Hz, increasing.
    h : ndarray of complex, shape (n,)
        The frf of one channel pair.
    quantity, relation : str
        As for :func:`~sysdiag.params.frf_reading.frf_reading`.
    source : FrfSource, optional
        How the frf was measured (default: exact lines, no hold, relative weights).

    Returns
    -------
    values, readings
        As for :func:`~sysdiag.params.frf_reading.frf_reading`; the readings add the band of
        the static level or mass line (``G0_band_hz``, ``Ginf_band_hz``), the raw readings on
        the lines (``lines``) and the fit (``resonance_fit``).
    """
    values, read, _, _ = _read(f, h, quantity, relation, source or FrfSource())
    return values, read


def _level_std(level, source: FrfSource) -> float:
    """Standard error of the level: the mean of ``|H| / |S|`` over its lines, whose errors
    are correlated ``line_corr`` apart (Welch). A Welch band's variances are low by ``(n_d - 1)
    / n_d`` with few averages (the residual of ``n_d`` averages after one coefficient per
    line; on the nozzle's mass line with 2.9 averages the spread of m is 1.25 times the
    band's)."""
    _, sel, shape = level
    v = source.std[sel] / shape
    v = v[np.isfinite(v)]
    if v.size == 0:
        return math.inf
    factor = 1.0
    if source.window.errors == "welch":
        factor = 1 + 2 * float(np.sum(source.window.line_corr[1:]))
        n_d = max(float(source.n_averages or 0.0), MIN_LEVEL_AVERAGES)
        factor *= n_d / (n_d - 1.0)
    return math.sqrt(np.sum(v**2) * factor) / v.size


def _monte_carlo(fit, level, f, mag, source, quantity, relation, n_draws, seed) -> np.ndarray:
    """Readings of ``n_draws`` curves drawn from the fit's covariance and levels drawn from
    their random error (rows of finite draws)."""
    rng = np.random.default_rng(seed)
    thetas = rng.multivariate_normal(fit.theta, fit.cov, size=n_draws, method="eigh")
    level_std = 0.0 if level is None else _level_std(level, source)
    draws = []
    for th in thetas:
        if not (th[1] > 0 and ZETA_BOUNDS[0] <= th[2] < 1):
            continue
        g_ref = math.nan
        if level is not None:
            g_ref = float(np.mean(mag[level[1]] / _shape(f[level[1]], th, quantity, source)))
            g_ref += level_std * rng.standard_normal()
        draws.append(_values(th, g_ref, quantity, relation))
    arr = np.array(draws).reshape(-1, len(SDOF_NAMES))
    return arr[np.all(np.isfinite(arr), axis=1)]


def frf_source(fr, ep, sel) -> tuple[FrfSource, list[str]]:
    """How the frf was measured (:class:`FrfSource`) and the checks that this raises.

    The input hold is ``extract_params.zoh_inputs`` when set, else the frf's record of its
    datasets (``info["zoh_inputs"]``, written by ``bode``: yes for simulated datasets), else yes
    for a model's response and no otherwise. A model response's band is not a random error of
    independent lines (all of it comes from the model's covariance): it gives no interval.
    """
    checks = []
    hold = ep.zoh_inputs
    if hold is None:
        hold = fr.info.get("zoh_inputs")
    if hold is None:
        hold = fr.method == "model"
        if fr.method != "model":
            checks.append(
                "the frf does not say whether its input was held (zero-order hold): none assumed"
                " (set extract_params.zoh_inputs)"
            )
    std = None
    if fr.std_mag is not None and fr.band_method in RANDOM_BANDS:
        std = np.nan_to_num(fr.std_mag[sel, ep.output, ep.input], nan=np.inf)
    elif fr.std_mag is None:
        checks.append("no random-error band in the frf: intervals not available")
    else:
        checks.append(
            f"the frf's {fr.band_method} band is a model's, correlated over frequency: no "
            "interval from it (extract-params on the model gives the delta-method interval)"
        )
    window = estimator_lag_window(fr)
    if fr.method in ("h2", "hv"):
        checks.append(f"leakage of the {fr.method} estimate is modelled as that of H1")
    return FrfSource(std, fr.ts, bool(hold), window, fr.n_averages, ep.n_boot, ep.seed), checks


def frf_sdof_parameters(fr, ep, sel, quantity) -> PhysicalParameters:
    """m, k, c, fn, zeta read off the frf's selected band, with Monte Carlo intervals."""
    h = fr.response[sel, ep.output, ep.input]
    f = fr.freq_hz[sel]
    source, checks = frf_source(fr, ep, sel)
    with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):  # small products only
        values, readings, fit, level = _read(f, h, quantity, ep.peak_relation, source)
        arr = None
        if source.std is not None and fit.cov is not None:
            arr = _monte_carlo(
                fit, level, f, np.abs(h), source, quantity, ep.peak_relation, ep.n_boot, ep.seed
            )
    std, ci = [None] * len(SDOF_NAMES), None
    if arr is not None:
        if arr.shape[0] >= (1 - MAX_FAILED_DRAWS) * ep.n_boot:
            std, ci = np.std(arr, axis=0, ddof=1), np.percentile(arr, [2.5, 97.5], axis=0).T
        else:
            checks.append(f"{arr.shape[0]} of {ep.n_boot} Monte Carlo readings succeeded: no ci")
    if fit.widened:
        checks.append(
            f"the SDOF curve misses the lines near the peak beyond their random error (chi-square"
            f" {fit.chi2_red:.3g} times its median): intervals widened by its square root"
        )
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
    interval = (
        f"Monte Carlo, {ep.n_boot} draws, 2.5/97.5 %: the resonance fit's covariance (the "
        "frf's random-error band, the window's line correlation) and the level's random error"
    )
    out.info = {
        "quantity": quantity,
        "method": "frf-reading",
        "readings": readings,
        "interval": None if ci is None else interval,
        "z95": Z95,
    }
    return out
