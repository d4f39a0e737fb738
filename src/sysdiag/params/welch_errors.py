"""The random errors of Welch H1 lines near a resonance: first-order theory and simulation.

:func:`first_order_errors` is the covariance, pseudo-covariance and mean of the lines' errors
from Isserlis' theorem (:mod:`sysdiag.params.resonance_fit` explains it). It holds for many
averages: on 100 s nozzle records (19 segments of 5000 samples) it predicts the spread of the
fitted fn exactly. With the few averages a 20 s record leaves once the segment resolves the
resonance (3 segments of 5000 samples at 50 % overlap; ``bode``'s default for the nozzle is 5
at 75 %, 2.9 effective averages), the ratio ``S_yu / S_uu`` is far from linear in its segments
and the spread of fn is 2.2 times the first-order one. So the
errors are simulated: ``n_rep`` records of a white Gaussian input through the fitted curve (its
ZOH image from rest when the input was held, else its band-limited response), plus white output
noise of the fitted level, each estimated by the same Welch settings at the fit's lines
(:func:`simulate_h1_errors`). The fit keeps its first-order weights; its parameter covariance,
its bias and the reference distribution of its chi-square come from the replicates.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy import optimize
from scipy import signal as sps

if TYPE_CHECKING:
    from sysdiag.params.resonance_fit import EstimateModel

#: Replicates simulated per batch (memory: batch x segments x nperseg floats per channel).
BATCH = 25
#: Welch segments are correlated through the response over this many decay times ...
MEMORY_DECAY_TIMES = 4.0
#: ... up to this many segments apart.
MAX_SEGMENT_LAG = 4
#: The noise level's correction ``n_d / (n_d - 1)`` is held at its value below this n_d.
MIN_AVERAGES = 1.5


def first_order_errors(model: EstimateModel, theta, std):
    """First-order errors ``e = H1 - E[S_yu] / E[S_uu]`` of the Welch lines of ``model``.

    Parameters
    ----------
    model : EstimateModel
        The lines and the Welch estimator.
    theta : array_like
        The curve ``(g, fn_hz, zeta)``.
    std : ndarray
        The frf's standard deviation of ``|H|`` at the lines (fixes the output-noise level).

    Returns
    -------
    cov, pseudo : ndarray of complex, shape (n, n)
        ``E[e_k conj(e_l)]`` and ``E[e_k e_l]``.
    mean : ndarray of complex, shape (n,)
        The ratio's O(1 / segments) bias from overlapping segments.
    noise_var : float
        White output-noise variance per unit input variance.
    """
    win = model.window
    w, size, step, k_seg = win.data_window, win.data_window.size, max(win.step, 1), win.segments
    memory = MEMORY_DECAY_TIMES / (2 * np.pi * theta[1] * theta[2] * model.ts)
    n_shift = int(min(max(k_seg - 1, 0), MAX_SEGMENT_LAG, (size + memory) // step))
    span = size + n_shift * step
    ph = np.exp(-2j * np.pi * np.outer(model.f, np.arange(span)) * model.ts)
    phi = [ph * np.pad(w, (d * step, span - size - d * step)) for d in range(n_shift + 1)]
    reach = span - size
    first = np.conj(phi[0][:, :size])
    xlags = np.arange(-(reach + size - 1), span)

    def psi(x):  # sum_t' x[t - t'] conj(phi0_l[t']) for t in [-reach, span)
        conv = sps.fftconvolve(x[0][xlags % x[1]][None, :], first, axes=1)
        return conv[:, size - 1 : size - 1 + reach + span]

    def shifted(p, d):  # the same for the segment d steps later: a shift and a phase
        shift = d * step
        turn = np.exp(2j * np.pi * model.f * model.ts * shift)[:, None]
        return p[:, reach - shift : reach - shift + span] * turn

    ph_h, ph_r = (psi(model.impulse(theta, span, sq)) for sq in (False, True))
    e0 = float(np.sum(w**2))
    hbar = np.diag(phi[0] @ shifted(ph_h, 0).T) / e0
    cov, pseudo, noise, bias = 0, 0, 0, 0
    for d in range(n_shift + 1):
        a, b = phi[0], phi[d]
        uu = a @ np.conj(b).T
        yu = a @ shifted(ph_h, d).T  # E[Y^0_k conj(U^d_l)]
        uy = np.conj(b @ shifted(ph_h, 0).T).T  # E[U^0_k conj(Y^d_l)]
        vv = a @ shifted(ph_r, d).T - yu * np.conj(hbar)[None, :] - hbar[:, None] * uy
        vv += hbar[:, None] * np.conj(hbar)[None, :] * uu
        vu0d = yu - hbar[:, None] * uu  # E[V^0_k U^d_l*]
        vud0 = np.conj(uy).T - hbar[:, None] * np.conj(uu).T  # E[V^d_k U^0_l*]
        c, p, q = vv * np.conj(uu), vu0d * vud0.T, np.abs(uu) ** 2
        weight = 1.0 if d == 0 else 1.0 - d / k_seg
        cov = cov + weight * (c if d == 0 else c + np.conj(c).T)
        pseudo = pseudo + weight * (p if d == 0 else p + p.T)
        noise = noise + weight * (q if d == 0 else q + q.T)
        if d:  # the ratio's O(1/K) bias: the input power of overlapping segments
            bias = bias - weight * (
                np.diag(vu0d) * np.conj(np.diag(uu)) + np.diag(vud0) * np.diag(uu)
            )
    scale = k_seg * e0**2
    cov, pseudo, noise, bias = cov / scale, pseudo / scale, noise / scale, bias / scale
    # The band's coherence leaves n_d - 1 of Welch's n_d (1 / diag(noise)) averages to the
    # residual: its noise level is low by (n_d - 1) / n_d.
    n_d = max(1.0 / float(np.diag(noise)[0].real), MIN_AVERAGES)
    lam = _noise_level(np.diag(cov).real, np.diag(noise).real, std) * n_d / (n_d - 1.0)
    return cov + lam * noise, pseudo, bias, lam


def _noise_level(leak: np.ndarray, unit: np.ndarray, std: np.ndarray) -> float:
    """The white output noise's level ``lam``: the per-line variances ``leak + lam unit`` fitted
    to the measured ``2 std^2`` in log (each line's estimate has about the same relative error)."""
    var = 2 * std**2
    ok = np.isfinite(var) & (var > 0)
    if not ok.any():
        return 0.0
    leak, unit, var = leak[ok], unit[ok], var[ok]

    def cost(x):
        return float(np.sum(np.log((leak + np.exp(x) * unit) / var) ** 2))

    x0 = float(np.log(np.median(var / unit)))
    res = optimize.minimize_scalar(cost, bounds=(x0 - 40.0, x0 + 5.0), method="bounded")
    return float(np.exp(res.x))


def _output(model, theta, u: np.ndarray) -> np.ndarray:
    """The fitted curve's sampled response to ``u`` (rows: records), from rest."""
    from sysdiag.params.resonance_fit import _zoh

    g, fn, zeta = theta
    if model.hold:
        ad, bd, c, d = _zoh(2 * np.pi * fn, zeta, model.p, model.ts)
        num, den = sps.ss2tf(ad, bd[:, None], c[None, :], np.array([[d]]))
        return sps.lfilter(g * num[0], den, u, axis=1)
    h, n = model.impulse(theta, 1)
    lags = np.arange(-(n // 2), n // 2)
    y = sps.fftconvolve(u, h[lags % n][None, :], axes=1)
    return y[:, n // 2 : n // 2 + u.shape[1]]


def _lines(x: np.ndarray, basis: np.ndarray, size: int, step: int) -> np.ndarray:
    """Windowed DFT of every segment at the lines: ``(records, segments, lines)``."""
    seg = np.lib.stride_tricks.sliding_window_view(x, size, axis=1)[:, ::step]
    seg = seg - seg.mean(axis=-1, keepdims=True)  # detrend="constant"
    return seg @ basis


def simulate_h1_errors(model, theta, noise_var: float, n_rep: int, seed: int) -> np.ndarray:
    """H1 at the fit's lines minus the first-order expectation, for ``n_rep`` replicates.

    Parameters
    ----------
    model : EstimateModel
        The lines and the Welch estimator (window, step, segments, records).
    theta : array_like
        The fitted curve ``(g, fn_hz, zeta)``.
    noise_var : float
        White output-noise variance per unit input variance.
    n_rep : int
        Replicates.
    seed : int
        Seed of ``numpy.random.default_rng``.

    Returns
    -------
    ndarray of complex, shape (n_rep, lines)
    """
    win = model.window
    w, size, step = win.data_window, win.data_window.size, max(win.step, 1)
    records = max(win.records, 1)
    per_record = max(win.segments // records, 1)
    n = (per_record - 1) * step + size
    basis = w[:, None] * np.exp(-2j * np.pi * np.outer(np.arange(size), model.f) * model.ts)
    rng = np.random.default_rng(seed)
    out = []
    for start in range(0, n_rep, BATCH):
        r = min(BATCH, n_rep - start)
        u = rng.standard_normal((r * records, n))
        y = _output(model, theta, u) + np.sqrt(noise_var) * rng.standard_normal(u.shape)
        uk, yk = _lines(u, basis, size, step), _lines(y, basis, size, step)
        s_yu = np.sum((yk * np.conj(uk)).reshape(r, -1, model.f.size), axis=1)
        s_uu = np.sum((np.abs(uk) ** 2).reshape(r, -1, model.f.size), axis=1)
        out.append(s_yu / s_uu)
    return np.concatenate(out) - model(theta)[None, :]
