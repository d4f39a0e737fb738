"""Least-squares frequency-domain (LSFD) residues of given poles, and the MAC.

See :mod:`sysdiag.modal.lscf` for the residue model used for mode shapes.

Smoothed estimates
------------------
A non-parametric FRF is, in expectation, the true one smoothed by the estimator's spectral
window: in the lag domain its impulse response is multiplied by the estimator's lag kernel
``rho(tau)`` (:mod:`sysdiag.frequency.resolution`; for a Welch H1 with white input the Welch
cross spectrum is exactly ``sum_tau rho(tau) R_yu(tau) e^(-j w tau ts)``). Given the kernel and
the sample time, a mode's response column is that of its smoothed impulse response,

    g(f) = ts sum_{tau >= 1} rho(tau) (z e^(-j w ts))^tau,   z = exp(lambda ts),

which is ``ts z / (e^(j w ts) - z)``, about ``1 / (j w - lambda)`` near the pole, without
smoothing: the residues keep the units of the continuous model, and the fitted poles are those
of the unsmoothed system (the leakage bias of the damping is removed).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sysdiag.errors import InputDataError

#: Frequencies off the FFT grid of the kernel by less than this (in bins) use the FFT.
FFT_GRID_TOL = 1e-6
#: Frequencies per block of the direct (off-grid) evaluation of a smoothed column.
DIRECT_BLOCK = 256

#: Powers of ``jw`` of the LSFD residual terms.
DEFAULT_RESIDUALS = (-2, 0, 2)


def mac(phi1: np.ndarray, phi2: np.ndarray) -> float:
    """Modal assurance criterion ``|phi1^H phi2|^2 / (|phi1|^2 |phi2|^2)``."""
    a, b = np.ravel(phi1), np.ravel(phi2)
    den = np.vdot(a, a).real * np.vdot(b, b).real
    return float(abs(np.vdot(a, b)) ** 2 / den) if den > 0 else 0.0


def _as_frf(freq_hz, H) -> tuple[np.ndarray, np.ndarray]:
    f = np.asarray(freq_hz, dtype=float).ravel()
    h = np.asarray(H, dtype=complex)
    if h.ndim == 1:
        h = h[:, None, None]
    elif h.ndim == 2:
        h = h[:, :, None]
    if h.ndim != 3 or h.shape[0] != f.size:
        raise InputDataError(
            f"FRF of shape {np.shape(H)} does not match {f.size} frequencies "
            "(expected (n,), (n, ny) or (n, ny, nu))"
        )
    if not (np.all(np.isfinite(f)) and np.all(np.isfinite(h))):
        raise InputDataError("the FRF or its frequencies contain NaN or infinite values")
    return f, h


@dataclass(frozen=True)
class Smoothing:
    """The smoothing of a non-parametric FRF estimate (see the module docstring).

    Attributes
    ----------
    kernel : ndarray
        Lag kernel ``rho(0), rho(1), ...`` (``rho(0) = 1``).
    ts : float
        Sample time of the data in s.
    """

    kernel: np.ndarray
    ts: float

    @property
    def resolution_hz(self) -> float:
        """Equivalent bandwidth ``1 / (ts sum_tau rho(tau))`` (sum over all lags) of the
        spectral window: ``1.5 fs / nperseg`` for a Hann Welch estimate, ``fs / M`` for spa."""
        k = np.asarray(self.kernel, dtype=float)
        return float(1.0 / (self.ts * (2.0 * k.sum() - k[0])))

    def evaluator(self, freq_hz: np.ndarray):
        """A function ``z -> g(f)`` (complex array over ``freq_hz``) for this smoothing."""
        rho = np.asarray(self.kernel, dtype=float).copy()
        rho[0] = 0.0  # the sum starts at tau = 1
        n, ts = rho.size, float(self.ts)
        tau = np.arange(n)
        bins = freq_hz * ts * n
        k = np.rint(bins).astype(int)
        if np.all(np.abs(bins - k) < FFT_GRID_TOL) and np.all((k >= 0) & (k < n)):
            return lambda z: ts * np.fft.fft(rho * z**tau)[k]
        blocks = [
            np.exp(-2j * np.pi * np.outer(freq_hz[i : i + DIRECT_BLOCK], tau) * ts)
            for i in range(0, freq_hz.size, DIRECT_BLOCK)
        ]
        return lambda z: ts * np.concatenate([e @ (rho * z**tau) for e in blocks])


def modal_basis(
    freq_hz: np.ndarray,
    poles: np.ndarray,
    residuals: tuple[int, ...] = DEFAULT_RESIDUALS,
    smoothing: Smoothing | None = None,
    evaluator=None,
) -> np.ndarray:
    """Columns of the LSFD model: per pole ``g1 + g2`` and ``j (g1 - g2)`` (``g1`` the pole's
    response, ``g2`` its conjugate's, real coefficients ``Re R``, ``Im R``), then ``(jw)^q``.

    Parameters
    ----------
    freq_hz : ndarray, shape (n,)
    poles : ndarray of complex
        Continuous poles ``lambda_k`` (``Im > 0``), rad/s.
    residuals : tuple of int, optional
        Powers ``q`` of the residual terms.
    smoothing : Smoothing, optional
        The estimate's smoothing: pole columns of the smoothed impulse response.
    evaluator : callable, optional
        ``smoothing.evaluator(freq_hz)``, when it is reused over many calls.

    Returns
    -------
    ndarray of complex, shape (n, 2 n_poles + len(residuals))
    """
    jw = 2j * np.pi * freq_hz
    if smoothing is not None and evaluator is None:
        evaluator = smoothing.evaluator(freq_hz)
    cols = []
    for lk in np.asarray(poles, dtype=complex).ravel():
        if evaluator is None:
            g1, g2 = 1.0 / (jw - lk), 1.0 / (jw - np.conj(lk))
        else:
            z = np.exp(lk * smoothing.ts)
            g1, g2 = evaluator(z), evaluator(np.conj(z))
        cols += [g1 + g2, 1j * (g1 - g2)]
    cols += [jw.astype(complex) ** q for q in residuals]
    return np.column_stack(cols) if cols else np.zeros((freq_hz.size, 0), complex)


def lsfd_residues(
    freq_hz,
    H,
    poles: np.ndarray,
    residuals: tuple[int, ...] = DEFAULT_RESIDUALS,
    smoothing: Smoothing | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares frequency-domain fit of the residues of given poles.

    Parameters
    ----------
    freq_hz : array_like, shape (n,)
        Frequencies of the FRF.
    H : array_like, shape (n,), (n, ny) or (n, ny, nu)
        FRF.
    poles : array_like of complex
        Continuous poles ``lambda_k`` (one per conjugate pair, ``Im > 0``), rad/s.
    residuals : tuple of int, optional
        Powers ``q`` of the real residual terms ``E_q (jw)^q``.
    smoothing : Smoothing, optional
        The smoothing of a non-parametric estimate: the poles' columns are those of the
        smoothed impulse responses (see the module docstring).

    Returns
    -------
    residues : ndarray, shape (n_poles, ny, nu), complex
    synthesized : ndarray, shape (n, ny, nu), complex
        The fitted FRF.
    """
    f, h = _as_frf(freq_hz, H)
    lam = np.asarray(poles, dtype=complex).ravel()
    basis = modal_basis(f, lam, residuals, smoothing)
    a = np.vstack([basis.real, basis.imag])
    scale = np.linalg.norm(a, axis=0)
    scale[scale == 0] = 1.0
    n, ny, nu = h.shape
    rhs = h.reshape(n, ny * nu)
    b = np.vstack([rhs.real, rhs.imag])
    coef = np.linalg.lstsq(a / scale, b, rcond=None)[0] / scale[:, None]
    nm = lam.size
    res = (coef[0 : 2 * nm : 2] + 1j * coef[1 : 2 * nm : 2]).reshape(nm, ny, nu)
    synth = (basis @ coef).reshape(n, ny, nu)
    return res, synth
