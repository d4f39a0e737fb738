"""Output-error models on long records: one pass per Steiglitz-McBride and Gauss-Newton step.

The in-memory estimator (:func:`sysdiag.identify.pem.estimator.fit_pem` with structure
``"oe"``) is the reference, and every step here is its step on sums accumulated block by
block, with :func:`scipy.signal.lfilter`'s state carried across blocks (so each filtered signal
is the one a whole-record filter gives, bit for bit) and the last few filtered samples carried
for the shifted columns:

* start: the ARX fit of :func:`sysdiag.identify.pem.start.arx` from the first pass's moments
  (:func:`~sysdiag.identify.streamed.passes.moment_pass`, which also gives the means), then the
  Steiglitz-McBride iterations of :func:`~sysdiag.identify.pem.start.steiglitz_mcbride`, one
  pass each (``y/F`` and ``u/F`` filtered, their lagged moments solved by
  :func:`~sysdiag.identify.pem.start.solve_moments`);
* search: the Levenberg-Marquardt-damped Gauss-Newton of
  :func:`sysdiag.identify.pem.estimator.minimize`, the same tests and constants; a pass at a
  trial point gives its loss and the Gram matrix of ``[J, e]`` (the shifts of ``u/F`` and
  ``w/F``, :mod:`sysdiag.identify.pem.predictor`), whose Cholesky factor serves the next step
  when the trial is accepted (so one pass per iteration); a factor the Gram test refuses takes a
  pass of chunked Householder QR of the Jacobian instead.

One input per output (the multi-input start back-fits the inputs, many passes); one start (the
requested one: ``starts`` asking for several is noted in ``info["warnings"]``).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from sysdiag.errors import EstimationError
from sysdiag.identify.arx import gram_factor
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.criteria import sse_criteria
from sysdiag.identify.pem.estimator import (
    covariance,
    damped_gauss_newton,
    orders_from_config,
)
from sysdiag.identify.pem.predictor import QR_CHUNK, combine, stabilize_poly
from sysdiag.identify.pem.start import SMB_MAX_ITER, SMB_TOL, solve_moments, wants_multi_start
from sysdiag.identify.regressors import gram_from_products, lag_products
from sysdiag.identify.streamed.arx import output_columns
from sysdiag.identify.streamed.passes import (
    StreamedRecords,
    first_row,
    moment_pass,
    stream_jit,
)
from sysdiag.model.types import Model, PolyBlock, PolyOrders


def _filter(b, a, x: np.ndarray, zi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``lfilter(b, a, x)`` continued from state ``zi`` (of length ``max(len(a), len(b)) - 1``)."""
    if zi.size == 0:
        return np.asarray(b, float)[0] / a[0] * x, zi
    return lfilter(b, a, x, zi=zi)


def _state(b, a) -> np.ndarray:
    return np.zeros(max(len(a), len(b)) - 1)


def _delayed(u: np.ndarray, lead: int, n: int, nk: int) -> np.ndarray:
    """``u(t - nk)`` for the block's own ``n`` samples (zero before the record's start)."""
    i0 = lead - nk
    if i0 >= 0:
        return u[i0 : i0 + n]
    return np.concatenate([np.zeros(-i0), u[: n + i0]])


class _Point:
    """One pass at a parameter point: its loss, and the factor of its Jacobian on demand."""

    def __init__(self, polys: PolyBlock, sse: float, sum_e: float, gram, search):
        self.polys, self.sse, self.sum_e, self.gram, self._search = polys, sse, sum_e, gram, search
        self._factor = None

    def factor(self) -> tuple[np.ndarray, np.ndarray]:
        """``R`` and ``Q^T e`` of the Jacobian (the Gram path, else a QR pass)."""
        if self._factor is None:
            got = None
            if self.gram is not None and np.all(np.isfinite(self.gram)):
                got = gram_factor(self.gram)
            r_aug = got[0] if got is not None else self._search.qr_pass(self.polys)
            self._factor = combine([r_aug], self._search.columns)
        return self._factor


class _Search:
    """The passes of one output's OE fit (one input)."""

    def __init__(
        self, records: StreamedRecords, output: int, orders: PolyOrders, jit: bool, init: str
    ):
        self.records, self.i, self.orders, self.jit = records, output, orders, jit
        self.init = init
        nb, nf, nk = orders.nb[0], orders.nf[0], orders.nk[0]
        self.nb, self.nf, self.nk = nb, nf, nk
        # Jacobian columns (predictor.gradient_signals): -q^-k u/F (b), +q^-k w/F (f)
        self.columns = [(0, k, -1.0) for k in range(nk, nk + nb)]
        self.columns += [(1, k, 1.0) for k in range(1, nf + 1)]
        self.pad = max([k for _, k, _ in self.columns], default=0)
        self.y_ss = 0.0
        self.n = sum(records.lengths)

    # -- Steiglitz-McBride -------------------------------------------------------------------
    def smb_moments(self, f: np.ndarray, start: int) -> np.ndarray:
        """Moments of ``F (y/F) = B (u/F)`` (start.steiglitz_mcbride's regression), a pass."""
        cols = output_columns(0, 1, self.nf, [self.nb], [self.nk])
        ch = np.array([c[0] for c in cols], dtype=np.int64)
        lag = np.array([c[1] for c in cols], dtype=np.int64)
        total = None
        state: dict = {}
        for _r, b in self.records.blocks(lead=0):
            u, y = self.records.centred(b)
            if b.start == 0:
                state = {"zy": _state([1.0], f), "zu": _state([1.0], f), "tail": np.zeros((0, 2))}
            yf, state["zy"] = _filter([1.0], f, y[:, self.i], state["zy"])
            uf, state["zu"] = _filter([1.0], f, u[:, 0], state["zu"])
            sig = np.vstack([state["tail"], np.column_stack([yf, uf])])
            lead = state["tail"].shape[0]
            state["tail"] = sig[-start:].copy() if start else np.zeros((0, 2))
            n0 = first_row(b.start, lead, start)
            if sig.shape[0] <= n0:
                continue
            chans = (np.ascontiguousarray(sig[:, 0]), np.ascontiguousarray(sig[:, 1]))
            p = lag_products([chans], ch, lag, n0, self.jit)
            total = p if total is None else total + p
        arrays = (ch, lag, np.array([c[2] for c in cols]))
        g = gram_from_products(total, arrays, arrays)
        return g[:-1, :]

    def start(self, first, levels) -> PolyBlock:
        """The Steiglitz-McBride start (start.initial_polys for SISO OE, ``init`` smb/auto)
        or the ARX one (``init`` arx)."""
        from sysdiag.identify.streamed.arx import centred_moments

        nb, nf, nk = self.nb, self.nf, self.nk
        cols = output_columns(self.i, self.records.ny, nf, [nb], [nk])
        gram = centred_moments(first, cols, levels)[0]
        th = solve_moments(gram[:-1, :]) if len(cols) > 1 else np.zeros(0)
        f = np.concatenate([[1.0], th[:nf]])
        bs = [th[nf:].copy()]
        if self.init == "arx":
            f = stabilize_poly(f)[0]
            return PolyBlock(np.ones(1), bs, np.ones(1), np.ones(1), [f], (nk,))
        f = stabilize_poly(f)[0]
        if nf and nb:
            start = max(nf, nk + nb - 1)
            theta = np.concatenate([f[1:], *bs])
            for _ in range(SMB_MAX_ITER):
                new = solve_moments(self.smb_moments(f, start))
                f = stabilize_poly(np.concatenate([[1.0], new[:nf]]))[0]
                bs = [new[nf:].copy()]
                new = np.concatenate([f[1:], *bs])
                change = np.linalg.norm(new - theta) / max(np.linalg.norm(new), 1e-300)
                theta = new
                if change < SMB_TOL:
                    break
        elif not nb:
            f = np.concatenate([[1.0], np.zeros(nf)])
        return PolyBlock(np.ones(1), bs, np.ones(1), np.ones(1), [f], (nk,))

    # -- prediction errors and the Jacobian ---------------------------------------------------
    def evaluate(self, polys: PolyBlock, gram: bool = True) -> _Point:
        """A pass: loss (and sum) of the errors at `polys`, and the Gram matrix of ``[J, e]``."""
        b, f = polys.B[0], polys.F[0]
        ch = np.array([c[0] for c in self.columns] + [2], dtype=np.int64)
        lag = np.array([c[1] for c in self.columns] + [0], dtype=np.int64)
        sse, sum_e, total = 0.0, 0.0, None
        for _r, _blk, e, x1, x2 in self._signals(b, f, with_jacobian=gram):
            sse += float(np.dot(e, e))
            sum_e += float(np.sum(e))
            if gram:
                chans = (x1, x2, np.concatenate([np.zeros(x1.size - e.size), e]))
                p = lag_products([chans], ch, lag, x1.size - e.size, self.jit)
                total = p if total is None else total + p
        self.y_ss = self._y_ss
        g = None
        if gram and total is not None:
            arrays = (ch, lag, np.ones(ch.size))
            g = gram_from_products(total, arrays, arrays)
        return _Point(polys, sse, sum_e, g, self)

    def _signals(self, b, f, with_jacobian: bool):
        """Per block: ``e = y - w`` (own samples) and, with the Jacobian, ``u/F`` and ``w/F``
        with the ``pad`` samples before the block (zeros before the record's start)."""
        nk, pad = self.nk, self.pad
        self._y_ss = 0.0
        for r, blk in self.records.blocks(lead=nk):
            u, y = self.records.centred(blk)
            n = blk.n
            if blk.start == 0:
                zw, z1, z2 = _state(b, f), _state([1.0], f), _state([1.0], f)
                t1, t2 = np.zeros(pad), np.zeros(pad)
            u_own, y_own = u[blk.lead :, 0], y[blk.lead :, self.i]
            self._y_ss += float(np.dot(y_own, y_own))
            if b.size:
                w, zw = _filter(b, f, _delayed(u[:, 0], blk.lead, n, nk), zw)
            else:
                w = np.zeros(n)
            e = y_own - w
            if not with_jacobian:
                yield r, blk, e, None, None
                continue
            x1, z1 = _filter([1.0], f, u_own, z1)
            x2, z2 = _filter([1.0], f, w, z2)
            x1 = np.concatenate([t1, x1])
            x2 = np.concatenate([t2, x2])
            t1, t2 = x1[x1.size - pad :].copy(), x2[x2.size - pad :].copy()
            yield r, blk, e, x1, x2

    def qr_pass(self, polys: PolyBlock) -> np.ndarray:
        """Triangular factor of ``[J, e]`` (unsigned columns) by chunked Householder QR."""
        b, f = polys.B[0], polys.F[0]
        d = len(self.columns)
        acc = None
        for _r, _blk, e, x1, x2 in self._signals(b, f, with_jacobian=True):
            sigs = (x1, x2)
            off = x1.size - e.size
            for r0 in range(0, e.size, QR_CHUNK * 8):
                r1 = min(e.size, r0 + QR_CHUNK * 8)
                m = np.empty((r1 - r0 + (0 if acc is None else acc.shape[0]), d + 1), order="F")
                top = 0 if acc is None else acc.shape[0]
                if acc is not None:
                    m[:top] = acc
                for c, (s, k, _sign) in enumerate(self.columns):
                    m[top:, c] = sigs[s][off + r0 - k : off + r1 - k]
                m[top:, d] = e[r0:r1]
                acc = np.linalg.qr(m, mode="r")
        return acc


def _minimize(search: _Search, polys0: PolyBlock, max_iter: int, tol: float, progress):
    """:func:`sysdiag.identify.pem.estimator.minimize` with passes for evaluations."""
    orders = search.orders
    return damped_gauss_newton(
        polys0, orders,
        lambda theta: search.evaluate(PolyBlock.from_parameters(theta, orders)),
        lambda point: point.sse, lambda point: point.factor(),
        search.n, search.y_ss, max_iter, tol, progress,
    )  # fmt: skip


def fit_oe_streamed(records: StreamedRecords, cfg: IdentifyConfig, remove_mean: bool, progress):
    """Fit an OE model (one input) to long records, one pass per iteration.

    Parameters
    ----------
    records : StreamedRecords
        The estimation records (one input).
    cfg : IdentifyConfig
        ``structure = "oe"``, ``nb``, ``nf``, ``nk``, ``init`` (``auto``/``smb``: the
        Steiglitz-McBride start, ``arx``), ``max_iter``, ``tol``.
    remove_mean : bool
        Remove the pooled means.
    progress : callable or None
        ``progress(iteration, max_iter)``.

    Returns
    -------
    model : Model
        The fields of :func:`sysdiag.identify.pem.estimator.fit_pem`'s model.
    residual_mean : list of float
        Mean one-step error per output.
    first : FirstPass
        The first pass (means, digests).
    """
    ny = records.ny
    orders = orders_from_config(cfg, records.nu)
    d, n0 = orders.n_params, orders.n_start
    n_tot = sum(max(n - n0, 0) for n in records.lengths)
    if n_tot <= d:
        raise EstimationError(
            f"PEM: {n_tot} usable samples for {d} parameters per output",
            hint="use longer records or lower orders",
        )
    nb, nf, nk = orders.nb[0], orders.nf[0], orders.nk[0]
    start_rows = max(nf, nk + nb - 1)
    cols = [c for i in range(ny) for c in output_columns(i, ny, nf, [nb], [nk])]
    first = moment_pass(records, [c[0] for c in cols], [c[1] for c in cols], start_rows)
    means = first.pooled_means()
    levels = means if remove_mean else np.zeros_like(means)
    records.levels = (levels[ny:], levels[:ny])
    jit = stream_jit(sum(records.lengths))
    init = "arx" if cfg.init == "arx" else "smb"
    warnings = []
    if wants_multi_start(orders, cfg.starts):
        warnings.append(
            "the streamed OE fit of a long record runs from one start (the "
            f"{init} one), not from the several that identify.starts = {cfg.starts!r} asks for"
        )
    blocks, results, covs, res_means, css = [], [], [], [], []
    for i in range(ny):
        search = _Search(records, i, orders, jit, init)
        polys0 = search.start(first, levels)
        res = _minimize(search, polys0, cfg.max_iter, cfg.tol, progress)
        block = res["point"].polys
        sigma2 = res["point"].sse / (search.n - d)
        covs.append(covariance(res["r"], sigma2, block.parameter_names(i, ny)))
        blocks.append(block)
        results.append(res)
        res_means.append(res["point"].sum_e / search.n)
        css.append(search.y_ss - _y_sum(first, i, levels) ** 2 / search.n)
    model = _model(cfg, records, orders, blocks, results, covs, css, init, warnings)
    return model, res_means, first


def _y_sum(first, i: int, levels: np.ndarray) -> float:
    """Sum of the centred output ``i`` over every sample."""
    return float(sum(s[i] for s in first.raw_sums) - sum(first.counts) * levels[i])


def _model(cfg, records, orders, blocks, results, covs, css, init, warnings) -> Model:
    """The model of :func:`sysdiag.identify.pem.estimator._build_model`, from sums."""
    ny, d = len(blocks), covs[0].shape[0]
    n = sum(records.lengths) - orders.n_start * len(records.streams)
    sse = np.array([r["point"].sse for r in results])
    fit = sse_criteria(sse, n, d * ny)
    with np.errstate(divide="ignore", invalid="ignore"):
        pct = 100.0 * (1.0 - np.sqrt(sse) / np.sqrt(np.maximum(css, 0.0)))
    pct = [float(v) if np.isfinite(v) else None for v in pct]
    # OE: the simulation is w = B/F u, the one-step errors y - w (no noise model, n0 = 0)
    fit.update(
        fit_percent_prediction=pct,
        fit_percent_simulation=list(pct),
        fit_percent=list(pct),
        fit_percent_basis="simulation",
    )
    cov = np.zeros((d * ny, d * ny))
    for i, c in enumerate(covs):
        cov[i * d : (i + 1) * d, i * d : (i + 1) * d] = c
    per_output = [
        {
            "init": init,
            "iterations": r["iterations"],
            "converged": r["converged"],
            "stop_reason": r["stop_reason"],
            "loss_history": r["loss_history"],
            "stabilized_steps": r["stabilized_steps"],
            "warnings": r["warnings"],
            "starts": [],
        }
        for r in results
    ]
    length = max(len(r["loss_history"]) for r in results)
    history = [
        float(sum(r["loss_history"][min(k, len(r["loss_history"]) - 1)] for r in results))
        for k in range(length)
    ]
    info = {
        "method": "pem",
        "init": init,
        "starts": cfg.starts,
        "start_won": init,
        "iterations": max(r["iterations"] for r in results),
        "converged": all(r["converged"] for r in results),
        "stop_reason": "; ".join(sorted({r["stop_reason"] for r in results})),
        "loss_history": history,
        "max_iter": cfg.max_iter,
        "tol": cfg.tol,
        "n_records": len(records.streams),
        "covariance": "sigma^2 (J^T J)^-1, sigma^2 = SSE / (N - d)",
        "warnings": [*warnings, *(w for r in results for w in r["warnings"])],
        "per_output": per_output,
    }
    return Model(
        structure=cfg.structure,
        ts=float(records.ts),
        inputs=list(records.inputs),
        outputs=list(records.outputs),
        poly=blocks,
        noise_variance=sse / (n - d),
        covariance=cov,
        fit=fit,
        info=info,
    )
