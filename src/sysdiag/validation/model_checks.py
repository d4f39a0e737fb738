"""Checks of the model itself: sampling rate from its poles, stability, minimum phase,
parameter significance and information criteria.

Sampling diagnosis (the rules of thumb of the twin-rotor paper, section 4.2.1)
----------------------------------------------------------------------------
Poles and zeros of a model sampled too fast crowd at ``z = 1`` (its dynamics are far below
Nyquist), those of a model sampled too slowly crowd at the origin. Only the *significant*
poles count: those whose mode carries at least ``SIGNIFICANT_ENERGY`` of the largest mode's
impulse-response energy ``|r_i|^2 / (1 - |p_i|^2)`` (partial fractions of each channel pair;
a pole nearly cancelled by a zero, or a spurious fast pole of an over-parameterised model,
carries almost none), poles at the origin (pure delays) excluded.

The bandwidth is the model's -3 dB frequency: the first frequency where the gain falls
``1/sqrt(2)`` below its value at the lowest frequency the estimation record resolves,
``1 / (N ts)`` (the DC gain when the model does not record ``N``) -- below that frequency the
data say nothing, and a slow, nearly cancelled pole that an output-error fit may leave near
``z = 1`` must not set the bandwidth. When that reference gain is zero or infinite, or the
gain stays above that level up to Nyquist, the bandwidth is the natural frequency
``|ln(p)| / (2 pi ts)`` of the fastest significant pole. With ``ratio = fs / bandwidth`` (the
fastest pair of a MIMO model):

* ``too_slow`` when ``ratio < SLOW_RATIO`` or every significant pole lies within
  ``ORIGIN_RADIUS`` of the origin;
* ``too_fast`` when ``ratio > FAST_RATIO`` or every significant pole lies within
  ``ONE_DISTANCE`` of ``z = 1`` (``|1 - z| ~ 2 pi f / fs`` for a slow pole: ratio ~ 40);
* ``adequate`` otherwise.

A MIMO model is diagnosed from its pairs that matter: a pair whose peak gain times the
input's RMS is below ``NEGLIGIBLE_PAIR`` of the largest such value for the same output is left
out (the data's RMS values come from :func:`sysdiag.validation.validate.validate`).

The recommended rate is ``RATE_PER_BANDWIDTH`` (ten) times the bandwidth; the paper's other
rule, a sample interval of a fifth of the dominant time constant (``1 / omega_n`` of the
slowest significant pole the record resolves), is reported beside it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal

from sysdiag.model.poles import pole_modes
from sysdiag.model.types import Model
from sysdiag.model.zeros import OUTSIDE, UNIT_CIRCLE, UNIT_CIRCLE_SIGMAS, classify_zeros

SIGNIFICANT_ENERGY = 1e-3
#: Channel pairs weighing less than this in their output are left out of the diagnosis.
NEGLIGIBLE_PAIR = 0.05
ORIGIN_EPS = 1e-8
RATE_PER_BANDWIDTH = 10.0
TIME_CONSTANT_FRACTION = 0.2
SLOW_RATIO = 4.0
FAST_RATIO = 40.0
ORIGIN_RADIUS = 0.2
ONE_DISTANCE = 0.15
#: Frequency grid of the -3 dB search: log-spaced from ``GRID_LOW`` x Nyquist up to Nyquist.
GRID_POINTS = 4000
GRID_LOW = 1e-5
HALF_POWER = 1.0 / math.sqrt(2.0)
#: Largest pole radius counted as stable (zeros: :mod:`sysdiag.model.zeros`).
UNIT_RADIUS = 1.0


def _pair_polys(model: Model, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
    """(num, den) in ascending powers of ``z^-1`` (trailing zeros of den = poles at 0 removed)."""
    num, den = model.transfer(i, j)
    num, den = np.asarray(num, float), np.asarray(den, float)
    while den.size > 1 and abs(den[-1]) < ORIGIN_EPS * np.max(np.abs(den)):
        den = den[:-1]
    return num, den


def significant_poles(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """All poles (origin excluded) and the significant ones (see the module docstring)."""
    poles = np.roots(den) if den.size > 1 else np.zeros(0, complex)
    poles = poles[np.abs(poles) > ORIGIN_EPS]
    if poles.size == 0 or not np.any(num):
        return poles, poles
    try:
        with np.errstate(all="ignore"):
            r, p, _ = signal.residuez(num, den)
    except (ValueError, np.linalg.LinAlgError):  # pragma: no cover - degenerate fractions
        return poles, poles
    if not (np.all(np.isfinite(r)) and r.size == p.size):
        return poles, poles
    keep = np.abs(p) > ORIGIN_EPS
    r, p = r[keep], p[keep]
    with np.errstate(divide="ignore"):
        energy = np.where(np.abs(p) < 1.0, np.abs(r) ** 2 / (1.0 - np.abs(p) ** 2), np.inf)
    finite = np.isfinite(energy)
    top = float(np.max(energy[finite])) if np.any(finite) else 0.0
    return poles, p[~finite | (energy >= SIGNIFICANT_ENERGY * top)]


def bandwidth_3db(
    num: np.ndarray, den: np.ndarray, ts: float, f_ref: float | None = None
) -> float | None:
    """First frequency in Hz above ``f_ref`` where the gain drops below ``1/sqrt(2)`` of the
    gain at ``f_ref`` (the DC gain when None), or None (zero or infinite reference gain, or no
    such frequency below Nyquist)."""
    nyq = 0.5 / ts
    if f_ref is None:
        dc_den, dc_num = float(np.sum(den)), float(np.sum(num))
        if abs(dc_den) < 1e-14 * np.max(np.abs(den)) or dc_num == 0.0:
            return None
        ref = abs(dc_num / dc_den)
        f_lo = GRID_LOW * nyq
    else:
        f_lo = min(max(f_ref, GRID_LOW * nyq), nyq)
        ref = float(np.abs(signal.freqz(num, den, worN=[f_lo], fs=1.0 / ts)[1][0]))
    if not (np.isfinite(ref) and ref > 0.0) or f_lo >= nyq:
        return None
    f = np.geomspace(f_lo, nyq, GRID_POINTS)
    _, h = signal.freqz(num, den, worN=f, fs=1.0 / ts)
    below = np.flatnonzero(np.abs(h) < HALF_POWER * ref)
    if below.size == 0:
        return None
    k = int(below[0])
    if k == 0:
        return float(f[0])
    g0, g1 = np.log(np.abs(h[k - 1])), np.log(np.abs(h[k]))
    target = np.log(HALF_POWER * ref)
    w = (g0 - target) / (g0 - g1) if g0 != g1 else 0.0
    return float(np.exp(np.log(f[k - 1]) + w * (np.log(f[k]) - np.log(f[k - 1]))))


def pair_weights(model: Model, u_rms, y_rms) -> np.ndarray:
    """Relative weight of every channel pair in its output: ``peak |G_ij| rms(u_j) / rms(y_i)``
    divided by the largest of the output's pairs, shape ``(ny, nu)``."""
    w = np.zeros((model.n_outputs, model.n_inputs))
    nyq = 0.5 / model.ts
    f = np.geomspace(GRID_LOW * nyq, nyq, GRID_POINTS // 4)
    for i in range(model.n_outputs):
        for j in range(model.n_inputs):
            num, den = _pair_polys(model, i, j)
            with np.errstate(all="ignore"):
                h = signal.freqz(num, den, worN=f, fs=1.0 / model.ts)[1]
            peak = float(np.max(np.abs(h))) if np.all(np.isfinite(h)) else np.inf
            w[i, j] = peak * float(u_rms[j]) / max(float(y_rms[i]), np.finfo(float).tiny)
        top = np.max(w[i])
        w[i] = w[i] / top if top > 0 else 1.0
    return np.where(np.isfinite(w), w, 1.0)


def sampling_diagnosis(model: Model, weights: np.ndarray | None = None) -> dict:
    """Sampling-rate diagnosis from the model's poles and zeros (see the module docstring).

    Parameters
    ----------
    model : Model
        The model.
    weights : ndarray, shape (ny, nu), optional
        :func:`pair_weights`; pairs below ``NEGLIGIBLE_PAIR`` are left out (an input that
        hardly moves an output says nothing about the dynamics, and its estimated poles are
        noise). All pairs count when None.

    Returns
    -------
    dict
        ``diagnosis`` (``"too_fast"``, ``"adequate"``, ``"too_slow"`` or ``"undetermined"``),
        ``reasons``, ``fs_hz``, ``bandwidth_hz``, ``bandwidth_method``, ``ratio``
        (``fs / bandwidth``), ``recommended_fs_hz``, ``recommended_ts_s``,
        ``dominant_time_constant_s``, ``ts_from_time_constant_s``, ``max_pole_distance_from_one``,
        ``max_pole_radius``, ``zeros_near_one``, and ``pairs`` with the same per channel pair.
    """
    ts = model.ts
    fs = 1.0 / ts
    n_est = model.fit.get("n_samples")
    f_ref = 1.0 / (float(n_est) * ts) if isinstance(n_est, int | float) and n_est > 0 else None
    pairs, bws, sig_all = {}, [], []
    for i in range(model.n_outputs):
        for j in range(model.n_inputs):
            num, den = _pair_polys(model, i, j)
            _, sig = significant_poles(num, den)
            bw3 = bandwidth_3db(num, den, ts, f_ref)
            wn_sig = pole_modes(sig, ts).wn_rad_s
            fastest = float(np.max(wn_sig)) / (2 * np.pi) if sig.size else None
            bw, how = (bw3, "-3 dB") if bw3 is not None else (fastest, "fastest pole")
            name = f"{model.outputs[i].name}/{model.inputs[j].name}"
            used = weights is None or weights[i, j] >= NEGLIGIBLE_PAIR
            pairs[name] = {
                "bandwidth_hz": bw,
                "bandwidth_method": how if bw is not None else None,
                "fastest_pole_hz": fastest,
                "significant_poles": [[float(p.real), float(p.imag)] for p in sig],
                "weight": None if weights is None else float(weights[i, j]),
                "used": bool(used),
            }
            if not used:
                continue
            sig_all.extend(sig.tolist())
            if bw is not None:
                bws.append((bw, how))
    sig = np.asarray(sig_all, dtype=complex)
    out: dict = {"fs_hz": fs, "pairs": pairs}
    zeros = _all_zeros(model)
    out["zeros_near_one"] = int(np.sum(np.abs(1.0 - zeros) < ONE_DISTANCE)) if zeros.size else 0
    if not bws:
        out.update(diagnosis="undetermined", reasons=["no bandwidth: the model has no dynamics"])
        return out
    bw, how = max(bws)
    ratio = fs / bw
    dist_one = float(np.max(np.abs(1.0 - sig))) if sig.size else None
    radius = float(np.max(np.abs(sig))) if sig.size else None
    reasons = []
    if ratio < SLOW_RATIO:
        reasons.append(f"fs / bandwidth = {ratio:.3g} < {SLOW_RATIO:g}")
    if radius is not None and radius < ORIGIN_RADIUS:
        reasons.append(f"all significant poles within {ORIGIN_RADIUS:g} of the origin")
    diagnosis = "too_slow" if reasons else "adequate"
    if not reasons:
        if ratio > FAST_RATIO:
            reasons.append(f"fs / bandwidth = {ratio:.3g} > {FAST_RATIO:g}")
        if dist_one is not None and dist_one < ONE_DISTANCE:
            reasons.append(f"all significant poles within {ONE_DISTANCE:g} of z = 1")
        diagnosis = "too_fast" if reasons else "adequate"
    wn = pole_modes(sig, ts).wn_rad_s
    wn = wn[wn >= 2 * np.pi * (f_ref or 0.0)]
    tau = float(1.0 / np.min(wn)) if wn.size and np.min(wn) > 0 else None
    rec = RATE_PER_BANDWIDTH * bw
    out.update(
        diagnosis=diagnosis,
        reasons=reasons,
        bandwidth_hz=bw,
        bandwidth_method=how,
        ratio=ratio,
        recommended_fs_hz=rec,
        recommended_ts_s=1.0 / rec,
        dominant_time_constant_s=tau,
        ts_from_time_constant_s=TIME_CONSTANT_FRACTION * tau if tau is not None else None,
        max_pole_distance_from_one=dist_one,
        max_pole_radius=radius,
    )
    return out


def _all_zeros(model: Model) -> np.ndarray:
    zs = []
    for i in range(model.n_outputs):
        for j in range(model.n_inputs):
            num = np.trim_zeros(np.asarray(model.transfer(i, j)[0], float), "f")
            if num.size > 1:
                zs.extend(np.roots(num).tolist())
    return np.asarray(zs, dtype=complex)


def _all_poles(model: Model) -> np.ndarray:
    ps = []
    for i in range(model.n_outputs):
        for j in range(model.n_inputs):
            den = np.asarray(model.transfer(i, j)[1], float)
            if np.trim_zeros(den, "f").size > 1:
                ps.extend(np.roots(np.trim_zeros(den, "f")).tolist())
    return np.asarray(ps, dtype=complex)


def stability(model: Model) -> dict:
    """Poles of every channel pair (and of the noise model's C and D) inside the unit circle."""
    poles = _all_poles(model)
    radius = float(np.max(np.abs(poles))) if poles.size else 0.0
    noise = []
    if model.poly is not None:
        for b in model.poly:
            for poly in (b.C, b.D):
                if poly.size > 1:
                    noise.extend(np.roots(poly).tolist())
    elif model.ss.K is not None:
        a = model.ss.A - model.ss.K @ model.ss.C
        noise.extend(np.linalg.eigvals(a).tolist())
    noise_radius = float(np.max(np.abs(noise))) if noise else 0.0
    return {
        "max_pole_radius": radius,
        "stable": radius < UNIT_RADIUS,
        "predictor_max_radius": noise_radius,
        "predictor_stable": noise_radius < UNIT_RADIUS,
    }


def minimum_phase(model: Model) -> dict:
    """No zero of any channel pair outside the unit circle beyond its uncertainty.

    A zero is outside when ``|z| - 1`` exceeds ``UNIT_CIRCLE_SIGMAS`` standard deviations of
    its radius (:func:`sysdiag.model.zeros.classify_zeros`); one within them is on the unit
    circle (a sampling or differentiating zero), not a sign of non-minimum phase.

    Returns
    -------
    dict
        ``minimum_phase``, ``max_zero_radius``, ``zeros_outside`` and ``zeros_on_unit_circle``
        (``[re, im]``), ``zeros`` (per pair: each zero's radius, its std and location),
        ``sigmas``, and ``worst``: the zero closest to failing (largest ``(|z| - 1) /
        allowance``) with its ``radius`` and ``limit`` (``1 + allowance``), or None.
    """
    per_pair, every = {}, []
    for i in range(model.n_outputs):
        for j in range(model.n_inputs):
            zs = classify_zeros(model, i, j)
            per_pair[f"{model.outputs[i].name}/{model.inputs[j].name}"] = [z.to_dict() for z in zs]
            every.extend(zs)
    outside = [z for z in every if z.location == OUTSIDE]
    circle = [z for z in every if z.location == UNIT_CIRCLE]
    top = max(every, key=lambda z: z.margin) if every else None
    worst = (
        None
        if top is None
        else {"radius": top.radius, "radius_std": top.radius_std, "limit": 1.0 + top.allowance}
    )
    return {
        "max_zero_radius": max((z.radius for z in every), default=0.0),
        "minimum_phase": not outside,
        "zeros_outside": [_pair(z.zero) for z in outside],
        "zeros_on_unit_circle": [_pair(z.zero) for z in circle],
        "zeros": per_pair,
        "sigmas": UNIT_CIRCLE_SIGMAS,
        "worst": worst,
    }


def _pair(z: complex) -> list[float]:
    return [float(z.real), float(z.imag)]


def parameter_significance(model: Model, ratio: float) -> dict:
    """Parameters whose ``|estimate| / std`` is at most ``ratio`` (not significantly non-zero)."""
    values = model.parameter_vector()
    std = model.standard_errors()
    if values.size == 0 or std is None or std.size != values.size:
        return {"available": False, "insignificant": [], "n_parameters": int(values.size)}
    names = model.parameter_names()
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(std > 0, np.abs(values) / std, np.inf)
    bad = [
        {"name": n, "value": float(v), "std": float(s), "ratio": float(q)}
        for n, v, s, q in zip(names, values, std, r, strict=True)
        if q <= ratio
    ]
    return {
        "available": True,
        "ratio_threshold": ratio,
        "n_parameters": int(values.size),
        "insignificant": bad,
        "min_ratio": float(np.min(r)),
    }


def criteria(model: Model) -> dict:
    """The estimation criteria stored with the model (loss, AIC, AICc, BIC, FPE)."""
    keys = ("n_samples", "n_params", "loss", "aic", "aicc", "bic", "fpe")
    return {k: model.fit.get(k) for k in keys if k in model.fit}
