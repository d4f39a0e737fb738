"""The parameter vector of a state-space model, the one its ``covariance`` refers to.

``vec(A), vec(B), vec(C), vec(D), vec(K)``, each row-major (``K`` zero when the model has none).
The realisation is not unique: a covariance of these entries holds in the model's own state
basis (see :mod:`sysdiag.identify.subspace.covariance` for how a subspace model gets one).
"""

from __future__ import annotations

import numpy as np

from sysdiag.model.types import StateSpaceBlock

LAYOUT = "vec(A), vec(B), vec(C), vec(D), vec(K), row-major"


def _shapes(n: int, m: int, l: int) -> dict[str, tuple[int, int]]:  # noqa: E741
    return {"A": (n, n), "B": (n, m), "C": (l, n), "D": (l, m), "K": (n, l)}


def ss_parameter_vector(ss: StateSpaceBlock) -> np.ndarray:
    """``vec(A), vec(B), vec(C), vec(D), vec(K)`` of `ss` (row-major; ``K`` zero when absent).

    Parameters
    ----------
    ss : StateSpaceBlock
        The model.

    Returns
    -------
    ndarray, shape (n^2 + n m + l n + l m + n l,)
    """
    k = np.zeros((ss.A.shape[0], ss.C.shape[0])) if ss.K is None else ss.K
    return np.concatenate([np.ravel(x) for x in (ss.A, ss.B, ss.C, ss.D, k)])


def ss_parameter_count(n: int, m: int, l: int) -> int:  # noqa: E741
    """Length of :func:`ss_parameter_vector` for ``n`` states, ``m`` inputs, ``l`` outputs."""
    return sum(r * c for r, c in _shapes(n, m, l).values())


def ss_split(theta: np.ndarray, n: int, m: int, l: int) -> dict[str, np.ndarray]:  # noqa: E741
    """The matrices of a parameter vector (or of the last axis of a stack of them).

    Parameters
    ----------
    theta : ndarray, shape (..., d)
        One or several parameter vectors.
    n, m, l : int
        States, inputs, outputs.

    Returns
    -------
    dict of ndarray
        ``"A"`` of shape ``(..., n, n)``, ``"B"``, ``"C"``, ``"D"``, ``"K"`` likewise.
    """
    theta = np.asarray(theta, dtype=float)
    out, pos = {}, 0
    for key, (r, c) in _shapes(n, m, l).items():
        out[key] = theta[..., pos : pos + r * c].reshape(*theta.shape[:-1], r, c)
        pos += r * c
    return out


def ss_parameter_names(n: int, m: int, l: int) -> list[str]:  # noqa: E741
    """Names ``A[i,j]``, ``B[i,j]``, ... of :func:`ss_parameter_vector`'s entries (0-based)."""
    return [
        f"{key}[{i},{j}]"
        for key, (r, c) in _shapes(n, m, l).items()
        for i in range(r)
        for j in range(c)
    ]
