"""Least-squares frequency-domain (LSFD) residues of given poles, and the MAC.

See :mod:`sysdiag.modal.lscf` for the residue model used for mode shapes.
"""

from __future__ import annotations

import numpy as np

from sysdiag.errors import InputDataError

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


def lsfd_residues(
    freq_hz, H, poles: np.ndarray, residuals: tuple[int, ...] = DEFAULT_RESIDUALS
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

    Returns
    -------
    residues : ndarray, shape (n_poles, ny, nu), complex
    synthesized : ndarray, shape (n, ny, nu), complex
        The fitted FRF.
    """
    f, h = _as_frf(freq_hz, H)
    lam = np.asarray(poles, dtype=complex).ravel()
    jw = 2j * np.pi * f
    cols = []
    for lk in lam:
        g1, g2 = 1.0 / (jw - lk), 1.0 / (jw - np.conj(lk))
        cols += [g1 + g2, 1j * (g1 - g2)]
    cols += [jw.astype(complex) ** q for q in residuals]
    basis = np.column_stack(cols) if cols else np.zeros((f.size, 0), complex)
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
