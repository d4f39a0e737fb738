"""Transfer functions fitted to a measured frequency response (no time data).

Given ``H_k`` at frequencies ``f_k`` (one input, one output), a rational model is fitted in two
steps:

1. **Sanathanan-Koerner iterations** (Sanathanan & Koerner 1963): the linearised error
   ``A(x_k) H_k - B(x_k)`` weighted by ``w_k / |A_prev(x_k)|`` is minimised by linear least
   squares, ``A_prev`` the previous iteration's denominator (1 at first), so the weighting
   tends to that of the true error ``H_k - B/A``. ``x = s / w_max`` (continuous, frequency
   scaled for conditioning) or ``x = z^-1 = exp(-j w ts)`` (discrete OE form
   ``z^-nk B(z^-1) / F(z^-1)``).
2. **Weighted nonlinear least squares** on ``r_k = (G(f_k; theta) - H_k) / sigma_k`` (real and
   imaginary parts) by Levenberg-Marquardt. With the FRF's variance known (``std_mag``, or
   coherence and averages: ``sigma_k = |H_k| sqrt((1 - g^2) / (2 n_d g^2))``, Bendat & Piersol's
   random error, the real and imaginary errors then each of that standard deviation) this is
   the maximum-likelihood estimate for Gaussian errors and the covariance is ``(J^T J)^-1``;
   otherwise (uniform or relative weights) ``s^2 (J^T J)^-1`` with ``s^2 = sum r^2 / (2K - d)``.

A continuous model is compared with the FRF as ``G(j w)`` or, for an FRF of sampled data or of
a discrete model (``identify.frf.domain``), as its exact discretisation's ``G_d(e^(j w ts))``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import optimize

from sysdiag.data import Channel
from sysdiag.errors import EstimationError, InputDataError
from sysdiag.frequency.response import FrequencyResponse
from sysdiag.identify.config import IdentifyConfig
from sysdiag.model.continuous import ContinuousModel
from sysdiag.model.types import Model, PolyBlock

#: Structures an FRF can be fitted with.
FRF_STRUCTURES = ("tf", "oe", "greybox")
#: Tolerances of the nonlinear step.
NLS_TOL = 1e-12
#: Coherence below this is treated as this (the random error is unbounded at zero).
MIN_COHERENCE = 1e-6


def fit_frf(
    fr: FrequencyResponse,
    cfg: IdentifyConfig,
    inputs: list[Channel],
    outputs: list[Channel],
    ts: float | None = None,
) -> Model:
    """Fit the configured structure to a frequency response.

    Parameters
    ----------
    fr : FrequencyResponse
        One input, one output.
    cfg : IdentifyConfig
        ``structure`` (``tf``: ``np``, ``nz``, ``hold``; ``oe``: ``nb``, ``nf``, ``nk``;
        ``greybox``: ``model``) and ``frf`` (band, weighting, SK iterations, domain).
    inputs, outputs : list of Channel
        The model's channels.
    ts : float, optional
        Sample time of the model (default the FRF's).

    Returns
    -------
    Model
        ``info["method"]`` ``"frf-sk+nls"``; ``fit`` holds the FRF fit in percent.

    Raises
    ------
    InputDataError
        Not one pair, another structure, no sample time, too few frequencies in the band.
    """
    if fr.n_inputs != 1 or fr.n_outputs != 1:
        raise InputDataError(
            f"an FRF fit takes one channel pair, this FRF has {fr.n_outputs} x {fr.n_inputs}"
        )
    if cfg.structure not in FRF_STRUCTURES:
        raise InputDataError(
            f"identify from an FRF fits structure tf, oe or greybox, not {cfg.structure!r}",
            hint="e.g. identify frf.csv --structure tf --np 2 --nz 2",
        )
    ts = ts or fr.ts
    if ts is None or not ts > 0:
        raise InputDataError(
            "the FRF records no sample time: give system.ts for the model's discretisation"
        )
    fc = cfg.frf
    freq = np.asarray(fr.freq_hz, dtype=float)
    h = np.asarray(fr.response[:, 0, 0], dtype=complex)
    keep = np.isfinite(h) & (freq > 0)
    if fc.fmin is not None:
        keep &= freq >= fc.fmin
    if fc.fmax is not None:
        keep &= freq <= fc.fmax
    sigma, weighting = frf_sigma(fr, fc.weighting)
    keep &= np.isfinite(sigma) & (sigma > 0)
    if cfg.structure == "oe" or _sampled(fr, fc.domain):
        keep &= freq <= 0.5 / ts  # a discrete response is periodic beyond Nyquist
    freq, h, sigma = freq[keep], h[keep], sigma[keep]
    if cfg.structure == "tf":
        model_fn, theta0, names, units, cm_args = _tf_setup(cfg, freq, h, sigma, fc, ts, fr)
    elif cfg.structure == "oe":
        model_fn, theta0, names, units, cm_args = _oe_setup(cfg, freq, h, sigma, fc, ts)
    else:
        model_fn, theta0, names, units, cm_args = _greybox_setup(cfg, freq, h, fr, ts)
    if 2 * freq.size <= theta0.size:
        raise InputDataError(
            f"the FRF has {freq.size} frequencies in the band, too few for {theta0.size} parameters"
        )

    def resid(theta):
        with np.errstate(all="ignore"):
            r = (model_fn(theta) - h) / sigma
        out = np.concatenate([r.real, r.imag])
        return np.where(np.isfinite(out), out, 1e150)

    bounds = cm_args.pop("bounds", None)
    kwargs = {"method": "lm"} if bounds is None else {"method": "trf", "bounds": bounds}
    sol = optimize.least_squares(
        resid,
        theta0,
        jac="3-point",
        x_scale=np.maximum(np.abs(theta0), 1e-12),
        ftol=NLS_TOL,
        xtol=NLS_TOL,
        gtol=NLS_TOL,
        max_nfev=200 * (theta0.size + 1),
        **kwargs,
    )
    theta = sol.x
    dof = max(sol.fun.size - theta.size, 1)
    chi2 = float(sol.fun @ sol.fun)
    s2 = 1.0 if weighting == "variance" else chi2 / dof
    cov = _inverse(sol.jac) * s2
    fit = _frf_fit_summary(h, model_fn(theta), chi2, dof, freq.size, theta.size, weighting)
    info = {
        "method": "frf-sk+nls",
        "weighting": weighting,
        "band_hz": [float(freq[0]), float(freq[-1])],
        "n_frequencies": int(freq.size),
        "sk_iterations": cm_args.pop("sk_iterations", None),
        "iterations": int(sol.nfev),
        "converged": bool(sol.status > 0),
        "stop_reason": str(sol.message),
        "covariance": "(J^T J)^-1 (known FRF variance)"
        if weighting == "variance"
        else "s^2 (J^T J)^-1, s^2 = sum r^2 / (2K - d)",
        "frf_method": fr.method,
    }
    if cfg.structure == "oe":
        nb, nk = cm_args["nb"], cm_args["nk"]
        block = PolyBlock([1.0], [theta[:nb]], [1.0], [1.0], [np.r_[1.0, theta[nb:]]], [nk])
        model = Model(
            structure="oe",
            ts=float(ts),
            inputs=inputs,
            outputs=outputs,
            poly=[block],
            covariance=cov,
            fit=fit,
            info=info,
        )
    else:
        cm = ContinuousModel(names=names, values=theta, covariance=cov, units=units, **cm_args)
        disc = cm.discretize(float(ts))
        model = Model(
            structure=cfg.structure,
            ts=float(ts),
            inputs=inputs,
            outputs=outputs,
            poly=disc if isinstance(disc, list) else None,
            ss=None if isinstance(disc, list) else disc,
            covariance=cm.discrete_covariance(float(ts)),
            fit=fit,
            info=info,
            continuous=cm,
        )
        info["domain"] = "sampled" if _sampled(fr, fc.domain) else "continuous"
        info["poles_s"] = [[float(p.real), float(p.imag)] for p in _cm_poles(cm)]
    return model


def frf_sigma(fr: FrequencyResponse, weighting: str) -> tuple[np.ndarray, str]:
    """Per-frequency standard deviation of the real and imaginary errors and the weighting
    used (module docstring)."""
    h = np.asarray(fr.response[:, 0, 0], dtype=complex)
    known = None
    if fr.std_mag is not None and np.any(np.isfinite(fr.std_mag[:, 0, 0])):
        known = np.asarray(fr.std_mag[:, 0, 0], dtype=float)
    elif fr.coherence is not None and fr.n_averages:
        g2 = np.clip(np.asarray(fr.coherence[:, 0, 0], dtype=float), MIN_COHERENCE, 1.0)
        known = np.abs(h) * np.sqrt((1 - g2) / (2 * float(fr.n_averages) * g2))
    if weighting == "auto":
        weighting = "variance" if known is not None else "relative"
    if weighting == "variance":
        if known is None:
            raise InputDataError(
                "identify.frf.weighting variance: the FRF has neither std_mag nor coherence "
                "with averages",
                hint="use weighting relative or uniform",
            )
        return known, weighting
    if weighting == "relative":
        return np.abs(h), weighting
    return np.ones(h.size), weighting


def _sampled(fr: FrequencyResponse, domain: str) -> bool:
    if domain == "auto":
        return fr.ts is not None
    return domain == "sampled"


def _inverse(jac: np.ndarray) -> np.ndarray:
    _, s, vt = np.linalg.svd(np.asarray(jac, dtype=float), full_matrices=False)
    s_inv = np.where(s > s[0] * 1e-13, 1.0 / s, 0.0)
    return (vt.T * s_inv**2) @ vt


def _frf_fit_summary(h, g, chi2, dof, k, d, weighting) -> dict:
    err = np.linalg.norm(g - h)
    ref = np.linalg.norm(h - h.mean())
    pct = float(100.0 * (1.0 - err / ref)) if ref > 0 else None
    return {
        "fit_percent": [pct],
        "fit_percent_basis": "frf",
        "loss": float(np.mean(np.abs(g - h) ** 2)),
        "chi2": chi2,
        "chi2_per_dof": chi2 / dof,
        "n_frequencies": int(k),
        "n_params": int(d),
        "weighting": weighting,
    }


def _cm_poles(cm: ContinuousModel) -> np.ndarray:
    if cm.is_state_space:
        return np.linalg.eigvals(cm.matrices()[0])
    return np.roots(cm.tf()[1])


# --- Sanathanan-Koerner -------------------------------------------------------------------------


def sanathanan_koerner(x, h, sigma, num_powers, den_powers, iterations: int):
    """SK iterations for ``H ~ sum b_j x^p_j / (x^P_0 + sum a_i x^p_i)``.

    Parameters
    ----------
    x : ndarray of complex
        The basis variable at each frequency.
    h, sigma : ndarray
        Response and its weights' standard deviation.
    num_powers : list of int
        Powers of the numerator's coefficients.
    den_powers : list of int
        Powers of the denominator: the first is the fixed (coefficient 1) term, the rest free.
    iterations : int

    Returns
    -------
    (ndarray, ndarray, int)
        Free denominator coefficients, numerator coefficients, iterations done.
    """
    lead = x ** den_powers[0]
    den_cols = np.column_stack([x**p for p in den_powers[1:]]) if len(den_powers) > 1 else None
    num_cols = np.column_stack([x**p for p in num_powers])
    a = np.zeros(len(den_powers) - 1)
    b = np.zeros(len(num_powers))
    prev = np.ones_like(h)
    it = 0
    for it in range(1, iterations + 1):  # noqa: B007 - the count is returned
        w = 1.0 / (sigma * np.abs(prev))
        cols = [num_cols] if den_cols is None else [-den_cols * h[:, None], num_cols]
        m = np.hstack(cols) * w[:, None]
        rhs = lead * h * w
        big = np.vstack([m.real, m.imag])
        sol = np.linalg.lstsq(big, np.concatenate([rhs.real, rhs.imag]), rcond=None)[0]
        a_new, b_new = sol[: len(a)], sol[len(a) :]
        change = np.max(np.abs(np.r_[a_new - a, b_new - b])) / max(np.max(np.abs(sol)), 1e-300)
        a, b = a_new, b_new
        prev = lead + (den_cols @ a if den_cols is not None else 0.0)
        if change < 1e-10:
            break
    return a, b, it


def _tf_setup(cfg, freq, h, sigma, fc, ts, fr):
    if cfg.np is None or cfg.np < 1:
        raise InputDataError("structure tf needs the number of poles: identify.np (--np) >= 1")
    n, m = int(cfg.np), int(cfg.nz or 0)
    if m > n:
        raise InputDataError(f"identify.nz ({m}) must not exceed identify.np ({n})")
    if cfg.delay:
        raise InputDataError("identify.delay is not estimated from an FRF (time data only)")
    wmax = 2 * math.pi * float(np.max(freq))
    x = 2j * math.pi * freq / wmax
    a, b, it = sanathanan_koerner(
        x, h, sigma, list(range(m, -1, -1)), list(range(n, -1, -1)), fc.sk_iterations
    )
    # back from s / wmax to s
    a = a * wmax ** np.arange(1, n + 1)
    b = b * wmax ** (n - m + np.arange(m + 1))
    theta0 = np.r_[a, b]
    proto = ContinuousModel(
        kind="tf", hold=cfg.hold, names=[""] * theta0.size, values=theta0, n_poles=n, n_zeros=m
    )
    sampled = _sampled(fr, fc.domain)
    zinv = np.exp(-2j * math.pi * freq * ts)

    def model_fn(theta):
        if not sampled:
            return proto.response(freq, theta)[:, 0, 0]
        block = proto.discretize(ts, theta)[0]
        num, den = block.transfer(0)
        return np.polyval(num[::-1], zinv) / np.polyval(den[::-1], zinv)

    names = [f"a{i}" for i in range(1, n + 1)] + [f"b{j}" for j in range(m + 1)]
    units = [f"s^-{i}" for i in range(1, n + 1)] + [""] * (m + 1)
    return (
        model_fn,
        theta0,
        names,
        units,
        {"kind": "tf", "hold": cfg.hold, "n_poles": n, "n_zeros": m, "sk_iterations": it},
    )


def _oe_setup(cfg, freq, h, sigma, fc, ts):
    nb = cfg.nb if isinstance(cfg.nb, int) else None
    nf = cfg.nf if isinstance(cfg.nf, int) else None
    nk = cfg.nk if isinstance(cfg.nk, int) else (1 if cfg.nk is None else None)
    if nb is None or nf is None or nk is None:
        raise InputDataError("structure oe from an FRF needs one integer each of nb, nf (and nk)")
    zinv = np.exp(-2j * math.pi * freq * ts)
    f, b, it = sanathanan_koerner(
        zinv, h, sigma, [nk + j for j in range(nb)], list(range(0, nf + 1)), fc.sk_iterations
    )
    theta0 = np.r_[b, f]

    def model_fn(theta):
        bb, ff = theta[:nb], np.r_[1.0, theta[nb:]]
        return zinv**nk * np.polyval(bb[::-1], zinv) / np.polyval(ff[::-1], zinv)

    return model_fn, theta0, None, None, {"nb": nb, "nf": nf, "nk": nk, "sk_iterations": it}


def _greybox_setup(cfg, freq, h, fr, ts):
    from sysdiag.model.greybox import GreyboxModel

    if cfg.model is None:
        raise InputDataError("structure greybox needs an identify.model block")
    gb = GreyboxModel.from_config(cfg.model)
    theta0 = gb.initial()
    proto = gb.continuous(theta0, cfg.hold)
    sampled = _sampled(fr, cfg.frf.domain)
    zinv = np.exp(-2j * math.pi * freq * ts)
    if gb.n_inputs != 1 or gb.n_outputs != 1:
        raise InputDataError("a grey-box model fitted to an FRF must have one input and one output")

    def model_fn(theta):
        if not sampled:
            return proto.response(freq, theta)[:, 0, 0]
        from sysdiag.model.statespace import state_space_response

        disc = proto.discretize(ts, theta)
        if isinstance(disc, list):
            num, den = disc[0].transfer(0)
            return np.polyval(num[::-1], zinv) / np.polyval(den[::-1], zinv)
        return state_space_response(disc.A, disc.B, disc.C, disc.D, 1.0 / zinv)[:, 0, 0]

    lo, hi = gb.bounds()
    args = {"kind": "greybox", "hold": cfg.hold, "spec": gb.spec}
    if np.any(np.isfinite(lo)) or np.any(np.isfinite(hi)):
        args["bounds"] = (lo, hi)
    if not np.all(np.isfinite(theta0)):
        raise EstimationError("grey-box initial values are not finite")
    return model_fn, theta0, gb.free_names, gb.free_units, args
