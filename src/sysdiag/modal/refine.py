"""Refinement of selected modal poles by nonlinear least squares on the FRF (and the merging
of selected modes that a smoothed estimate cannot resolve).

LSCF's linearised equation error is biased for modes that the low orders fit poorly (a weak
mode's damping comes out high until the order is large enough), and the median over the stable
orders inherits that bias. The selected poles are therefore refined on the FRF itself: the
modal model of :mod:`sysdiag.modal.lsfd` (residues and residual terms linear, given the poles)
is fitted in least squares over the band by variable projection, the poles' natural frequencies
and (log) damping ratios being the nonlinear parameters (``scipy.optimize.least_squares``). Each
FRF entry is scaled by its RMS over the band, so that every entry counts alike. With the
estimator's smoothing (:class:`sysdiag.modal.lsfd.Smoothing`) the model is the smoothed one and
the refined poles are free of the estimate's leakage bias.

For white noise of equal level on the (scaled) FRF entries this is the maximum-likelihood fit of
the modal model.
"""

from __future__ import annotations

import numpy as np

from sysdiag.modal.lsfd import DEFAULT_RESIDUALS, Smoothing, modal_basis

#: A refined natural frequency stays within this relative distance of its start (or within the
#: resolution of a smoothed estimate, if wider).
REFINE_FREQ_RANGE = 0.02
#: A refined damping ratio stays within this factor of its start (and below ``max_damping``).
REFINE_DAMPING_FACTOR = 5.0
#: Iteration budget (function evaluations per parameter) of the refinement.
REFINE_MAX_NFEV_PER_PARAM = 50


def mode_pole(fn_hz: float, zeta: float) -> complex:
    """The continuous pole ``-zeta wn + j wn sqrt(1 - zeta^2)`` (``wn = 2 pi fn``)."""
    wn = 2 * np.pi * fn_hz
    return complex(-zeta * wn, wn * np.sqrt(1 - zeta**2))


def merge_unresolved(modes: list[dict], resolution_hz: float) -> list[dict]:
    """One mode for every run of selected modes closer than an estimate's resolution.

    LSCF models the leakage-smoothed shape of one resonance of a well-averaged estimate by
    neighbouring stable poles, and modes closer than the resolution cannot be told apart by the
    estimate anyway.

    Parameters
    ----------
    modes : list of dict
        Selected modes by increasing ``freq_hz``, with ``damping_ratio``, ``lscf_freq_hz``,
        ``lscf_damping_ratio``, ``n_orders``, ``freq_spread_hz`` and ``damping_spread``.
    resolution_hz : float
        The estimate's resolution (:attr:`sysdiag.modal.lsfd.Smoothing.resolution_hz`).

    Returns
    -------
    list of dict
        A run of modes becomes one at their frequencies and damping ratios averaged with their
        stable orders as weights (``merged``: how many), the largest spreads.
    """
    groups: list[list[dict]] = []
    for m in modes:
        if groups and m["freq_hz"] - groups[-1][-1]["freq_hz"] < resolution_hz:
            groups[-1].append(m)
        else:
            groups.append([m])
    out = []
    for g in groups:
        if len(g) == 1:
            out.append(g[0])
            continue
        w = np.array([m["n_orders"] for m in g], dtype=float)
        merged = dict(max(g, key=lambda m: m["n_orders"]))
        for key in ("freq_hz", "damping_ratio", "lscf_freq_hz", "lscf_damping_ratio"):
            merged[key] = float(np.average([m[key] for m in g], weights=w))
        for key in ("freq_spread_hz", "damping_spread"):
            merged[key] = float(max(m[key] for m in g))
        merged["merged"] = len(g)
        out.append(merged)
    return out


def _poles(x: np.ndarray) -> np.ndarray:
    fn, zeta = x[0::2], np.exp(x[1::2])
    wn = 2 * np.pi * fn
    return -zeta * wn + 1j * wn * np.sqrt(1 - zeta**2)


def refine_poles(
    freq_hz: np.ndarray,
    h: np.ndarray,
    poles: np.ndarray,
    residuals: tuple[int, ...] = DEFAULT_RESIDUALS,
    smoothing: Smoothing | None = None,
    max_damping: float = 0.2,
) -> tuple[np.ndarray, bool]:
    """Poles that minimise the least-squares misfit of the modal model to the FRF.

    Parameters
    ----------
    freq_hz : ndarray, shape (n,)
        Frequencies of the band.
    h : ndarray of complex, shape (n, ny, nu)
        The FRF on them.
    poles : ndarray of complex
        Starting poles ``lambda_k`` (``Im > 0``), rad/s.
    residuals : tuple of int, optional
        Powers of the residual terms.
    smoothing : Smoothing, optional
        The estimate's smoothing (fit the smoothed modal model).
    max_damping : float, optional
        Upper bound of a damping ratio.

    Returns
    -------
    (ndarray, bool)
        The refined poles (the starting ones when the fit does not lower the misfit) and
        whether they were refined.
    """
    from scipy.optimize import least_squares

    lam0 = np.asarray(poles, dtype=complex).ravel()
    if lam0.size == 0:
        return lam0, False
    n = freq_hz.size
    rhs = h.reshape(n, -1)
    rhs = rhs / np.sqrt(np.mean(np.abs(rhs) ** 2, axis=0))
    b = np.vstack([rhs.real, rhs.imag])
    evaluator = None if smoothing is None else smoothing.evaluator(freq_hz)

    def misfit(x: np.ndarray) -> np.ndarray:
        basis = modal_basis(freq_hz, _poles(x), residuals, smoothing, evaluator)
        a = np.vstack([basis.real, basis.imag])
        scale = np.linalg.norm(a, axis=0)
        scale[scale == 0] = 1.0
        coef = np.linalg.lstsq(a / scale, b, rcond=None)[0]
        return (b - (a / scale) @ coef).ravel()

    fn0 = np.abs(lam0) / (2 * np.pi)
    zeta0 = np.clip(-lam0.real / np.abs(lam0), 1e-6, max_damping * 0.999)
    x0 = np.column_stack([fn0, np.log(zeta0)]).ravel()
    # A smoothed estimate's modes may start up to a resolution away from the truth.
    df = np.maximum(REFINE_FREQ_RANGE * fn0, 0.0 if smoothing is None else smoothing.resolution_hz)
    z_hi = np.minimum(zeta0 * REFINE_DAMPING_FACTOR, max_damping)
    lo = np.column_stack([fn0 - df, np.log(zeta0 / REFINE_DAMPING_FACTOR)]).ravel()
    hi = np.column_stack([fn0 + df, np.log(z_hi)]).ravel()
    start = misfit(x0)
    with np.errstate(all="ignore"):
        sol = least_squares(
            misfit,
            x0,
            bounds=(lo, np.maximum(hi, x0 + 1e-12)),
            x_scale=np.column_stack([np.maximum(fn0 * zeta0, 1e-12), np.ones_like(fn0)]).ravel(),
            max_nfev=REFINE_MAX_NFEV_PER_PARAM * x0.size,
        )
    if not (np.all(np.isfinite(sol.x)) and np.sum(sol.fun**2) < np.sum(start**2)):
        return lam0, False
    return _poles(sol.x), True
