"""Loss and information criteria shared by all estimators, and the NRMSE fit."""

from __future__ import annotations

import math

import numpy as np


def information_criteria(residuals: np.ndarray, n_params: int) -> dict:
    """Loss, noise variance and AIC, AICc, BIC (MDL), FPE from the prediction errors.

    Parameters
    ----------
    residuals : ndarray, shape (n,) or (n, ny)
        One-step prediction errors over the samples used in the fit.
    n_params : int
        Number of estimated parameters.

    Returns
    -------
    dict
        ``n_samples``, ``n_params``, ``loss`` (mean squared error, summed over outputs),
        ``noise_variance`` (the unbiased ``sum e^2 / (n - d)`` per output), ``aic``, ``aicc``,
        ``bic``, ``fpe``. AIC, AICc and BIC use MATLAB's normalisation ``n log(V) + 2 d``
        (+ correction for AICc, ``d log n`` for BIC), FPE ``V (1 + d/n)/(1 - d/n)``.
    """
    e = np.asarray(residuals, dtype=float)
    if e.ndim == 1:
        e = e[:, None]
    return sse_criteria(np.sum(e * e, axis=0), e.shape[0], n_params)


def sse_criteria(sse, n: int, n_params: int) -> dict:
    """:func:`information_criteria` from the residual sum of squares per output ``sse`` and
    the number of residual rows ``n`` (the criteria depend on the residuals only through them).
    """
    sse = np.atleast_1d(np.asarray(sse, dtype=float))
    ny = sse.shape[0]
    d = int(n_params)
    v = float(np.sum(sse) / max(n, 1))
    log_v = math.log(v) if v > 0 else -np.inf
    dof = max(n - d / max(ny, 1), 1.0)
    aicc_corr = 2.0 * d * (d + 1) / (n - d - 1) if n - d - 1 > 0 else np.inf
    return {
        "n_samples": n,
        "n_params": d,
        "loss": v,
        "noise_variance": (sse / dof).tolist(),
        "aic": n * log_v + 2.0 * d,
        "aicc": n * log_v + 2.0 * d + aicc_corr,
        "bic": n * log_v + d * math.log(max(n, 1)),
        "fpe": v * (1 + d / n) / (1 - d / n) if n > d else np.inf,
    }


def nrmse_fit(y: np.ndarray, y_hat: np.ndarray) -> np.ndarray:
    """NRMSE fit in percent per output: ``100 (1 - ||y - y_hat|| / ||y - mean(y)||)``."""
    y = np.asarray(y, dtype=float).reshape(len(y), -1)
    y_hat = np.asarray(y_hat, dtype=float).reshape(len(y_hat), -1)
    num = np.linalg.norm(y - y_hat, axis=0)
    den = np.linalg.norm(y - y.mean(axis=0), axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return 100.0 * (1.0 - num / den)
