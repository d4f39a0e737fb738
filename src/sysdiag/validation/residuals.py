"""Residual tests: whiteness (autocorrelation, Ljung-Box) and independence from the input.

Correlations are normalised and computed on the demeaned residuals and inputs of each record::

    r_ee(k) = sum_t e(t) e(t-k) / sum_t e(t)^2                          k = 1..M
    r_eu(k) = sum_t e(t+k) u(t) / sqrt(sum_t e(t)^2 sum_t u(t)^2)       k = -M..M

(sums over the samples where both factors exist, divided by the full sums: the biased estimate
MATLAB's ``resid`` uses).

Several records are pooled as MATLAB does for multi-experiment data -- products never cross a
record boundary -- with each record's correlations weighted by its length: ``r = sum_d N_d r_d /
sum_d N_d``. The per-record correlations are reported too.

* whiteness: for white residuals each ``r_ee(k)`` is about normal with variance ``1/N``
  (``N = sum_d N_d``), independent over lags; the band is ``+-z/sqrt(N)``, ``z`` the two-sided
  normal quantile at the confidence level. The test fails when the Ljung-Box statistic
  ``Q = sum_k r_ee(k)^2 / var0(k)`` (:func:`sysdiag.stats.whiteness.ljung_box`: ``var0(k) =
  (N - k) / (N (N + 2))`` for one record, the sum of ``(N_d / N)^2`` times it for several)
  exceeds its chi-square quantile at ``ljung_box_alpha`` with ``M - (noise parameters)``
  degrees of freedom (the noise model was fitted to these residuals), or when more lags than
  chance allows fall outside the band: the ``confidence`` quantile of ``Binomial(M, 1 -
  confidence)``, unless ``max_lags_outside`` is set.
* independence: for white residuals independent of the input, the vector of ``r_eu(k)`` over
  consecutive lags is about normal with covariance ``R_u / N``, ``R_u`` the Toeplitz matrix of
  the input's autocorrelation (pooled: ``sum_d (N_d/N)^2 R_d / N_d``). The band is the
  per-lag ``+-z/sqrt(N)``; the decision is Ljung's test ``S = r' (R_u/N)^-1 r`` against
  chi-square with ``M + 1`` degrees of freedom on the lags ``k >= 0`` (the residual after the
  input: what the plant model must explain). Counting lags outside the band would not do for
  a smooth input (a 3211, a doublet): its correlations at neighbouring lags move together, so
  they leave the band in clusters far more often than a binomial count allows; the count is
  reported, and enforced only when ``max_lags_outside`` is set.
* feedback: the same test on the lags ``k < 0`` (the residual leads the input). Correlation
  there means that the input depends on past outputs -- feedback in the data -- and is reported
  as ``feedback_suspected``, not as a failure of the model. Both cross-correlation tests assume
  white residuals: with coloured residuals and a coloured input they reject without any
  feedback, so :mod:`sysdiag.validation.validate` reports feedback only when the whiteness
  test passes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, stats

from sysdiag.stats.whiteness import autocorrelation, ljung_box

#: Smallest number of residual samples a record needs to enter the tests.
MIN_SAMPLES = 8
#: Relative eigenvalue below which the input covariance counts as singular (constant input).
COV_RANK_TOL = 1e-10


@dataclass
class Segment:
    """One record's residuals of one output and its inputs, on the samples both exist."""

    e: np.ndarray
    u: np.ndarray

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.e.size)

    def acf(self, max_lag: int) -> np.ndarray:
        """``r_ee(1..M)`` (:func:`~sysdiag.stats.whiteness.autocorrelation`)."""
        return autocorrelation(self.e, max_lag)

    def ccf(self, input_index: int, max_lag: int) -> np.ndarray:
        """``r_eu(-M..M)`` with one input (:func:`crosscorrelation`)."""
        return crosscorrelation(self.e, self.u[:, input_index], max_lag)

    def input_acf(self, input_index: int, max_lag: int) -> np.ndarray:
        """``r_uu(1..M)`` of one input."""
        return autocorrelation(self.u[:, input_index], max_lag)


def z_value(confidence: float) -> float:
    """Two-sided standard normal quantile, 1.96 at 95 %."""
    return float(stats.norm.ppf(0.5 + 0.5 * confidence))


def allowed_outside(n_lags: int, confidence: float, override: int | None = None) -> int:
    """Lags allowed outside the band: the ``confidence`` quantile of ``Binomial(n_lags, 1 -
    confidence)`` (the count chance exceeds with probability at most ``1 - confidence``)."""
    if override is not None:
        return int(override)
    if n_lags <= 0:
        return 0
    return int(stats.binom.ppf(confidence, n_lags, 1.0 - confidence))


def crosscorrelation(e: np.ndarray, u: np.ndarray, max_lag: int) -> np.ndarray:
    """``r_eu(-M..M)`` (index ``k + M``) of demeaned signals (see the module docstring)."""
    e = e - e.mean()
    u = u - u.mean()
    den = float(np.sqrt((e @ e) * (u @ u)))
    out = np.zeros(2 * max_lag + 1)
    if den <= 0.0:
        return out
    n = e.size
    for k in range(-max_lag, max_lag + 1):
        if abs(k) >= n:
            continue
        val = e[k:] @ u[: n - k] if k >= 0 else e[: n + k] @ u[-k:]
        out[k + max_lag] = float(val) / den
    return out


def _pool(values: list[np.ndarray], weights: list[int]) -> np.ndarray:
    w = np.asarray(weights, dtype=float)
    return np.tensordot(w / w.sum(), np.asarray(values), axes=1)


def whiteness(segments: list[Segment], max_lag: int, cfg, n_noise: int) -> dict:
    """Autocorrelation test of the residuals of one output over the given records.

    Parameters
    ----------
    segments : list of Segment
        Records (at least ``MIN_SAMPLES`` samples each); anything with ``n``, ``acf``,
        ``ccf`` and ``input_acf`` (a streamed record's
        :class:`~sysdiag.validation.streamed.LagProducts` view) will do.
    max_lag : int
        ``M``.
    cfg : ValidateConfig
        ``confidence``, ``ljung_box_alpha``, ``max_lags_outside``.
    n_noise : int
        Noise-model parameters, subtracted from the Ljung-Box degrees of freedom.

    Returns
    -------
    dict
        ``acf`` (lags 1..M), ``lag1``, ``band``, ``lags_outside``, ``n_outside``,
        ``max_lags_outside``, ``ljung_box`` (Q), ``ljung_box_threshold``, ``dof``, ``p_value``,
        ``n_samples``, ``passed``, ``failed_by``.
    """
    ns = [s.n for s in segments]
    n_tot = sum(ns)
    acf = _pool([s.acf(max_lag) for s in segments], ns)
    band = z_value(cfg.confidence) / np.sqrt(n_tot)
    outside = [k + 1 for k in range(max_lag) if abs(acf[k]) > band]
    allowed = allowed_outside(max_lag, cfg.confidence, cfg.max_lags_outside)
    lb = ljung_box(acf, ns, n_params=n_noise, alpha=cfg.ljung_box_alpha)
    failed_by = []
    if lb.p_value < cfg.ljung_box_alpha:
        failed_by.append("ljung_box")
    if len(outside) > allowed:
        failed_by.append("lags_outside")
    return {
        "acf": acf,
        "lag1": float(acf[0]) if max_lag else 0.0,
        "band": float(band),
        "lags_outside": outside,
        "n_outside": len(outside),
        "max_lags_outside": allowed,
        "ljung_box": lb.statistic,
        "ljung_box_threshold": lb.threshold,
        "dof": lb.dof,
        "p_value": lb.p_value,
        "n_samples": n_tot,
        "passed": not failed_by,
        "failed_by": failed_by,
    }


def input_covariance(segments: list[Segment], input_index: int, n_lags: int) -> np.ndarray:
    """Null covariance of the pooled ``r_eu`` over ``n_lags`` consecutive lags for white
    residuals: ``sum_d (N_d / N)^2 R_d / N_d``, ``R_d`` the Toeplitz matrix of record ``d``'s
    input autocorrelation ``r_uu(0..n_lags-1)``."""
    n_tot = float(sum(s.n for s in segments))
    cov = np.zeros((n_lags, n_lags))
    for seg in segments:
        r = np.concatenate([[1.0], seg.input_acf(input_index, n_lags - 1)])
        cov += (seg.n / n_tot) ** 2 * linalg.toeplitz(r) / seg.n
    return cov


def ljung_chi2(r: np.ndarray, cov: np.ndarray, alpha: float) -> tuple[float, int, float, float]:
    """``S = r' cov^-1 r`` (on the numerical range of ``cov``), its degrees of freedom, p-value
    and the chi-square quantile at ``alpha``."""
    w, v = np.linalg.eigh(cov)
    keep = w > COV_RANK_TOL * np.max(w)
    z = v[:, keep].T @ r
    s = float(np.sum(z**2 / w[keep]))
    dof = max(int(keep.sum()), 1)
    return s, dof, float(stats.chi2.sf(s, dof)), float(stats.chi2.isf(alpha, dof))


def independence(segments: list[Segment], input_index: int, max_lag: int, cfg) -> dict:
    """Cross-correlation test between the residuals of one output and one input.

    Returns
    -------
    dict
        ``lags`` (-M..M), ``ccf``, ``band``, ``max_abs`` (lags >= 0), ``lags_outside``,
        ``n_outside``, ``max_lags_outside`` (None unless configured), ``statistic`` (``S``),
        ``threshold``, ``dof``, ``p_value``, ``n_samples``, ``passed``, ``failed_by`` and
        ``feedback``: the same for the negative lags with ``suspected``.
    """
    ns = [s.n for s in segments]
    ccf = _pool([s.ccf(input_index, max_lag) for s in segments], ns)
    lags = np.arange(-max_lag, max_lag + 1)
    cov = input_covariance(segments, input_index, max_lag + 1)
    band = z_value(cfg.confidence) * float(np.sqrt(cov[0, 0]))
    causal, ahead = lags >= 0, lags < 0
    out_c = [int(k) for k in lags[causal] if abs(ccf[k + max_lag]) > band]
    out_f = [int(k) for k in lags[ahead] if abs(ccf[k + max_lag]) > band]
    allowed = cfg.max_lags_outside
    s_c, dof_c, p_c, thr_c = ljung_chi2(ccf[causal], cov, cfg.ljung_box_alpha)
    s_f, dof_f, p_f, thr_f = ljung_chi2(ccf[ahead], cov[:max_lag, :max_lag], cfg.ljung_box_alpha)
    failed_by = []
    if p_c < cfg.ljung_box_alpha:
        failed_by.append("chi_square")
    if allowed is not None and len(out_c) > allowed:
        failed_by.append("lags_outside")
    suspected = p_f < cfg.ljung_box_alpha or (allowed is not None and len(out_f) > allowed)
    return {
        "lags": lags,
        "ccf": ccf,
        "band": band,
        "max_abs": float(np.max(np.abs(ccf[causal]))),
        "lags_outside": out_c,
        "n_outside": len(out_c),
        "max_lags_outside": allowed,
        "statistic": s_c,
        "threshold": thr_c,
        "dof": dof_c,
        "p_value": p_c,
        "n_samples": int(sum(ns)),
        "passed": not failed_by,
        "failed_by": failed_by,
        "feedback": {
            "suspected": bool(suspected),
            "max_abs": float(np.max(np.abs(ccf[ahead]))) if max_lag else 0.0,
            "lags_outside": out_f,
            "n_outside": len(out_f),
            "statistic": s_f,
            "threshold": thr_f,
            "dof": dof_f,
            "p_value": p_f,
        },
    }


def noise_parameter_count(model) -> int:
    """Parameters of the noise model ``H``: ``na + nc + nd`` of a polynomial block (``H = C /
    (A D)``; 0 for OE), the state dimension of a state-space model with a Kalman gain."""
    if model.ss is not None:
        return int(model.ss.A.shape[0]) if model.ss.K is not None else 0
    counts = []
    for b in model.poly:
        counts.append((len(b.A) - 1) + (len(b.C) - 1) + (len(b.D) - 1))
    return max(counts) if counts else 0
