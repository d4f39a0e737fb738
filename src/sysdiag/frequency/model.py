"""Frequency response of an identified model with delta-method or Monte Carlo bands.

The response is evaluated directly from the model: for a polynomial block (see
:mod:`sysdiag.model.types`) with ``z^-1 = exp(-j 2 pi f ts)``::

    G_ij(z) = z^-nk_ij B_ij(z^-1) / (A_i(z^-1) F_ij(z^-1))

and for a state-space model ``G(z) = C (z I - A)^-1 B + D``.

Bands (models with a parameter covariance ``P``: polynomial models, and state-space models
whose covariance is that of :func:`~sysdiag.model.ss_parameters.ss_parameter_vector`, e.g. from
the subspace estimators' residual bootstrap):

``"delta"``
    The exact first derivatives of ``G_ij`` with respect to the block's parameters,
    ``dG/da_k = -z^-k G / A``, ``dG/db_k = z^-(k + nk) / (A F)`` (``k = 0..nb-1``),
    ``dG/df_k = -z^-k G / F`` (``c`` and ``d`` do not enter ``G``), stacked as the complex
    Jacobian ``J``; the 2 x 2 covariance of ``(Re G, Im G)`` is ``[Re J; Im J] P [Re J; Im J]^T``
    and the standard deviations of ``|G|`` and of the phase follow from the gradients
    ``(Re G, Im G) / |G|`` and ``(-Im G, Re G) / |G|^2``. The band is the linearised one of
    :func:`sysdiag.frequency.response.linear_band`. For a state space ``G = C R B + D`` with
    ``R = (z I - A)^-1``: ``dG_pq/dA_ik = (C R)_pi (R B)_kq``, ``dG_pq/dB_iq = (C R)_pi``,
    ``dG_pq/dC_pk = (R B)_kq``, ``dG_pq/dD_pq = 1`` (``K`` does not enter ``G``).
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
from sysdiag.model.ss_parameters import ss_parameter_count, ss_parameter_vector, ss_split
from sysdiag.model.statespace import state_space_response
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
        A band asked of a model without a parameter covariance.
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
            hint="plot without a band, or identify the model with its covariance "
            "(subspace models: identify.bootstrap > 0)",
        )
    if model.continuous is not None and band != "montecarlo":
        # a continuous-time model (identify --structure tf/greybox): exactly G(j w)
        from sysdiag.model.continuous import continuous_response_with_band

        response, std_mag, std_phase = continuous_response_with_band(model, freq, band, 0.0)
        kwargs = {}
        if band == "delta":
            band_ = linear_band(response, std_mag, std_phase, z_value(confidence))
            kwargs = band_.as_kwargs()
        info = {"structure": model.structure, "continuous": True}
        return _model_response(model, freq, response, band, confidence, info, kwargs)
    if model.poly is not None:
        response = np.stack(
            [[_block_response(b, j, zinv) for j in range(model.n_inputs)] for b in model.poly]
        ).transpose(2, 0, 1)
    else:
        response = state_space_response(model.ss.A, model.ss.B, model.ss.C, model.ss.D, 1.0 / zinv)
    info: dict = {"structure": model.structure}
    kwargs: dict = {}
    if band == "delta":
        if model.poly is not None:
            std_mag, std_phase = _delta_std(model.poly, cov, zinv, response)
        else:
            std_mag, std_phase = _ss_delta_std(model.ss, cov, 1.0 / zinv, response)
        kwargs = linear_band(response, std_mag, std_phase, z_value(confidence)).as_kwargs()
    elif band == "montecarlo":
        if int(n_mc) != n_mc or n_mc < MIN_MC:
            raise ConfigError(f"n_mc must be an integer of at least {MIN_MC}, got {n_mc}")
        kwargs = _montecarlo_band(model, cov, zinv, response, int(n_mc), seed, confidence)
        info.update(n_mc=int(n_mc), seed=int(seed))
    return _model_response(model, freq, response, band, confidence, info, kwargs)


def _model_response(model, freq, response, band, confidence, info, band_kwargs):
    """The :class:`FrequencyResponse` of ``model`` on ``freq`` with its band arrays."""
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
        **band_kwargs,
    )


def _names(channels, n: int, prefix: str) -> list[str]:
    if len(channels) == n:
        return [ch.column for ch in channels]
    return [f"{prefix}{k + 1}" for k in range(n)]


def _checked_covariance(model: Model) -> np.ndarray | None:
    """The parameter covariance of the model, or None when there is none."""
    if model.covariance is None or model.covariance.size == 0:
        return None
    if model.poly is not None:
        d = model.parameter_vector().size
    else:
        ss = model.ss
        d = ss_parameter_count(ss.A.shape[0], ss.B.shape[1], ss.C.shape[0])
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
            std_mag[:, i, j], std_phase[:, i, j] = _magnitude_phase_std(g, c_rr, c_ii, c_ri)
    return std_mag, std_phase


def _magnitude_phase_std(g, c_rr, c_ii, c_ri) -> tuple[np.ndarray, np.ndarray]:
    """Standard deviations of ``|g|`` and of its phase from the covariance of ``(Re g, Im g)``."""
    re, im = g.real, g.imag
    mag2 = re**2 + im**2
    # an enormous covariance overflows to inf: an infinitely wide band, not a warning
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        var_mag = (re**2 * c_rr + 2 * re * im * c_ri + im**2 * c_ii) / mag2
        var_phase = (im**2 * c_rr - 2 * re * im * c_ri + re**2 * c_ii) / mag2**2
    return np.sqrt(np.clip(var_mag, 0.0, None)), np.sqrt(np.clip(var_phase, 0.0, None))


def _ss_delta_std(ss, cov, z, response) -> tuple[np.ndarray, np.ndarray]:
    """Delta-method standard deviations of ``|G|`` and phase (radians) of a state space."""
    n, m, l = ss.A.shape[0], ss.B.shape[1], ss.C.shape[0]  # noqa: E741
    nf = z.shape[0]
    if n:
        res = np.linalg.inv(z[:, None, None] * np.eye(n) - ss.A)  # (nf, n, n)
        cr, rb = ss.C @ res, res @ ss.B  # (nf, l, n), (nf, n, m)
    else:
        cr, rb = np.zeros((nf, l, 0)), np.zeros((nf, 0, m))
    std_mag = np.zeros(response.shape)
    std_phase = np.zeros(response.shape)
    d = cov.shape[0]
    parts = {k: v.astype(int) for k, v in ss_split(np.arange(d), n, m, l).items()}
    for p in range(l):
        for q in range(m):
            jac = np.zeros((nf, d), dtype=complex)
            jac[:, parts["A"].ravel()] = (cr[:, p, :, None] * rb[:, None, :, q]).reshape(nf, -1)
            jac[:, parts["B"][:, q]] = cr[:, p, :]
            jac[:, parts["C"][p, :]] = rb[:, :, q]
            jac[:, parts["D"][p, q]] = 1.0
            jr, ji = jac.real, jac.imag
            c_rr = np.einsum("nk,kl,nl->n", jr, cov, jr)
            c_ii = np.einsum("nk,kl,nl->n", ji, cov, ji)
            c_ri = np.einsum("nk,kl,nl->n", jr, cov, ji)
            std_mag[:, p, q], std_phase[:, p, q] = _magnitude_phase_std(
                response[:, p, q], c_rr, c_ii, c_ri
            )
    return std_mag, std_phase


def _draws(theta: np.ndarray, cov: np.ndarray, n: int, seed: int) -> np.ndarray:
    """``n`` draws from ``N(theta, cov)`` (``cov`` positive semi-definite; eigen-factor)."""
    w, v = np.linalg.eigh(cov)
    factor = v * np.sqrt(np.clip(w, 0.0, None))
    rng = np.random.default_rng(seed)
    return theta + rng.standard_normal((n, theta.size)) @ factor.T


def _ss_draw_responses(ss, cov, z, n_mc: int, seed: int) -> np.ndarray:
    """Responses ``(n_mc, nf, ny, nu)`` of state spaces drawn from ``N(theta, cov)``."""
    n, m, l = ss.A.shape[0], ss.B.shape[1], ss.C.shape[0]  # noqa: E741
    mats = ss_split(_draws(ss_parameter_vector(ss), cov, n_mc, seed), n, m, l)
    out = np.empty((n_mc, z.shape[0], l, m), dtype=complex)
    for k in range(n_mc):
        with np.errstate(all="ignore"):
            out[k] = state_space_response(mats["A"][k], mats["B"][k], mats["C"][k], mats["D"][k], z)
    return out


def _montecarlo_band(model, cov, zinv, response, n_mc, seed, confidence) -> dict:
    lo_q, hi_q = 50.0 * (1.0 - confidence), 50.0 * (1.0 + confidence)
    shape = response.shape
    keys = ("std_mag", "std_phase", "mag_lo", "mag_hi", "ph_lo", "ph_hi")
    out = {k: np.zeros(shape) for k in keys}
    finite = np.ones(shape, dtype=bool)
    if model.poly is None:
        g_all = _ss_draw_responses(model.ss, cov, 1.0 / zinv, n_mc, seed)
        for i in range(shape[1]):
            for j in range(shape[2]):
                _mc_stats(out, finite, g_all[:, :, i, j], response, i, j, lo_q, hi_q)
        return _mc_result(out, finite, response)
    blocks = model.poly
    draws = _draws(model.parameter_vector(), cov, n_mc, seed)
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
            _mc_stats(out, finite, g, response, i, j, lo_q, hi_q)
    return _mc_result(out, finite, response)


def _mc_stats(out, finite, g, response, i, j, lo_q, hi_q) -> None:
    """Spread of the drawn responses ``g`` (``(n_mc, nf)``) of pair ``(i, j)`` into `out`."""
    with np.errstate(all="ignore"):
        mag = np.abs(g)
        dev = np.angle(g * np.conj(response[:, i, j]))
        finite[:, i, j] = np.all(np.isfinite(g), axis=0)
        out["std_mag"][:, i, j] = np.std(mag, axis=0, ddof=1)
        out["std_phase"][:, i, j] = np.degrees(np.std(dev, axis=0, ddof=1))
        out["mag_lo"][:, i, j], out["mag_hi"][:, i, j] = np.percentile(mag, [lo_q, hi_q], 0)
        out["ph_lo"][:, i, j], out["ph_hi"][:, i, j] = np.percentile(dev, [lo_q, hi_q], 0)


def _mc_result(out, finite, response) -> dict:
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
