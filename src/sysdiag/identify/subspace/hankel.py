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
from scipy import linalg

#: Hankel columns per chunk of the sequential QR update (memory ~ chunk * 2s(m+l) * 8 bytes).
CHUNK_COLUMNS = 2048


def hankel_columns(n_samples: int, s: int) -> int:
    """Number of Hankel columns (windows of ``2s`` samples) in a record.

    Parameters
    ----------
    n_samples : int
        Record length ``N``.
    s : int
        Block rows.

    Returns
    -------
    int
        ``max(N - 2s + 1, 0)``.
    """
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
    out = np.empty((stop - start, 2 * s * (u.shape[1] + y.shape[1])), order="F")
    _fill(out, u, y, s, start, stop - start)
    return out


def _fill(out: np.ndarray, u: np.ndarray, y: np.ndarray, s: int, start: int, nc: int) -> None:
    """Write Hankel columns ``start .. start+nc-1`` (transposed) into the rows of `out`."""
    m, l = u.shape[1], y.shape[1]  # noqa: E741
    col = 0
    for sig, width, offsets in ((u, m, range(s, 2 * s)), (u, m, range(s)), (y, l, range(s))):
        for i in offsets:
            out[:nc, col : col + width] = sig[start + i : start + i + nc]
            col += width
    for i in range(s, 2 * s):
        out[:nc, col : col + l] = y[start + i : start + i + nc]
        col += l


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
    m, l = records[0][0].shape[1], records[0][1].shape[1]  # noqa: E741
    nr = 2 * s * (m + l)
    chunk = max(int(chunk_columns), 1)
    total = sum(hankel_columns(len(u), s) for u, _ in records)
    # In-place Householder QR (LAPACK geqrf) of [R; H_chunk^T] held in one Fortran buffer.
    buf = np.zeros((nr + min(chunk, max(total, 1)), nr), order="F")
    geqrf = linalg.get_lapack_funcs("geqrf", (buf,))
    lwork = int(geqrf(buf, lwork=-1)[2][0])
    done = 0
    for u, y in records:
        ncol = hankel_columns(len(u), s)
        for start in range(0, ncol, chunk):
            nc = min(chunk, ncol - start)
            _fill(buf[nr:], u, y, s, start, nc)
            # a short last chunk is a row slice: geqrf then works on a copy, which is fine
            qr, _, _, info = geqrf(buf[: nr + nc], lwork=lwork, overwrite_a=1)
            if info != 0:  # pragma: no cover - LAPACK argument error
                raise RuntimeError(f"geqrf failed with info = {info}")
            buf[:nr] = np.triu(qr[:nr])
            done += nc
            if progress is not None:
                progress(done, total)
    r = buf[:nr].copy()
    sign = np.where(np.diag(r) < 0, -1.0, 1.0)
    return r * sign[:, None], total
