"""Frequency response of an identified model with delta-method or Monte Carlo bands.

The response is evaluated directly from the model: for a polynomial block (see
:mod:`sysdiag.model.types`) with ``z^-1 = exp(-j 2 pi f ts)``::

    G_ij(z) = z^-nk_ij B_ij(z^-1) / (A_i(z^-1) F_ij(z^-1))

and for a state-space model ``G(z) = C (z I - A)^-1 B + D``.

Bands (polynomial models with a parameter covariance ``P``):

``"delta"``
    The exact first derivatives of ``G_ij`` with respect to the block's parameters,
    ``dG/da_k = -z^-k G / A``, ``dG/db_k = z^-(k + nk) / (A F)`` (``k = 0..nb-1``),
    ``dG/df_k = -z^-k G / F`` (``c`` and ``d`` do not enter ``G``), stacked as the complex
    Jacobian ``J``; the 2 x 2 covariance of ``(Re G, Im G)`` is ``[Re J; Im J] P [Re J; Im J]^T``
    and the standard deviations of ``|G|`` and of the phase follow from the gradients
    ``(Re G, Im G) / |G|`` and ``(-Im G, Re G) / |G|^2``. The band is the linearised one of
    :func:`sysdiag.frequency.response.linear_band`.
``"montecarlo"``
    ``n_mc`` parameter vectors drawn from ``N(theta, P)`` (seeded), the response of each, and the
    percentiles ``(1 -/+ confidence) / 2`` of ``|G|`` and of the phase deviation from the
    nominal response (wrapped to +/-180 degrees).
"""

from __future__ import annotations

import numpy as np

from sysdiag.errors import ConfigError, EstimationError, InputDataError
from sysdiag.frequency.response import (
    DEFAULT_CONFIDENCE,
    FrequencyResponse,
    check_confidence,
    check_frequencies,
    frequency_grid,
    linear_band,
    unwrap_phase,
    z_value,
)
from sysdiag.model.types import Model, PolyBlock

BANDS = ("auto", "delta", "montecarlo", None)
DEFAULT_N_MC = 500
#: Monte Carlo bands are flagged where a phase percentile deviates from the nominal phase by
#: more than this (the deviation wraps at 180 degrees).
MC_PHASE_LIMIT_DEG = 150.0
#: Minimum number of Monte Carlo draws.
MIN_MC = 20


def model_frequency_response(
    model: Model,
    freq_hz=None,
    band: str | None = "auto",
    n_mc: int = DEFAULT_N_MC,
    seed: int = 0,
    confidence: float = DEFAULT_CONFIDENCE,
) -> FrequencyResponse:
    """Frequency response of a model, optionally with a confidence band.

    Parameters
    ----------
    model : Model
        Polynomial or state-space model.
    freq_hz : array_like, optional
        Frequencies in Hz within ``[0, 1 / (2 ts)]``; default :func:`frequency_grid`
        ``(model.ts)`` (500 log-spaced points over the top three decades below Nyquist).
    band : {"auto", "delta", "montecarlo", None}, optional
        ``"auto"``: the delta method when the model has a parameter covariance, no band
        otherwise.
    n_mc : int, optional
        Number of Monte Carlo draws.
    seed : int, optional
        Seed of the Monte Carlo draws.
    confidence : float, optional
        Two-sided confidence level of the band.

    Returns
    -------
    FrequencyResponse
        ``method="model"``, ``band_method`` the band used (None without a band), ``info``
        ``structure`` and, with a Monte Carlo band, ``n_mc`` and ``seed``.

    Raises
    ------
    ConfigError
        Frequencies outside ``[0, Nyquist]``, an unknown band, too few draws, a confidence
        outside (0, 1).
    EstimationError
        A band asked of a model without a parameter covariance (state-space models have none).
    InputDataError
        A covariance whose shape does not match the parameter vector, or not finite.
    """
    if band not in BANDS:
        raise ConfigError(f"unknown band {band!r}", hint="use 'delta', 'montecarlo' or none")
    check_confidence(confidence)
    freq = frequency_grid(model.ts) if freq_hz is None else check_frequencies(freq_hz, model.ts)
    zinv = np.exp(-2j * np.pi * freq * model.ts)
    cov = _checked_covariance(model)
    if band == "auto":
        band = "delta" if cov is not None else None
    if band is not None and cov is None:
        kind = "a state-space model" if model.ss is not None else "this model"
        raise EstimationError(
            f"cannot compute a {band} band: {kind} has no parameter covariance",
            hint="plot without a band, or identify a polynomial model (its covariance is kept)",
        )
    if model.poly is not None:
        response = np.stack(
            [[_block_response(b, j, zinv) for j in range(model.n_inputs)] for b in model.poly]
        ).transpose(2, 0, 1)
    else:
        response = state_space_response(model.ss.A, model.ss.B, model.ss.C, model.ss.D, 1.0 / zinv)
    info: dict = {"structure": model.structure}
    kwargs: dict = {}
    if band == "delta":
        std_mag, std_phase = _delta_std(model.poly, cov, zinv, response)
        kwargs = linear_band(response, std_mag, std_phase, z_value(confidence)).as_kwargs()
    elif band == "montecarlo":
        if int(n_mc) != n_mc or n_mc < MIN_MC:
            raise ConfigError(f"n_mc must be an integer of at least {MIN_MC}, got {n_mc}")
        kwargs = _montecarlo_band(model, cov, zinv, response, int(n_mc), seed, confidence)
        info.update(n_mc=int(n_mc), seed=int(seed))
    return FrequencyResponse(
        freq_hz=freq,
        response=response,
        method="model",
        inputs=_names(model.inputs, model.n_inputs, "u"),
        outputs=_names(model.outputs, model.n_outputs, "y"),
        confidence=None if band is None else float(confidence),
        band_method=band,
        ts=float(model.ts),
        info=info,
        **kwargs,
    )


def state_space_response(a, b, c, d, z: np.ndarray) -> np.ndarray:
    """``C (z I - A)^-1 B + D`` at every ``z``, shape ``(n, ny, nu)``."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    nx = a.shape[0]
    d = np.asarray(d, dtype=float)
    if nx == 0:
        return np.broadcast_to(d.astype(complex), (z.shape[0], *d.shape)).copy()
    m = z[:, None, None] * np.eye(nx) - a
    x = np.linalg.solve(m, np.broadcast_to(np.asarray(b, dtype=complex), (z.shape[0], *b.shape)))
    return np.asarray(c, dtype=float) @ x + d


def _names(channels, n: int, prefix: str) -> list[str]:
    if len(channels) == n:
        return [ch.column for ch in channels]
    return [f"{prefix}{k + 1}" for k in range(n)]


def _checked_covariance(model: Model) -> np.ndarray | None:
    """The parameter covariance of a polynomial model, or None when there is none."""
    if model.poly is None or model.covariance is None or model.covariance.size == 0:
        return None
    d = model.parameter_vector().size
    cov = np.asarray(model.covariance, dtype=float)
    if cov.shape != (d, d):
        raise InputDataError(
            f"model covariance has shape {cov.shape} but the parameter vector has {d} entries"
        )
    if not np.all(np.isfinite(cov)):
        raise InputDataError("model covariance contains NaN or infinite values")
    return 0.5 * (cov + cov.T)


def _qpoly(coeffs: np.ndarray, zinv: np.ndarray) -> np.ndarray:
    """``sum_k coeffs[k] zinv^k`` (a polynomial in ``q^-1``) by Horner's scheme."""
    return np.polynomial.polynomial.polyval(zinv, np.asarray(coeffs, dtype=float))


def _block_response(block: PolyBlock, j: int, zinv: np.ndarray) -> np.ndarray:
    num = zinv ** block.nk[j] * _qpoly(block.B[j], zinv)
    return num / (_qpoly(block.A, zinv) * _qpoly(block.F[j], zinv))


def _block_layout(block: PolyBlock) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray]]:
    """Indices of ``a``, ``b_j`` and ``f_j`` in the block's parameter vector."""
    o = block.orders
    na, nb, nc, nd, nf = o["na"], o["nb"], o["nc"], o["nd"], o["nf"]
    a_idx = np.arange(na)
    b_idx, start = [], na
    for n in nb:
        b_idx.append(np.arange(start, start + n))
        start += n
    start += nc + nd
    f_idx = []
    for n in nf:
        f_idx.append(np.arange(start, start + n))
        start += n
    return a_idx, b_idx, f_idx


def _block_offsets(blocks: list[PolyBlock]) -> list[int]:
    sizes = [b.parameter_vector().size for b in blocks]
    return np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int).tolist()


def _pair_jacobian(block: PolyBlock, j: int, zinv: np.ndarray, g: np.ndarray):
    """Complex ``dG_ij / dtheta`` on the parameters that enter ``G_ij``, and their indices."""
    a_idx, b_idx, f_idx = _block_layout(block)
    av, fv = _qpoly(block.A, zinv), _qpoly(block.F[j], zinv)
    na, nb, nf = a_idx.size, b_idx[j].size, f_idx[j].size
    k_a = np.arange(1, na + 1)
    k_b = np.arange(nb) + block.nk[j]
    k_f = np.arange(1, nf + 1)
    cols = [
        -(zinv[:, None] ** k_a) * (g / av)[:, None],
        zinv[:, None] ** k_b / (av * fv)[:, None],
        -(zinv[:, None] ** k_f) * (g / fv)[:, None],
    ]
    return np.concatenate(cols, axis=1), np.concatenate([a_idx, b_idx[j], f_idx[j]])


def _delta_std(blocks, cov, zinv, response) -> tuple[np.ndarray, np.ndarray]:
    """Delta-method standard deviations of ``|G|`` and of the phase (radians)."""
    std_mag = np.zeros(response.shape)
    std_phase = np.zeros(response.shape)
    for i, (block, off) in enumerate(zip(blocks, _block_offsets(blocks), strict=True)):
        for j in range(len(block.B)):
            g = response[:, i, j]
            jac, idx = _pair_jacobian(block, j, zinv, g)
            p = cov[np.ix_(off + idx, off + idx)]
            jr, ji = jac.real, jac.imag
            c_rr = np.einsum("nk,kl,nl->n", jr, p, jr)
            c_ii = np.einsum("nk,kl,nl->n", ji, p, ji)
            c_ri = np.einsum("nk,kl,nl->n", jr, p, ji)
            re, im = g.real, g.imag
            mag2 = re**2 + im**2
            # an enormous covariance overflows to inf: an infinitely wide band, not a warning
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                var_mag = (re**2 * c_rr + 2 * re * im * c_ri + im**2 * c_ii) / mag2
                var_phase = (im**2 * c_rr - 2 * re * im * c_ri + re**2 * c_ii) / mag2**2
            std_mag[:, i, j] = np.sqrt(np.clip(var_mag, 0.0, None))
            std_phase[:, i, j] = np.sqrt(np.clip(var_phase, 0.0, None))
    return std_mag, std_phase


def _draws(theta: np.ndarray, cov: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` draws from ``N(theta, cov)`` (``cov`` positive semi-definite; eigen-factor)."""
    w, v = np.linalg.eigh(cov)
    factor = v * np.sqrt(np.clip(w, 0.0, None))
    rng = np.random.default_rng(seed)
    return theta + rng.standard_normal((n, theta.size)) @ factor.T


def _montecarlo_band(model, cov, zinv, response, n_mc, seed, confidence) -> dict:
    blocks = model.poly
    draws = _draws(model.parameter_vector(), cov, n_mc, seed)
    lo_q, hi_q = 50.0 * (1.0 - confidence), 50.0 * (1.0 + confidence)
    shape = response.shape
    keys = ("std_mag", "std_phase", "mag_lo", "mag_hi", "ph_lo", "ph_hi")
    out = {k: np.zeros(shape) for k in keys}
    finite = np.ones(shape, dtype=bool)
    deg = max(max(len(b.A), *(len(f) for f in b.F), *(len(bb) for bb in b.B)) for b in blocks)
    zpow = zinv[None, :] ** np.arange(deg)[:, None]
    for i, (block, off) in enumerate(zip(blocks, _block_offsets(blocks), strict=True)):
        a_idx, b_idx, f_idx = _block_layout(block)
        theta = draws[:, off : off + block.parameter_vector().size]
        ones = np.ones((n_mc, 1))
        av = np.hstack([ones, theta[:, a_idx]]) @ zpow[: a_idx.size + 1]
        for j in range(len(block.B)):
            bv = theta[:, b_idx[j]] @ zpow[: b_idx[j].size]
            fv = np.hstack([ones, theta[:, f_idx[j]]]) @ zpow[: f_idx[j].size + 1]
            with np.errstate(divide="ignore", invalid="ignore"):
                g = zinv ** block.nk[j] * bv / (av * fv)
            mag = np.abs(g)
            dev = np.angle(g * np.conj(response[:, i, j]))
            finite[:, i, j] = np.all(np.isfinite(g), axis=0)
            out["std_mag"][:, i, j] = np.std(mag, axis=0, ddof=1)
            out["std_phase"][:, i, j] = np.degrees(np.std(dev, axis=0, ddof=1))
            out["mag_lo"][:, i, j], out["mag_hi"][:, i, j] = np.percentile(mag, [lo_q, hi_q], 0)
            out["ph_lo"][:, i, j], out["ph_hi"][:, i, j] = np.percentile(dev, [lo_q, hi_q], 0)
    phase = np.degrees(unwrap_phase(response))
    ph_lo, ph_hi = np.degrees(out["ph_lo"]), np.degrees(out["ph_hi"])
    with np.errstate(divide="ignore"):
        mag_db_low = 20.0 * np.log10(out["mag_lo"])
        mag_db_high = 20.0 * np.log10(out["mag_hi"])
    valid = finite & (np.maximum(np.abs(ph_lo), np.abs(ph_hi)) < MC_PHASE_LIMIT_DEG)
    return {
        "std_mag": out["std_mag"],
        "std_phase": out["std_phase"],
        "mag_db_low": mag_db_low,
        "mag_db_high": mag_db_high,
        "phase_deg_low": phase + ph_lo,
        "phase_deg_high": phase + ph_hi,
        "band_valid": valid,
    }
