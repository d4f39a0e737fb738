"""ARX regressor matrices for one output (MISO block), from one or several records.

Column layout (the parameter order of :class:`sysdiag.model.types.PolyBlock`)::

    phi(t) = [-y(t-1) ... -y(t-na),  u_1(t-nk_1) ... u_1(t-nk_1-nb_1+1),  ...,  u_nu(...)]

so that ``y(t) = phi(t) theta + e(t)`` with ``theta = [a_1..a_na, b_1 (input 1), ..., b_nu]``.
Each record contributes the rows ``t = n_start .. N_r - 1`` (``n_start`` at least the maximal
lag, so that no row reaches before the start of its record); rows of several records are stacked
and never mix samples of two records. Matrices are built column by column from slices (no loop
over samples) into Fortran-ordered float64 arrays, ready for an in-place LAPACK QR. The Gram
matrices of the same columns (:func:`arx_gram`, and any cross-Gram of lagged columns through
:func:`lag_products` and :func:`gram_from_products`) come from one pass over the channels
without building the matrix (:mod:`sysdiag.identify.kernels`).

The module also diagnoses why a regressor cannot be used: too few samples, non-finite data, or
rank deficiency (an input not persistently exciting of the order the model needs).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sysdiag.data import IOData, check_records
from sysdiag.errors import ConfigError, EstimationError, InputDataError

_EPS = np.finfo(float).eps
#: Smallest relative singular value threshold of :func:`numerical_rank`.
RANK_RTOL_FLOOR = 1e-12

#: One record for a MISO block: the output (N,) and the inputs (N, nu).
Record = tuple[np.ndarray, np.ndarray]


def per_input(value: int | Sequence[int] | None, n_inputs: int, default: int, name: str) -> list:
    """Expand an order given as one integer (all inputs) or a per-input list.

    Parameters
    ----------
    value : int, list of int or None
        The configured order; None gives `default` for every input.
    n_inputs : int
        Number of inputs.
    default : int
        Value used when `value` is None.
    name : str
        Config field name, for the error message.

    Returns
    -------
    list of int
        One entry per input.

    Raises
    ------
    ConfigError
        A list whose length is not the number of inputs, or a negative entry.
    """
    if value is None:
        out = [int(default)] * n_inputs
    elif isinstance(value, int | np.integer):
        out = [int(value)] * n_inputs
    else:
        out = [int(v) for v in value]
        if len(out) != n_inputs:
            raise ConfigError(
                f"identify.{name} has {len(out)} entries but the data have {n_inputs} inputs",
                hint=f"give one integer for all inputs or one entry per input for {name}",
            )
    if any(v < 0 for v in out):
        raise ConfigError(f"identify.{name} must be >= 0, got {out}")
    return out


def max_lag(na: int, nb: Sequence[int], nk: Sequence[int]) -> int:
    """Largest lag in the regressor: ``max(na, nk_j + nb_j - 1)`` over inputs with ``nb_j > 0``.

    Parameters
    ----------
    na : int
        Number of output lags.
    nb, nk : sequence of int
        Number of input coefficients and input delay, per input.

    Returns
    -------
    int
        The first sample index whose regressor lies entirely inside the record.
    """
    lags = [k + b - 1 for b, k in zip(nb, nk, strict=True) if b > 0]
    return max([int(na), *lags, 0])


def n_columns(na: int, nb: Sequence[int]) -> int:
    """Number of parameters ``na + sum(nb)`` of a MISO ARX block."""
    return int(na) + int(sum(nb))


def as_records(datas: IOData | Sequence[IOData]) -> list[IOData]:
    """Normalise one record or a list of records, checking they are compatible.

    Parameters
    ----------
    datas : IOData or sequence of IOData
        The estimation data (several records = multi-experiment data).

    Returns
    -------
    list of IOData
        At least one record, all with the same channels count and sample time.

    Raises
    ------
    InputDataError
        No record, no input or no output channel, records with different channel counts or
        sample times (:func:`sysdiag.data.check_records`; records are numbered from 1).
        Non-finite samples are found later, from the factorisation.
    """
    records = [datas] if isinstance(datas, IOData) else list(datas)
    if not records:
        raise InputDataError("no data record given to the estimator")
    first = records[0]
    if first.y.shape[1] == 0:
        raise InputDataError(
            "the dataset has no output channel", hint="mark at least one column as an output"
        )
    if first.u.shape[1] == 0:
        raise InputDataError(
            "the dataset has no input channel",
            hint="mark at least one column as an input (the estimators need an input)",
        )
    check_records(records)
    return records


def output_records(records: Sequence[IOData], output: int) -> list[Record]:
    """The ``(y_i, u)`` arrays of output `output` from every record (views, no copies)."""
    return [(rec.y[:, output], rec.u) for rec in records]


def usable_rows(records: Sequence[Record], n_start: int) -> int:
    """Number of regressor rows: ``sum(max(N_r - n_start, 0))`` over the records."""
    return int(sum(max(y.shape[0] - n_start, 0) for y, _ in records))


def arx_regressor(
    records: Sequence[Record],
    na: int,
    nb: Sequence[int],
    nk: Sequence[int],
    *,
    n_start: int | None = None,
    with_target: bool = True,
    extra_rows: int = 0,
) -> np.ndarray:
    """Stacked ARX regressor ``[Phi | y]`` of one output, Fortran-ordered float64.

    Parameters
    ----------
    records : sequence of (y, u)
        Per record the output ``y`` (N,) and the inputs ``u`` (N, nu).
    na : int
        Number of output lags (columns ``-y(t-1) .. -y(t-na)``).
    nb, nk : sequence of int
        Per input the number of coefficients and the delay (columns ``u_j(t-nk_j) ..
        u_j(t-nk_j-nb_j+1)``).
    n_start : int, optional
        First sample of each record used as a row; at least (and by default) :func:`max_lag`.
        A larger value gives a common sample range to models of different orders.
    with_target : bool, optional
        Append ``y(t)`` as the last column (default True).
    extra_rows : int, optional
        Zero rows appended at the bottom (room for regularisation rows).

    Returns
    -------
    ndarray, shape (M + extra_rows, d + with_target)
        ``M = sum(N_r - n_start)`` rows and ``d = na + sum(nb)`` regressor columns.

    Raises
    ------
    ValueError
        `n_start` below the maximal lag, or per-input lists of the wrong length.
    """
    nu = records[0][1].shape[1] if records else 0
    if len(nb) != nu or len(nk) != nu:
        raise ValueError(f"nb and nk need {nu} entries (one per input)")
    lag0 = max_lag(na, nb, nk)
    n_start = lag0 if n_start is None else int(n_start)
    if n_start < lag0:
        raise ValueError(f"n_start = {n_start} is below the maximal lag {lag0}")
    d = n_columns(na, nb)
    m = usable_rows(records, n_start)
    out = np.zeros((m + extra_rows, d + int(with_target)), dtype=np.float64, order="F")
    r0 = 0
    for y, u in records:
        n = y.shape[0]
        if n <= n_start:
            continue
        fill_rows(out[r0 : r0 + n - n_start], y, u, na, nb, nk, n_start, n, with_target)
        r0 += n - n_start
    return out


def fill_rows(out, y, u, na, nb, nk, t0: int, t1: int, with_target: bool = True) -> None:
    """Write the regressor rows ``t = t0 .. t1-1`` of one record into ``out`` (column slices).

    Parameters
    ----------
    out : ndarray, shape (>= t1 - t0, d + with_target)
        Destination (its first ``t1 - t0`` rows are written).
    y, u : ndarray
        The record's output (N,) and inputs (N, nu).
    na, nb, nk
        Orders as in :func:`arx_regressor`.
    t0, t1 : int
        Sample range, ``t0 >=`` :func:`max_lag`.
    with_target : bool, optional
        Also write ``y(t)`` in column ``d``.
    """
    m = t1 - t0
    for i in range(1, na + 1):
        np.negative(y[t0 - i : t1 - i], out=out[:m, i - 1])
    c = na
    for j in range(len(nb)):
        for lag in range(nk[j], nk[j] + nb[j]):
            out[:m, c] = u[t0 - lag : t1 - lag, j]
            c += 1
    if with_target:
        out[:m, c] = y[t0:t1]


def column_slices(na: int, nb: Sequence[int]) -> list[slice]:
    """Column ranges of the regressor: ``[a-block, b-block of input 1, ...]``."""
    out = [slice(0, na)]
    c = na
    for b in nb:
        out.append(slice(c, c + b))
        c += b
    return out


def input_lag_block(records: Sequence[Record], j: int, lags: Sequence[int], n_start: int):
    """The lagged block ``[u_j(t - l) for l in lags]`` over the stacked rows (for diagnostics).

    Parameters
    ----------
    records : sequence of (y, u)
        As in :func:`arx_regressor`.
    j : int
        Input index.
    lags : sequence of int
        Lags of the columns.
    n_start : int
        First sample of each record (at least ``max(lags)``).

    Returns
    -------
    ndarray, shape (M, len(lags))
    """
    m = usable_rows(records, n_start)
    out = np.empty((m, len(lags)), order="F")
    r0 = 0
    for y, u in records:
        n = y.shape[0]
        if n <= n_start:
            continue
        r1 = r0 + n - n_start
        for c, lag in enumerate(lags):
            out[r0:r1, c] = u[n_start - lag : n - lag, j]
        r0 = r1
    return out


def numerical_rank(matrix: np.ndarray, rtol: float | None = None) -> int:
    """Rank of a (column-scaled) matrix from its singular values.

    Columns are scaled to unit norm first (so that units do not matter); a singular value
    counts when it exceeds ``rtol * s_max`` with ``rtol = max(shape) * eps`` by default, never
    below ``RANK_RTOL_FLOOR``. An all-zero column counts as rank deficiency.

    Parameters
    ----------
    matrix : ndarray, shape (m, n)
        A regressor block or its triangular factor.
    rtol : float, optional
        Relative threshold.

    Returns
    -------
    int
    """
    a = np.asarray(matrix, dtype=float)
    if a.size == 0:
        return 0
    norms = np.linalg.norm(a, axis=0)
    nz = norms > 0
    if not np.any(nz):
        return 0
    a = a[:, nz] / norms[nz]
    if a.shape[0] > 4 * a.shape[1]:
        a = np.linalg.qr(a, mode="r")
    s = np.linalg.svd(a, compute_uv=False)
    tol = max(max(matrix.shape) * _EPS if rtol is None else rtol, RANK_RTOL_FLOOR)
    return int(np.sum(s > tol * s[0]))


def _orders_text(na: int, nb: Sequence[int], nk: Sequence[int]) -> str:
    one = len(set(nb)) == 1 and len(set(nk)) == 1
    return f"ARX(na={na}, nb={nb[0] if one else nb}, nk={nk[0] if one else nk})"


def check_sample_count(records: Sequence[Record], na, nb, nk, n_start: int) -> int:
    """Usable rows, or :class:`EstimationError` when they do not exceed the parameter count."""
    d = n_columns(na, nb)
    m = usable_rows(records, n_start)
    if m <= d:
        total = sum(y.shape[0] for y, _ in records)
        raise EstimationError(
            f"{_orders_text(na, nb, nk)} has {d} parameters per output and needs at least "
            f"{d + 1} usable samples ({n_start + d + 1} samples in one record, whose first "
            f"{n_start} only feed the regressor); the data give {m} usable of {total} samples "
            f"in {len(records)} record(s)",
            hint="use a longer record or lower orders",
        )
    return m


def check_finite(records: Sequence[Record], names: Sequence[str]) -> None:
    """Raise :class:`InputDataError` naming the first record and channel with NaN or inf."""
    for r, (y, u) in enumerate(records):
        if not np.all(np.isfinite(y)):
            raise InputDataError(f"record {r + 1}: output '{names[0]}' has NaN or infinite samples")
        bad = np.flatnonzero(~np.all(np.isfinite(u), axis=0))
        if bad.size:
            raise InputDataError(
                f"record {r + 1}: input '{names[1 + bad[0]]}' has NaN or infinite samples",
                hint="repair or cut the record (sysdiag acquire repairs gaps)",
            )


def diagnose_rank(records, na, nb, nk, n_start, r, names: Sequence[str]) -> None:
    """Raise an :class:`EstimationError` naming why the regressor with factor ``r`` is singular.

    Checks, in order: each input's own lagged block (its numerical rank is the persistent
    excitation order found, ``nb_j`` the order needed), the output's lagged block, each input's
    excitation order ``na + nb_j`` (needed with noise-free data), and otherwise reports the
    rank of the whole regressor.
    """
    d = r.shape[1]
    m = usable_rows(records, n_start)
    rtol = max(m, d) * _EPS
    cols = column_slices(na, nb)
    for j, sl in enumerate(cols[1:]):
        if nb[j] == 0:
            continue
        found = numerical_rank(r[:, sl], rtol)
        if found < nb[j]:
            raise EstimationError(
                f"input '{names[1 + j]}' is not persistently exciting of order {nb[j]} (needed "
                f"by nb = {nb[j]}): its lagged block has numerical rank {found}, i.e. it is "
                f"persistently exciting of order {found}",
                hint="use a richer excitation (PRBS, random noise, multisine with more lines) "
                "or lower nb",
            )
    if na and numerical_rank(r[:, cols[0]], rtol) < na:
        raise EstimationError(
            f"output '{names[0]}' is constant or too regular for na = {na}: its lagged block "
            f"has numerical rank {numerical_rank(r[:, cols[0]], rtol)}",
            hint="check the output channel, or lower na",
        )
    for j in range(len(nb)):
        need = na + nb[j]
        if nb[j] == 0 or need <= nb[j]:
            continue
        start = max(n_start, need - 1)
        found = numerical_rank(input_lag_block(records, j, range(need), start), rtol)
        if found < need:
            raise EstimationError(
                f"input '{names[1 + j]}' is persistently exciting of order {found} only; "
                f"{_orders_text(na, nb, nk)} needs order na + nb = {need} (the regressor is "
                "singular: noise-free data and too few frequencies in the input)",
                hint="use a richer excitation or lower orders",
            )
    rank = numerical_rank(r, rtol)
    raise EstimationError(
        f"the {_orders_text(na, nb, nk)} regressor of output '{names[0]}' is rank deficient "
        f"(numerical rank {rank} of {d} columns): some regressors are linear combinations of "
        "others",
        hint="lower the orders (noise-free data of a lower-order system), or remove inputs "
        "that duplicate each other",
    )


# --------------------------------------------------------------------------- Gram matrices


def arx_columns(na: int, nb: Sequence[int], nk: Sequence[int]) -> tuple[np.ndarray, ...]:
    """Channel, lag and sign of each column of ``[Phi | y]`` (channel 0 the output, ``j + 1``
    input ``j``): ``-y(t-1) .. -y(t-na)``, ``u_j(t-nk_j) ..``, then ``y(t)``.

    Returns
    -------
    ch, lag : ndarray of int, shape (d + 1,)
    sign : ndarray of float, shape (d + 1,)
    """
    ch = [0] * na
    lag = list(range(1, na + 1))
    sign = [-1.0] * na
    for j, (b, k) in enumerate(zip(nb, nk, strict=True)):
        ch += [j + 1] * b
        lag += list(range(k, k + b))
        sign += [1.0] * b
    return (
        np.array([*ch, 0], dtype=np.int64),
        np.array([*lag, 0], dtype=np.int64),
        np.array([*sign, 1.0]),
    )


def lag_products(
    channel_records: Sequence[tuple[np.ndarray, ...]],
    ch: np.ndarray,
    lag: np.ndarray,
    n_start: int,
    jit: bool | None = None,
) -> np.ndarray:
    """Lagged cross-products ``P[a, b, l1, l2] = sum_t x_a(t - l1) x_b(t - l2)`` summed over
    the records (rows ``n_start <= t < N_r`` of each), for the lags the columns use.

    Parameters
    ----------
    channel_records : sequence of tuple of ndarray
        Per record the channels, each (N_r,).
    ch, lag : ndarray of int
        Channel and lag of every column that a Gram matrix will be assembled from
        (:func:`gram_from_products`).
    n_start : int
        First row of each record, at least ``max(lag)``.
    jit : bool, optional
        Compiled kernel; default :func:`sysdiag.identify.kernels.use_jit`.

    Returns
    -------
    ndarray, shape (nc, nc, L, L)
    """
    from sysdiag.identify.kernels import block_size, kernel, use_jit

    jit = use_jit(jit, sum(chans[0].shape[0] for chans in channel_records))
    nc = len(channel_records[0])
    lo = np.full(nc, np.iinfo(np.int64).max // 2, dtype=np.int64)
    hi = np.full(nc, -1, dtype=np.int64)
    np.minimum.at(lo, ch, lag)
    np.maximum.at(hi, ch, lag)
    size = int(lag.max()) + 1 if lag.size else 1
    total = np.zeros((nc, nc, size, size))
    run = kernel("lag_products", jit)
    for chans in channel_records:
        n = chans[0].shape[0]
        if n <= n_start:
            continue
        out = np.zeros_like(total)
        run(tuple(chans), lo, hi, int(n_start), n, block_size(jit, n), out)
        total += out
    return total


def gram_from_products(products: np.ndarray, left, right) -> np.ndarray:
    """``sum_t z(t) phi(t)^T`` for the column sets ``left = (ch, lag, sign)`` and ``right``."""
    (c1, l1, s1), (c2, l2, s2) = left, right
    g = products[c1[:, None], c2[None, :], l1[:, None], l2[None, :]]
    return g * (s1[:, None] * s2[None, :])


def contiguous_channels(y: np.ndarray, u: np.ndarray, *more: np.ndarray) -> tuple:
    """``(y, [more...], u_1, .., u_nu)`` as contiguous float64 arrays (views when possible)."""
    cols = [y, *more, *(u[:, j] for j in range(u.shape[1]))]
    return tuple(np.ascontiguousarray(c, dtype=np.float64) for c in cols)


def arx_gram(
    records: Sequence[Record],
    na: int,
    nb: Sequence[int],
    nk: Sequence[int],
    n_start: int,
    jit: bool | None = None,
) -> np.ndarray:
    """Gram matrix ``[Phi | y]^T [Phi | y]`` of the stacked ARX regressor, in one pass over
    each record's channels (:func:`lag_products`; no regressor matrix).

    Parameters
    ----------
    records : sequence of (y, u)
        Per record the output (N,) and inputs (N, nu).
    na, nb, nk
        Orders as in :func:`arx_regressor`.
    n_start : int
        First sample of each record (at least :func:`max_lag`).
    jit : bool, optional
        Compiled kernel (default when numba is importable).

    Returns
    -------
    ndarray, shape (d + 1, d + 1)
    """
    cols = arx_columns(na, nb, nk)
    chans = [contiguous_channels(y, u) for y, u in records]
    return gram_from_products(lag_products(chans, cols[0], cols[1], n_start, jit), cols, cols)
