"""Frequency response from periodic excitation (multisines): averaging over periods.

The record is cut into periods of ``period_samples``; the first ``drop_first`` periods (the
transient) and any trailing partial period are discarded. With ``U_p(k)``, ``Y_p(k)`` the DFT of
period ``p = 1..P`` (Pintelon & Schoukens, *System Identification: A Frequency Domain
Approach*, ch. 2)::

    U(k) = mean_p U_p(k),   Y(k) = mean_p Y_p(k),   G(k) = Y(k) / U(k)
    s2_Y = sum_p |Y_p - Y|^2 / (P (P - 1))        (variance of the mean; likewise s2_U, s_YU)
    var G ~= |G|^2 (s2_Y / |Y|^2 + s2_U / |U|^2 - 2 Re(s_YU / (Y conj(U))))

at the excited bins. The band is ``|G| (1 +/- t sqrt(var G / 2) / |G|)``, the phase
``+/- t sqrt(var G / 2) / |G|`` radians, with ``t`` the Student quantile of ``2 (P - 1)`` degrees
of freedom (the variance is estimated from ``P - 1`` complex residuals). The coherence reported
is that of the period averages, ``|sum Y_p conj(U_p)|^2 / (sum |U_p|^2 sum |Y_p|^2)``, which is
``|Y|^2 / mean |Y_p|^2`` (signal over signal plus noise power) for a noise-free input.
"""

from __future__ import annotations

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError, InputDataError
from sysdiag.frequency.response import (
    DEFAULT_CONFIDENCE,
    FrequencyResponse,
    check_confidence,
    linear_band,
)

#: A bin is excited when its mean input line exceeds this fraction of the strongest line...
EXCITED_REL = 1e-4
#: ... and this many standard errors of its own mean.
EXCITED_SNR = 10.0
MIN_PERIODS = 2


def periodic_estimate(
    data: IOData,
    period_samples: int,
    drop_first: int = 1,
    excited=None,
    confidence: float = DEFAULT_CONFIDENCE,
) -> FrequencyResponse:
    """FRF at the excited bins of a periodic input, averaged over periods.

    Parameters
    ----------
    data : IOData
        One input (any number of outputs), steady-state periodic after the dropped periods.
    period_samples : int
        Samples per period.
    drop_first : int, optional
        Leading periods discarded as transient.
    excited : array_like of int, optional
        DFT bin indices (``1 .. period_samples // 2``) to report; default: the bins whose mean
        input line exceeds ``EXCITED_REL`` of the largest and ``EXCITED_SNR`` standard errors.
    confidence : float, optional
        Two-sided level of the band.

    Returns
    -------
    FrequencyResponse
        ``method="periodic"``, ``band_method="periodic"``, ``n_averages`` the number of periods
        averaged, ``info`` ``period_samples, periods_total, periods_used, drop_first,
        unused_samples, bins``.

    Raises
    ------
    ConfigError
        Several inputs, bad period or drop count, bins out of range.
    InputDataError
        Fewer than two periods left after dropping.
    EstimationError
        No excited bin.
    """
    from scipy import stats

    check_confidence(confidence)
    if data.u.shape[1] != 1:
        raise ConfigError(
            f"periodic averaging takes one input, got {data.u.shape[1]}",
            hint="estimate multi-input FRFs with h1 (or one periodic experiment per input)",
        )
    length = int(period_samples)
    if length != period_samples or length < 2:
        raise ConfigError(f"period_samples must be an integer of at least 2, got {period_samples}")
    if int(drop_first) != drop_first or drop_first < 0:
        raise ConfigError(f"drop_first must be a non-negative integer, got {drop_first}")
    total = data.n_samples // length
    p = total - int(drop_first)
    if p < MIN_PERIODS:
        raise InputDataError(
            f"{data.n_samples} samples hold {total} periods of {length}; after dropping "
            f"{drop_first} fewer than {MIN_PERIODS} remain",
            hint="record more periods or drop fewer",
        )
    x = np.hstack([data.u, data.y])[drop_first * length : total * length]
    spec = np.fft.rfft(x.reshape(p, length, -1), axis=1)  # (P, bins, channels)
    mean = spec.mean(axis=0)
    resid = spec - mean
    var_mean = np.sum(np.abs(resid) ** 2, axis=0) / (p * (p - 1))  # (bins, channels)
    cross = np.einsum("pkc,pk->kc", resid, np.conj(resid[:, :, 0])) / (p * (p - 1))
    u_bar = mean[:, 0]
    if excited is None:
        mag = np.abs(u_bar)
        mag[0] = 0.0
        bins = np.flatnonzero(
            (mag > EXCITED_REL * mag.max()) & (mag > EXCITED_SNR * np.sqrt(var_mean[:, 0]))
        )
    else:
        bins = np.unique(np.asarray(excited, dtype=int))
        if bins.size and (bins.min() < 1 or bins.max() > length // 2):
            raise ConfigError(f"excited bins must be in 1..{length // 2}")
    if bins.size == 0:
        raise EstimationError("no excited frequency bin found in the periodic input")
    ub, yb = u_bar[bins], mean[bins, 1:]
    if np.any(ub == 0):
        raise InputDataError("the periodic input has no line at some of the requested bins")
    g = yb / ub[:, None]  # (n, ny)
    with np.errstate(divide="ignore", invalid="ignore"):
        rel_var = (
            var_mean[bins, 1:] / np.abs(yb) ** 2
            + (var_mean[bins, 0] / np.abs(ub) ** 2)[:, None]
            - 2.0 * np.real(cross[bins, 1:] / (yb * np.conj(ub)[:, None]))
        )
        eps = np.sqrt(np.clip(rel_var, 0.0, None) / 2.0)
        num = np.abs(np.einsum("pkc,pk->kc", spec[:, bins, 1:], np.conj(spec[:, bins, 0])))
        coh = num**2 / (
            np.sum(np.abs(spec[:, bins, 1:]) ** 2, axis=0)
            * np.sum(np.abs(spec[:, bins, 0]) ** 2, axis=0)[:, None]
        )
    t = float(stats.t.ppf(0.5 + confidence / 2.0, 2 * (p - 1)))
    response = g[:, :, None]
    band = linear_band(response, (eps * np.abs(g))[:, :, None], eps[:, :, None], t)
    freq = bins / (length * data.ts)
    return FrequencyResponse(
        freq_hz=freq,
        response=response,
        method="periodic",
        inputs=[c.column for c in data.inputs],
        outputs=[c.column for c in data.outputs],
        confidence=float(confidence),
        band_method="periodic",
        coherence=np.clip(coh, 0.0, 1.0)[:, :, None],
        multiple_coherence=np.clip(coh, 0.0, 1.0),
        n_averages=float(p),
        ts=float(data.ts),
        info={
            "period_samples": length,
            "periods_total": int(total),
            "periods_used": int(p),
            "drop_first": int(drop_first),
            "unused_samples": int(data.n_samples - total * length),
            "bins": bins,
            "t_quantile": t,
        },
        **band.as_kwargs(),
    )
