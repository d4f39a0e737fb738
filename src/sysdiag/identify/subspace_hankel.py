"""Data compression for subspace identification: the R factor of the block-Hankel data matrix.

For ``s`` block rows, ``m`` inputs and ``l`` outputs, column ``t`` of the data matrix ``H`` (one
column per window start, ``t = 0 .. N - 2s``) stacks::

    [ u(t+s) .. u(t+2s-1) | u(t) .. u(t+s-1) | y(t) .. y(t+s-1) | y(t+s) .. y(t+2s-1) ]
            U_f                   U_p                 Y_p                 Y_f

so that ``H`` has ``2 s (m + l)`` rows (SLICOT IB01MD's ordering for its MOESP variant, samples
time-major, channels inside a sample). We return the upper triangular ``R`` with
``H^T = Q R`` (``Q^T Q = I``), i.e. ``R^T R = H H^T``, computed by a sequential QR update over
chunks of columns: ``R <- qr([R; H_chunk^T])``. Neither ``H`` nor ``Q`` is formed: memory is
``O(chunk * 2s(m+l))``, independent of ``N``. Several records (experiments) contribute their own
columns; no window straddles two records. ``R`` is not scaled (no ``1/sqrt(N)``), as in SLICOT,
so that singular values computed from it are comparable with IB01AD's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import linalg

#: Hankel columns per chunk of the sequential QR update (memory ~ chunk * 2s(m+l) * 8 bytes).
CHUNK_COLUMNS = 10_000


def hankel_columns(n_samples: int, s: int) -> int:
    """Number of Hankel columns (windows of ``2s`` samples) in a record of `n_samples`."""
    return max(int(n_samples) - 2 * int(s) + 1, 0)


def hankel_chunk(u: np.ndarray, y: np.ndarray, s: int, start: int, stop: int) -> np.ndarray:
    """Columns ``start:stop`` of ``H``, transposed: shape ``(stop - start, 2s(m+l))``.

    Parameters
    ----------
    u, y : ndarray, shape (N, m) and (N, l)
        One record.
    s : int
        Block rows.
    start, stop : int
        Column range, ``0 <= start < stop <= N - 2s + 1``.

    Returns
    -------
    ndarray
        Row ``k`` is column ``start + k`` of ``H`` in the order ``[U_f, U_p, Y_p, Y_f]``.
    """
    nc = stop - start
    m, l = u.shape[1], y.shape[1]
    wu = sliding_window_view(u[start : stop + 2 * s - 1], 2 * s, axis=0)  # (nc, m, 2s)
    wy = sliding_window_view(y[start : stop + 2 * s - 1], 2 * s, axis=0)
    wu = wu.transpose(0, 2, 1).reshape(nc, 2 * s * m)  # time-major: u(t), u(t+1), ...
    wy = wy.transpose(0, 2, 1).reshape(nc, 2 * s * l)
    ms = m * s
    return np.hstack([wu[:, ms:], wu[:, :ms], wy[:, : l * s], wy[:, l * s :]])


def hankel_matrix(records: Sequence[tuple[np.ndarray, np.ndarray]], s: int) -> np.ndarray:
    """The full transposed data matrix ``H^T`` (all records' columns stacked); for tests only.

    Parameters
    ----------
    records : sequence of (u, y)
        Records as ``(N, m)`` and ``(N, l)`` arrays.
    s : int
        Block rows.

    Returns
    -------
    ndarray, shape (sum of N_k - 2s + 1, 2s(m+l))
    """
    parts = [hankel_chunk(u, y, s, 0, hankel_columns(len(u), s)) for u, y in records]
    return np.vstack(parts)


def r_factor(
    records: Sequence[tuple[np.ndarray, np.ndarray]],
    s: int,
    chunk_columns: int = CHUNK_COLUMNS,
    progress: Callable[[int, int | None], None] | None = None,
) -> tuple[np.ndarray, int]:
    """Upper triangular ``R`` (``R^T R = H H^T``) by a sequential QR update over chunks.

    Parameters
    ----------
    records : sequence of (u, y)
        Records as ``(N, m)`` and ``(N, l)`` arrays (same ``m``, ``l``); records shorter than
        ``2s`` samples contribute no column.
    s : int
        Block rows.
    chunk_columns : int, optional
        Hankel columns processed per QR update.
    progress : callable, optional
        ``progress(done, total)`` in Hankel columns after each chunk.

    Returns
    -------
    R : ndarray, shape (2s(m+l), 2s(m+l))
        Upper triangular with a non-negative diagonal (unique when ``H`` has full row rank).
    n_columns : int
        Number of Hankel columns ``sum_k (N_k - 2s + 1)``.
    """
    m, l = records[0][0].shape[1], records[0][1].shape[1]
    nr = 2 * s * (m + l)
    chunk = max(int(chunk_columns), 1)
    total = sum(hankel_columns(len(u), s) for u, _ in records)
    r = np.zeros((nr, nr))
    done = 0
    for u, y in records:
        ncol = hankel_columns(len(u), s)
        for start in range(0, ncol, chunk):
            stop = min(start + chunk, ncol)
            stacked = np.vstack([r, hankel_chunk(u, y, s, start, stop)])
            r = linalg.qr(stacked, mode="r", overwrite_a=True, check_finite=False)[0][:nr]
            done += stop - start
            if progress is not None:
                progress(done, total)
    sign = np.where(np.diag(r) < 0, -1.0, 1.0)
    return np.triu(r * sign[:, None]), total
