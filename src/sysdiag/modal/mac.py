"""The modal assurance criterion between two sets of mode shapes, and the AutoMAC.

``MAC[i, j] = |phi_i^H psi_j|^2 / ((phi_i^H phi_i) (psi_j^H psi_j))``: 1 for shapes that are
proportional (any complex scale), 0 for orthogonal ones. Two test days, or a test against a
model, compare by the MAC matrix of their shapes over the same degrees of freedom; the AutoMAC
(a set against itself) shows how distinguishable the measured shapes are (its off-diagonal
terms are small for a well-placed set of sensors).

Mode shapes are the columns of an ``(n_dof, n_modes)`` complex array; those of an LSCF fit
are its selected modes' LSFD residues (:func:`shapes_from_lscf`).
"""

from __future__ import annotations

import numpy as np

from sysdiag.errors import InputDataError

#: Shapes whose squared norm is below this are treated as zero (MAC 0 against anything).
ZERO_NORM = 1e-300


def _shapes(phi, name: str) -> np.ndarray:
    a = np.asarray(phi, dtype=complex)
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.size == 0:
        raise InputDataError(f"{name}: mode shapes must be an (n_dof, n_modes) array")
    if not np.all(np.isfinite(a)):
        raise InputDataError(f"{name}: mode shapes contain NaN or infinite values")
    return a


def mac_matrix(phi, psi=None) -> np.ndarray:
    """The MAC matrix between the columns of ``phi`` and those of ``psi``.

    Parameters
    ----------
    phi : array_like, shape (n_dof, n_a)
        Mode shapes of the first set, one per column.
    psi : array_like, shape (n_dof, n_b), optional
        Mode shapes of the second set; default ``phi`` (the AutoMAC).

    Returns
    -------
    ndarray, shape (n_a, n_b)
        Values in ``[0, 1]``.

    Raises
    ------
    InputDataError
        Arrays that are not 2-D, not finite, or of different numbers of degrees of freedom.
    """
    a = _shapes(phi, "phi")
    b = a if psi is None else _shapes(psi, "psi")
    if a.shape[0] != b.shape[0]:
        raise InputDataError(
            f"mode shapes over {a.shape[0]} and {b.shape[0]} degrees of freedom cannot be "
            "compared (the MAC needs the same degrees of freedom in both sets)"
        )
    cross = np.abs(a.conj().T @ b) ** 2
    na = np.einsum("ij,ij->j", a.conj(), a).real
    nb = np.einsum("ij,ij->j", b.conj(), b).real
    den = np.outer(na, nb)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(den > ZERO_NORM, cross / np.where(den > ZERO_NORM, den, 1.0), 0.0)
    return np.clip(out, 0.0, 1.0)


def auto_mac(phi) -> np.ndarray:
    """The AutoMAC of one set of shapes (:func:`mac_matrix` of ``phi`` with itself)."""
    return mac_matrix(phi)


def shapes_from_lscf(selected: list[dict]) -> np.ndarray:
    """Mode shapes of LSCF's selected modes as an ``(n_dof, n_modes)`` complex array.

    Parameters
    ----------
    selected : list of dict
        :attr:`sysdiag.modal.lscf.LscfResult.selected`; each mode's ``mode_shape`` is a list
        of ``[re, im]`` over the ``ny * nu`` channel pairs (outputs outer).

    Returns
    -------
    ndarray of complex, shape (ny * nu, n_modes)
    """
    if not selected:
        return np.zeros((0, 0), dtype=complex)
    cols = [np.array([complex(re, im) for re, im in m["mode_shape"]]) for m in selected]
    return np.column_stack(cols)


def diagonal_drop(reference, current) -> np.ndarray:
    """Per mode, ``1 - MAC`` between the reference shape and the current one (paired by
    column).

    Parameters
    ----------
    reference, current : array_like, shape (n_dof, n_modes)

    Returns
    -------
    ndarray, shape (n_modes,)
        0 for an unchanged shape, up to 1.
    """
    a, b = _shapes(reference, "reference"), _shapes(current, "current")
    if a.shape != b.shape:
        raise InputDataError(f"mode shape sets of shapes {a.shape} and {b.shape} do not pair up")
    return 1.0 - np.diag(mac_matrix(a, b))


def mac_table(matrix, labels_a=None, labels_b=None) -> dict:
    """A JSON-ready form of a MAC matrix: ``rows``, ``columns`` and ``values``.

    Parameters
    ----------
    matrix : array_like, shape (n_a, n_b)
    labels_a, labels_b : list of str, optional
        Mode labels (default ``mode1`` ...).
    """
    m = np.asarray(matrix, dtype=float)
    rows = list(labels_a or [f"mode{k + 1}" for k in range(m.shape[0])])
    cols = list(labels_b or [f"mode{k + 1}" for k in range(m.shape[1])])
    return {"rows": rows, "columns": cols, "values": m.tolist()}
