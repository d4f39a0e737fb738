"""Non-parametric frequency-response estimates from data: H1, H2, Hv, ETFE and spa.

All estimates are ratios of averaged spectral matrices with the convention
``S_yu[k, i, j] = E[Y_i(f_k) conj(U_j(f_k))]`` and ``S_uu[k, a, b] = E[U_a conj(U_b)]``
(``scipy.signal.csd(u_j, y_i)`` is ``S_yu[:, i, j]``):

``h1``
    ``H = S_yu S_uu^-1`` (``G_yu / G_uu`` for one input): unbiased by output noise.
``h2``
    ``H = S_yy (S_yu^H)^-1`` (``G_yy / G_uy``; as many outputs as inputs): unbiased by input
    noise.
``hv``
    One input and one output: the geometric mean ``sqrt(|H1| |H2|) = |H1| / |gamma|`` with the
    phase of H1 (H1 and H2 share their phase). It lies between H1 (biased low by input noise)
    and H2 (biased high by output noise).
``etfe``
    The empirical transfer-function estimate ``Y(f) / U(f)`` from the FFT of the whole record
    (several records of equal length are averaged as ``sum Y conj(U) / sum |U|^2``), optionally
    smoothed over ``smoothing`` frequency bins with a Hann window applied to both spectra
    (MATLAB ``etfe`` style). No coherence or band without smoothing or averaging.
``spa``
    Blackman-Tukey spectral analysis (MATLAB ``spa``): covariances ``R_ab(tau) = 1/N sum_t
    a(t + tau) b(t)`` up to lag ``M`` with the Hann lag window ``W(tau) = (1 + cos(pi tau / M))
    / 2``, transformed at the requested frequencies; ``H = Phi_yu Phi_uu^-1``. Default
    ``M = min(N / 10, 30)`` (MATLAB), lengthened for the modes given (below), and 128
    frequencies ``f_nyq (1..128) / 128``.

The Welch methods (h1, h2, hv) average ``nperseg``-sample segments (``noverlap`` overlap, the
given window, per-segment detrending) over every record given, so several records of one
length averaged with one segment each is the usual impact-test average over hits. The default
segment is ``N / 4.5`` at 50 % overlap; given the half-power bandwidths of the modes to resolve
(``bandwidths_hz``, e.g. a model's modes), the default segment and spa lag are lengthened until
the sharpest peak's leakage bias is small, keeping enough averages for the coherence
(:mod:`sysdiag.frequency.resolution`).

Coherence and random-error band (all methods): ordinary coherence ``|S_yu|^2 / (S_uu S_yy)`` per
pair and multiple coherence ``S_yu S_uu^-1 S_yu^H / S_yy`` per output. The normalised random error
of ``|H|`` is Bendat & Piersol's ``eps = sqrt(1 - gamma^2) / (|gamma| sqrt(2 n_d))`` (one input;
with several inputs ``eps_ij = sqrt(S_vv,i [S_uu^-1]_jj / (2 (n_d - nu + 1))) / |H_ij|``, with
``S_vv,i = (1 - gamma_i^2) S_yy,ii`` the residual spectrum), the phase standard deviation in
radians equals ``eps``, and ``n_d`` is the effective number of independent averages: for Welch
``K / (1 + 2 sum_l (1 - l/K) rho(l)^2)`` with ``rho(l)`` the window overlap correlation, for a
smoothed ETFE ``1 / sum w_k^2`` (normalised weights), for spa ``N / sum_tau W(tau)^2``. The error
formula is derived for H1; it is applied to H2 and Hv as the same relative error. The 0 Hz bin
is never returned.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError
from sysdiag.frequency.resolution import default_spa_lag, default_welch_segment
from sysdiag.frequency.response import (
    DEFAULT_CONFIDENCE,
    FrequencyResponse,
    check_confidence,
    linear_band,
    z_value,
)
from sysdiag.frequency.spectra import (
    SpectralMatrices,
    as_record_list,
    etfe_spectra,
    spa_spectra,
    welch_spectra,
)

METHODS = ("h1", "h2", "hv", "etfe", "spa")


def _diag_real(m: np.ndarray) -> np.ndarray:
    return np.real(np.diagonal(m, axis1=-2, axis2=-1))


def _inverse(m: np.ndarray, what: str) -> np.ndarray:
    """Inverse of every ``(k, k)`` matrix of a stack; one channel divides (inf/NaN where zero)."""
    if m.shape[-1] == 1:
        with np.errstate(divide="ignore", invalid="ignore"):
            return 1.0 / m
    try:
        return np.linalg.inv(m)
    except np.linalg.LinAlgError as exc:
        raise EstimationError(
            f"the {what} spectral matrix is singular at some frequency",
            hint="the inputs are not independently excited there; use more averages",
        ) from exc


def ordinary_coherence(sp: SpectralMatrices) -> np.ndarray:
    """``|S_yu|^2 / (S_uu S_yy)`` per pair, shape (n, ny, nu), clipped to [0, 1]."""
    syy_d, suu_d = _diag_real(sp.syy), _diag_real(sp.suu)
    with np.errstate(divide="ignore", invalid="ignore"):
        coh = np.abs(sp.syu) ** 2 / (syy_d[:, :, None] * suu_d[:, None, :])
    return np.clip(coh, 0.0, 1.0)


def frf_from_spectra(
    sp: SpectralMatrices,
    method: str = "h1",
    inputs: list[str] | None = None,
    outputs: list[str] | None = None,
    confidence: float = DEFAULT_CONFIDENCE,
    band: bool = True,
    ts: float | None = None,
) -> FrequencyResponse:
    """H1, H2 or Hv estimate, coherences and random-error band from spectral matrices.

    Parameters
    ----------
    sp : SpectralMatrices
    method : {"h1", "h2", "hv"}
        See the module docstring (h2 needs as many outputs as inputs, hv one of each).
    inputs, outputs : list of str, optional
        Channel names (default ``u1..``, ``y1..``).
    confidence : float, optional
        Two-sided level of the band.
    band : bool, optional
        Whether to compute the coherence-based random-error band.
    ts : float, optional
        Sample time recorded in the result.

    Returns
    -------
    FrequencyResponse
        ``n_averages`` the median of ``n_d``; ``band_method="random_error"``; ``info``
        ``sp.info`` plus ``max_eps`` (largest normalised random error).
    """
    check_confidence(confidence)
    n, ny, nu = sp.syu.shape
    if method == "h2" and ny != nu:
        raise ConfigError(f"h2 needs as many outputs as inputs, got {ny} outputs and {nu} inputs")
    if method == "hv" and (ny, nu) != (1, 1):
        raise ConfigError("hv is defined here for one input and one output", hint="use h1")
    if method not in ("h1", "h2", "hv"):
        raise ConfigError(f"unknown spectral method {method!r}")
    if nu > 1 and np.min(sp.n_d) < nu:
        raise ConfigError(
            f"{nu} inputs need at least {nu} independent averages, got {np.min(sp.n_d):.1f}",
            hint="use shorter segments, more records or frequency smoothing",
        )
    suu_inv = _inverse(sp.suu, "input")
    h1 = sp.syu @ suu_inv
    syy_d = _diag_real(sp.syy)
    coh = ordinary_coherence(sp)
    with np.errstate(divide="ignore", invalid="ignore"):
        mult = np.real(np.einsum("fij,fij->fi", h1, np.conj(sp.syu))) / syy_d
    mult = np.clip(mult, 0.0, 1.0)
    if method == "h1":
        h = h1
    elif method == "h2":
        h = sp.syy @ _inverse(np.conj(np.swapaxes(sp.syu, -1, -2)), "input-output cross")
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            h = h1 / np.sqrt(mult)[:, :, None]
    kwargs: dict = {}
    info = dict(sp.info)
    dof = sp.n_d - nu + 1
    if band and np.all(dof > 0) and not np.all(mult >= 1.0):
        resid = (1.0 - mult) * syy_d  # (n, ny)
        with np.errstate(divide="ignore", invalid="ignore"):
            var = resid[:, :, None] * _diag_real(suu_inv)[:, None, :] / (2.0 * dof[:, None, None])
            eps = np.sqrt(np.clip(var, 0.0, None)) / np.abs(h1)
        kwargs = linear_band(h, eps * np.abs(h), eps, z_value(confidence)).as_kwargs()
        kwargs.update(band_method="random_error", confidence=float(confidence))
        info["max_eps"] = float(np.nanmax(eps)) if np.any(np.isfinite(eps)) else None
    return FrequencyResponse(
        freq_hz=sp.freq_hz,
        response=h,
        method=method,
        inputs=inputs or [f"u{j + 1}" for j in range(nu)],
        outputs=outputs or [f"y{i + 1}" for i in range(ny)],
        coherence=coh,
        multiple_coherence=mult,
        n_averages=float(np.median(sp.n_d)),
        ts=ts,
        info=info,
        **kwargs,
    )


def spectral_estimate(
    data: IOData | Sequence[IOData],
    method: str = "h1",
    window="hann",
    nperseg: int | None = None,
    noverlap: int | None = None,
    detrend="constant",
    smoothing: int | None = None,
    lag: int | None = None,
    freq_hz=None,
    confidence: float = DEFAULT_CONFIDENCE,
    bandwidths_hz: Sequence[float] = (),
) -> FrequencyResponse:
    """Non-parametric frequency-response estimate from input/output data.

    Parameters
    ----------
    data : IOData or sequence of IOData
        One record, or several (hits, repeated runs) averaged together.
    method : {"h1", "h2", "hv", "etfe", "spa"}, optional
        See the module docstring.
    window, nperseg, noverlap : optional
        Welch settings of h1, h2, hv (see :func:`welch_spectra`); the defaults are
        :func:`~sysdiag.frequency.resolution.default_welch_segment`.
    detrend : {"constant", "linear", False}, optional
        Per segment (Welch) or per record (etfe, spa).
    smoothing : int, optional
        ETFE frequency smoothing width in bins (:func:`etfe_spectra`).
    lag : int, optional
        spa lag window size ``M`` (:func:`spa_spectra`); the default is
        :func:`~sysdiag.frequency.resolution.default_spa_lag`.
    freq_hz : array_like, optional
        spa frequencies.
    confidence : float, optional
        Two-sided level of the random-error band.
    bandwidths_hz : sequence of float, optional
        Half-power bandwidths ``2 zeta fn`` of the modes the default segment length (h1, h2,
        hv) or lag (spa) should resolve; empty: defaults from the record length alone.

    Returns
    -------
    FrequencyResponse
        ``method`` as asked; ``coherence`` and ``multiple_coherence``; the band
        (``band_method="random_error"``) except for an unsmoothed single-record ETFE, whose
        coherence is identically one and carries no information (coherence None, no band).
        ``info["setting_from"]`` says how the segment length or lag was set: ``"given"``,
        ``"record"``, ``"modes"`` or ``"modes, capped"`` (short of the bias target, to keep
        enough averages).

    Raises
    ------
    ConfigError
        Unknown method, settings out of range, too few averages for several inputs.
    InputDataError
        Inconsistent or non-finite records.
    """
    if method not in METHODS:
        raise ConfigError(f"unknown method {method!r}", hint=f"use one of {', '.join(METHODS)}")
    records = as_record_list(data)
    names = {
        "inputs": [c.column for c in records[0].inputs],
        "outputs": [c.column for c in records[0].outputs],
        "ts": float(records[0].ts),
        "confidence": confidence,
    }
    lengths = [r.n_samples for r in records]
    n_inputs = records[0].u.shape[1]
    setting_from = "given"
    if method == "spa":
        if lag is None:
            lag, setting_from = default_spa_lag(lengths, names["ts"], bandwidths_hz, n_inputs)
        sp = spa_spectra(records, lag=lag, freq_hz=freq_hz, detrend=detrend)
        sp.info["setting_from"] = setting_from
        return _renamed(frf_from_spectra(sp, "h1", **names), "spa")
    if method == "etfe":
        sp = etfe_spectra(records, smoothing=smoothing, detrend=detrend)
        raw = sp.info["smoothing_bins"] == 1 and len(records) == 1
        if raw and records[0].u.shape[1] > 1:
            raise ConfigError(
                "an unsmoothed ETFE of one record cannot separate several inputs",
                hint="give 'smoothing' of at least as many bins as inputs, or use h1",
            )
        fr = _renamed(frf_from_spectra(sp, "h1", band=not raw, **names), "etfe")
        if raw:
            fr.coherence = fr.multiple_coherence = None
        return fr
    if nperseg is None:
        # A window given as samples fixes the segment length: no default from the modes.
        by_name = isinstance(window, str | tuple)
        nperseg, overlap, setting_from = default_welch_segment(
            lengths, names["ts"], window, bandwidths_hz if by_name else (), n_inputs
        )
        noverlap = overlap if noverlap is None else noverlap
    sp = welch_spectra(records, window=window, nperseg=nperseg, noverlap=noverlap, detrend=detrend)
    sp.info["setting_from"] = setting_from
    return frf_from_spectra(sp, method, **names)


def _renamed(fr: FrequencyResponse, method: str) -> FrequencyResponse:
    fr.method = method
    return fr
