"""N4SID and MOESP on long records: the Hankel compression, the fit and the bootstrap in passes.

:func:`sysdiag.identify.subspace.estimators.fit_subspace` (in memory, the reference) already
compresses the data by a sequential QR of the block-Hankel matrix; here the blocks of a pass
feed it (each block with the ``2s - 1`` samples before it, so that every Hankel column is
formed once), and the blocks' factors are stacked and re-triangularised. Then, in passes:

1. the pooled means (and digests);
2. the ``R`` factor; the order, the matrices and the Kalman gain follow from it as in memory;
3. the one-step and simulation errors, each record's initial state fitted on its first window
   (:func:`~sysdiag.model.statespace.fit_initial_state`; the window is held back until it is
   complete), their sums of squares for the fit figures, and the lagged products of the
   simulation errors for the bootstrap's Yule-Walker noise model;
4. the residual bootstrap (:mod:`sysdiag.identify.subspace.covariance`): the whitened noise
   rows it will draw are known before it runs (the same seeded generator), so one pass
   computes the whitened noise and keeps only those rows; the replicates then run in memory on
   the records' first samples (at most ``MAX_BOOTSTRAP_SAMPLES``), as in memory.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import linalg
from scipy.signal import lfilter

from sysdiag.data import IOData
from sysdiag.errors import ConfigError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.criteria import sse_criteria
from sysdiag.identify.streamed.passes import StreamedRecords, moment_pass
from sysdiag.identify.subspace.covariance import (
    MAX_BOOTSTRAP_SAMPLES,
    SIEVE_BURN_IN,
    SIEVE_ORDER,
    SIEVE_SAMPLES_PER_LAG,
    replicate_covariance,
)
from sysdiag.identify.subspace.estimators import (
    METHODS,
    SEGMENT_SAMPLES,
    _refit,
    _remove_initial_response,
    choose_block_rows,
    fit_info,
    system_from_r,
)
from sysdiag.identify.subspace.hankel import hankel_columns, r_factor
from sysdiag.model.ss_parameters import LAYOUT
from sysdiag.model.statespace import X0_WINDOW_MAX, simulate_discrete_ss
from sysdiag.model.types import Model, StateSpaceBlock


def fit_subspace_streamed(
    records: StreamedRecords,
    cfg: IdentifyConfig,
    remove_mean: bool,
    progress: Callable | None = None,
):
    """Estimate an innovations-form state-space model of long records by MOESP or N4SID.

    Parameters
    ----------
    records : StreamedRecords
        The estimation records.
    cfg : IdentifyConfig
        As for :func:`sysdiag.identify.subspace.estimators.fit_subspace`.
    remove_mean : bool
        Remove the pooled means.
    progress : callable, optional
        ``progress(done, total)`` in Hankel columns while compressing.

    Returns
    -------
    model : Model
        The fields of :func:`~sysdiag.identify.subspace.estimators.fit_subspace`'s model.
    residual_mean : list of float
        Mean one-step error per output (initial state fitted).
    first : FirstPass
        The first pass (means, digests).
    """
    method = cfg.structure
    if method not in METHODS:
        raise ConfigError(f"identify.structure: {method!r} is not a subspace method {METHODS}")
    m, l = records.nu, records.ny  # noqa: E741
    lengths = records.lengths
    s = choose_block_rows(lengths, m, l, cfg.block_rows, cfg.order)
    first = moment_pass(records, [0], [0], 0)
    means = first.pooled_means()
    levels = means if remove_mean else np.zeros_like(means)
    records.levels = (levels[l:], levels[:l])
    r, n_columns = _r_factor(records, s, progress)
    _blocks, sv, n, ss, noise_info, warnings = system_from_r(r, n_columns, s, m, l, cfg, method)
    order = max(1, min(SIEVE_ORDER, sum(lengths) // SIEVE_SAMPLES_PER_LAG))
    fit, noise, res_mean, acf = _summary(records, ss, order)
    cov, cov_info = None, None
    if cfg.bootstrap > 0:

        def refit(recs: list[IOData]) -> StateSpaceBlock:
            return _refit(recs, s, n, method, cfg.stabilize)

        cov, cov_info = _bootstrap(records, ss, refit, cfg, acf, order)
        if cov is None:
            warnings.append(f"no parameter covariance: {cov_info['note']}")
    n_rec = len(records.streams)
    info = fit_info(method, s, n, cfg, sv, n_columns, noise_info, n_rec, cov_info, warnings)
    model = Model(
        structure="ss",
        ts=records.ts,
        inputs=list(records.inputs),
        outputs=list(records.outputs),
        ss=ss,
        noise_variance=noise,
        covariance=cov,
        fit=fit,
        info=info,
    )
    return model, res_mean, first


def _r_factor(records: StreamedRecords, s: int, progress) -> tuple[np.ndarray, int]:
    """:func:`~sysdiag.identify.subspace.hankel.r_factor` of the centred records, a pass."""
    total = sum(hankel_columns(n, s) for n in records.lengths)
    acc, done = None, 0
    for _r, b in records.blocks(lead=2 * s - 1):
        u, y = records.centred(b)
        cols = hankel_columns(u.shape[0], s)
        if cols == 0:
            continue
        part, _ = r_factor([(u, y)], s)
        acc = part if acc is None else np.triu(np.linalg.qr(np.vstack([acc, part]), mode="r"))
        done += cols
        if progress is not None:
            progress(done, total)
    sign = np.where(np.diag(acc) < 0, -1.0, 1.0)
    return acc * sign[:, None], total


def _errors(records: StreamedRecords, ss: StateSpaceBlock):
    """Per record and chunk: ``(r, y, e, e_sim, raw_sum)``, the one-step and simulation errors
    of :func:`~sysdiag.identify.subspace.estimators.prediction_errors` and
    ``simulation_errors`` (each record's first window held back until its initial state is
    fitted), and the sum of the one-step errors from a zero initial state (the errors of
    :func:`sysdiag.model.simulate.residuals`)."""
    systems = [(*ss.predictor(), True), (ss.A, ss.B, ss.C, ss.D, False)]
    lengths = records.lengths
    state: dict = {}
    for r, b in records.blocks(lead=0):
        u, y = records.centred(b)
        if b.start == 0:
            state = {"x": [np.zeros(ss.A.shape[0]) for _ in systems], "held": []}
            head = min(lengths[r], X0_WINDOW_MAX)
        errs = []
        for k, (a, bb, c, d, with_output) in enumerate(systems):
            err = np.empty_like(y)
            x = state["x"][k]
            with np.errstate(all="ignore"):
                for t0 in range(0, y.shape[0], SEGMENT_SAMPLES):
                    seg = slice(t0, t0 + SEGMENT_SAMPLES)
                    drive = np.hstack([u[seg], y[seg]]) if with_output else u[seg]
                    y_hat, x = simulate_discrete_ss(a, bb, c, d, drive, x0=x)
                    np.subtract(y[seg], y_hat, out=err[seg])
            state["x"][k] = x
            errs.append(err)
        if state["held"] is not None:
            state["held"].append((y, *errs))
            if sum(h[0].shape[0] for h in state["held"]) < head and b.start + b.n < lengths[r]:
                continue
            y, *errs = (np.vstack(parts) for parts in zip(*state["held"], strict=True))
            state["held"] = None
            raw_sum = errs[0].sum(axis=0)
            for (a, _bb, c, _d, _w), err in zip(systems, errs, strict=True):
                _remove_initial_response(a, c, err[:head])
        else:
            raw_sum = errs[0].sum(axis=0)
        yield r, y, errs[0], errs[1], raw_sum


class _Autocorrelation:
    """Lagged products ``sum_t x_t x_{t+k}`` (k <= order) of one record's channels, and the sums
    that centre them on the record's mean afterwards."""

    def __init__(self, order: int, ny: int):
        self.order = order
        self.p = np.zeros((order + 1, ny))
        self.total = np.zeros(ny)
        self.n = 0
        self.head = np.zeros((0, ny))
        self.tail = np.zeros((0, ny))

    def add(self, x: np.ndarray) -> None:
        z = np.vstack([self.tail, x])
        lt = self.tail.shape[0]
        for k in range(self.order + 1):
            lo = max(lt, k)
            if lo < z.shape[0]:
                self.p[k] += np.einsum("ij,ij->j", z[lo:], z[lo - k : z.shape[0] - k])
        self.total += x.sum(axis=0)
        self.n += x.shape[0]
        if self.head.shape[0] < self.order:
            self.head = np.vstack([self.head, x[: self.order - self.head.shape[0]]])
        self.tail = z[max(z.shape[0] - self.order, 0) :].copy()

    def centred(self) -> tuple[np.ndarray, np.ndarray]:
        """``r[k]`` of the record less its mean, per channel, and the mean."""
        mu = self.total / self.n
        r = np.zeros_like(self.p)
        for k in range(self.order + 1):
            if k >= self.n:
                continue
            first = (
                self.total - self.tail[self.tail.shape[0] - k :].sum(axis=0) if k else self.total
            )
            last = self.total - self.head[:k].sum(axis=0)
            r[k] = self.p[k] - mu * (first + last) + (self.n - k) * mu * mu
        return r, mu


def _summary(records: StreamedRecords, ss: StateSpaceBlock, order: int):
    """fit_summary's figures and the simulation errors' autocorrelations, in one pass."""
    n, m, l = ss.A.shape[0], ss.B.shape[1], ss.C.shape[0]  # noqa: E741
    n_params = n * (2 * l + m) + l * m
    ete = np.zeros((l, l))
    sse_sim, sum_e, sum_y, ss_y = np.zeros(l), np.zeros(l), np.zeros(l), np.zeros(l)
    acf = [_Autocorrelation(order, l) for _ in records.streams]
    rows = 0
    with np.errstate(all="ignore"):
        for r, y, e, e_sim, raw_sum in _errors(records, ss):
            ete += e.T @ e
            sum_e += raw_sum
            sse_sim += np.einsum("ij,ij->j", e_sim, e_sim)
            sum_y += y.sum(axis=0)
            ss_y += np.einsum("ij,ij->j", y, y)
            acf[r].add(e_sim)
            rows += y.shape[0]
        fit = sse_criteria(np.diag(ete).copy(), rows, n_params)
        den = np.sqrt(np.maximum(ss_y - sum_y**2 / rows, 0.0))
        fit["fit_percent_prediction"] = (100.0 * (1.0 - np.sqrt(np.diag(ete)) / den)).tolist()
        fit["fit_percent_simulation"] = (100.0 * (1.0 - np.sqrt(sse_sim) / den)).tolist()
        fit["fit_percent"] = fit["fit_percent_prediction"]
        fit["initial_state"] = "estimated"
        dof = max(rows - n_params / l, 1.0)
        return fit, ete / dof, (sum_e / rows).tolist(), acf


class _DrawnRows:
    """The rows of the pooled whitened noise that the bootstrap draws (``white[idx]``)."""

    def __init__(self, n_rows: int, index: np.ndarray, rows: np.ndarray):
        self.shape = (n_rows, rows.shape[1])
        self.index, self.rows = index, rows

    def __getitem__(self, idx):
        return self.rows[np.searchsorted(self.index, idx)]


def _used_lengths(lengths: list[int], max_samples: int) -> list[int]:
    """Record lengths after covariance._cut."""
    total = sum(lengths)
    if total <= max_samples:
        return list(lengths)
    return [max(1, int(n * max_samples / total)) for n in lengths]


def _bootstrap(records: StreamedRecords, ss: StateSpaceBlock, refit, cfg, acf, order: int):
    """:func:`sysdiag.identify.subspace.covariance.bootstrap_covariance`, the noise streamed."""
    lengths = records.lengths
    n_tot = sum(lengths)
    used_n = _used_lengths(lengths, MAX_BOOTSTRAP_SAMPLES)
    info = {
        "method": "residual (sieve) bootstrap: AR-whitened output noise resampled, replicates "
        "re-estimated and aligned to the model's state basis",
        "replicates": int(cfg.bootstrap),
        "succeeded": 0,
        "seed": int(cfg.bootstrap_seed),
        "samples_used": int(sum(used_n)),
        "scale": sum(used_n) / n_tot,
        "parameters": LAYOUT,
        "note": "",
    }
    n = ss.A.shape[0]
    if n and np.max(np.abs(np.linalg.eigvals(ss.A))) >= 1.0:
        info["note"] = "unstable model: no bootstrap covariance"
        return None, info
    centred = [a.centred() for a in acf]
    if not all(np.all(np.isfinite(rr)) and np.all(np.isfinite(mu)) for rr, mu in centred):
        info["note"] = "non-finite simulation errors: no bootstrap covariance"
        return None, info
    r_all = sum(rr for rr, _ in centred)
    polys = []
    for i in range(records.ny):
        rk = r_all[:, i]
        if not rk[0] > 0:
            polys.append(np.concatenate([[1.0], np.zeros(order)]))
        else:
            polys.append(np.concatenate([[1.0], linalg.solve_toeplitz(rk[:-1], -rk[1:])]))
    info["noise_ar_order"] = order
    draws = np.random.default_rng(cfg.bootstrap_seed)
    index = np.unique(
        np.concatenate(
            [
                draws.integers(0, n_tot, k + SIEVE_BURN_IN)
                for _ in range(cfg.bootstrap)
                for k in used_n
            ]
        )
    )
    white = _DrawnRows(
        n_tot, index, _whitened_rows(records, ss, polys, [mu for _, mu in centred], index)
    )
    u0, y0 = records.levels
    used = []
    for stream, k in zip(records.streams, used_n, strict=True):
        rec = stream.read(0, k)
        used.append(IOData(rec.u - u0, rec.y - y0, rec.ts, rec.inputs, rec.outputs, rec.t0))
    return replicate_covariance(
        ss, used, polys, white, cfg.bootstrap_seed, cfg.bootstrap, refit, info
    )


def _whitened_rows(records, ss, polys, means, index: np.ndarray) -> np.ndarray:
    """Rows `index` of the pooled whitened noise ``A_i(q) (v_i - mean)`` less its mean, a pass."""
    ny = records.ny
    out = np.zeros((index.size, ny))
    total, offset = np.zeros(ny), 0
    starts = {int(k) for k in np.cumsum([0, *records.lengths[:-1]])}
    zi: list = []
    for r, _y, _e, e_sim, _s in _errors(records, ss):
        if offset in starts:  # a record's first chunk: the filters start from rest
            zi = [np.zeros(p.size - 1) for p in polys]
        v = e_sim - means[r]
        w = np.empty_like(v)
        for i, p in enumerate(polys):
            w[:, i], zi[i] = lfilter(p, [1.0], v[:, i], zi=zi[i])
        lo, hi = np.searchsorted(index, [offset, offset + w.shape[0]])
        out[lo:hi] = w[index[lo:hi] - offset]
        total += w.sum(axis=0)
        offset += w.shape[0]
    return out - total / offset
