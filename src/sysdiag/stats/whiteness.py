"""Whiteness of residuals: the sample autocorrelation and the Ljung-Box portmanteau test.

Autocorrelation
---------------
``r(k) = sum_t x(t) x(t-k) / sum_t x(t)^2``, ``k = 1..M``, of the signal minus its mean: sums
over the samples where both factors exist, divided by the full sum (the biased estimate, as
MATLAB's ``resid`` computes it). For white noise each ``r(k)`` is about normal with mean 0 and
variance ``(N - k) / (N (N + 2))``, independent over lags.

Ljung-Box
---------
``Q = sum_k r(k)^2 / var0(k)``, which for one record of ``N`` samples is the familiar
``Q = N (N + 2) sum_k r(k)^2 / (N - k)``. Several records (each one's products never cross into
another) are pooled as ``r = sum_d N_d r_d / N`` with ``N = sum_d N_d``; then
``var0(k) = sum_d (N_d / N)^2 (N_d - k) / (N_d (N_d + 2))``. Under whiteness ``Q`` is
``chi^2(M - n_params)``.

Degrees of freedom. ``n_params`` is the number of parameters fitted to the very residuals that
are tested and that shape their autocorrelation: the noise model's (Ljung and Box 1978, for the
residuals of an ARMA(p, q) fit ``M - p - q``). Fitting them makes the residuals whiter than
white noise at the low lags, so ``chi^2(M)`` would make the test too lenient; model validation
subtracts them. Residuals of a model fitted to *other* data (fault diagnosis against a
baseline) have had nothing fitted to them, and keep all ``M`` degrees of freedom.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import stats


def autocorrelation(x: np.ndarray, max_lag: int) -> np.ndarray:
    """Normalised autocorrelation ``r(1..M)`` of a demeaned signal (biased estimate).

    Parameters
    ----------
    x : ndarray, shape (n,)
        The signal (its mean is removed here).
    max_lag : int
        ``M``.

    Returns
    -------
    ndarray, shape (max_lag,)
        ``r(k)`` at index ``k - 1``; 0 at lags ``k >= n`` and for a constant signal.
    """
    x = x - x.mean()
    den = float(x @ x)
    out = np.zeros(max_lag)
    if den <= 0.0:
        return out
    for k in range(1, min(max_lag, x.size - 1) + 1):
        out[k - 1] = float(x[k:] @ x[:-k]) / den
    return out


def null_variance(n_samples: int | Sequence[int], max_lag: int) -> np.ndarray:
    """Variance of the pooled ``r(k)``, ``k = 1..M``, of white noise (see the module docstring).

    Parameters
    ----------
    n_samples : int or sequence of int
        The length of each pooled record.
    max_lag : int
        ``M``.

    Returns
    -------
    ndarray, shape (max_lag,)
    """
    ns = [int(n_samples)] if np.isscalar(n_samples) else [int(n) for n in n_samples]
    n_tot = float(sum(ns))
    k = np.arange(1, max_lag + 1)
    var = np.zeros(max_lag)
    for n in ns:
        var += (n / n_tot) ** 2 * np.maximum(n - k, 1) / (n * (n + 2.0))
    return var


@dataclass(frozen=True)
class LjungBox:
    """Outcome of :func:`ljung_box` (arrays when several signals were tested at once).

    Attributes
    ----------
    statistic : float or ndarray
        ``Q``.
    dof : int
        Degrees of freedom ``max(M - n_params, 1)``.
    p_value : float or ndarray
        ``P(chi^2(dof) >= Q)``.
    threshold : float or None
        The ``1 - alpha`` quantile of ``chi^2(dof)`` (None without ``alpha``).
    """

    statistic: float | np.ndarray
    dof: int
    p_value: float | np.ndarray
    threshold: float | None


def ljung_box(
    acf: np.ndarray,
    n_samples: int | Sequence[int],
    n_params: int = 0,
    alpha: float | None = None,
) -> LjungBox:
    """Ljung-Box test of autocorrelations against ``chi^2(M - n_params)``.

    Parameters
    ----------
    acf : ndarray, shape (M,) or (n_signals, M)
        Autocorrelation at lags ``1..M`` (:func:`autocorrelation`, pooled over records as in the
        module docstring), one row per signal.
    n_samples : int or sequence of int
        The length of the record, or of each pooled record.
    n_params : int, optional
        Parameters fitted to these residuals (the noise model's), subtracted from the degrees
        of freedom; 0 for residuals of a model fitted to other data (see the module docstring).
    alpha : float, optional
        Level of the returned threshold.

    Returns
    -------
    LjungBox
        Scalars for a 1-D ``acf``, arrays over the rows of a 2-D one.
    """
    acf = np.asarray(acf, dtype=float)
    max_lag = acf.shape[-1]
    q = np.sum(acf**2 / null_variance(n_samples, max_lag), axis=-1)
    dof = max(max_lag - int(n_params), 1)
    p = stats.chi2.sf(q, dof)
    threshold = None if alpha is None else float(stats.chi2.isf(alpha, dof))
    if acf.ndim == 1:
        return LjungBox(float(q), dof, float(p), threshold)
    return LjungBox(q, dof, p, threshold)
