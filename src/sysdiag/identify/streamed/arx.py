"""ARX on long records: the Gram matrix of ``[Phi | y]`` accumulated block by block.

The same least-squares fit as :func:`sysdiag.identify.arx.fit_arx` (its in-memory form is the
reference): one pass (:func:`~sysdiag.identify.streamed.passes.moment_pass`) gives the lagged
products of the shifted channels, corrected exactly to the centred data once the pooled means
are known; the factor of the Gram matrix is accepted or refused by the same test
(:func:`sysdiag.identify.arx.gram_factor`), and a refused output takes a second pass, the
streamed Householder QR of its centred regressor (:func:`sysdiag.identify.arx.arx_triangle`
per block, the blocks' factors stacked and re-triangularised). The estimate, covariance, fit
and information criteria follow from the factor and from window sums; the one-step errors'
mean (``fit["residual_mean"]``) from the column sums, without another pass.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from sysdiag.errors import EstimationError
from sysdiag.identify.arx import (
    _FACTOR_NAMES,
    arx_triangle,
    block_from_theta,
    gram_factor,
    qr_triangle,
    resolve_orders,
    scaled_condition,
    split_triangle,
)
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.criteria import sse_criteria
from sysdiag.identify.regressors import arx_columns, max_lag, n_columns, numerical_rank
from sysdiag.identify.streamed.passes import (
    FirstPass,
    StreamedRecords,
    first_row,
    moment_pass,
)
from sysdiag.model.types import Model

_EPS = np.finfo(float).eps


def output_columns(i: int, ny: int, na: int, nb, nk) -> list[tuple[int, int, float]]:
    """The columns of ``[Phi | y]`` of output ``i`` in the channel order of the passes
    (outputs then inputs)."""
    ch, lag, sign = arx_columns(na, nb, nk)
    chan = np.where(ch == 0, i, ny + ch - 1)
    return [(int(c), int(k), float(s)) for c, k, s in zip(chan, lag, sign, strict=True)]


def centred_moments(
    first: FirstPass, cols, levels: np.ndarray
) -> tuple[np.ndarray, np.ndarray, int]:
    """Gram matrix, column sums and row count of columns ``cols`` of the centred records."""
    deltas = first.deltas(levels)
    gram = sum(m.gram(cols, cols, d) for m, d in zip(first.moments, deltas, strict=True))
    sums = sum(m.column_sums(cols, d) for m, d in zip(first.moments, deltas, strict=True))
    return gram, sums, int(sum(m.rows for m in first.moments))


def fit_arx_streamed(records: StreamedRecords, cfg: IdentifyConfig, remove_mean: bool):
    """Fit an ARX model, one MISO block per output, to long records in (at most) two passes.

    Parameters
    ----------
    records : StreamedRecords
        The estimation records.
    cfg : IdentifyConfig
        ``na``, ``nb``, ``nk``, ``ridge`` as for :func:`sysdiag.identify.arx.fit_arx`.
    remove_mean : bool
        Remove the pooled means (``identify.preprocess.remove_mean``).

    Returns
    -------
    model : Model
        As :func:`sysdiag.identify.arx.fit_arx` gives (same fields), ``info["streamed"]``
        added.
    residual_mean : list of float
        Mean one-step error per output over the estimation rows (``fit["residual_mean"]``).
    first : FirstPass
        The first pass (means, digests).

    Raises
    ------
    EstimationError
        Fewer usable rows than parameters, or a rank-deficient regressor.
    """
    ny, nu = records.ny, records.nu
    na, nb, nk = resolve_orders(cfg, nu)
    n0 = max_lag(na, nb, nk)
    d = n_columns(na, nb)
    cols = [output_columns(i, ny, na, nb, nk) for i in range(ny)]
    union = [c for out in cols for c in out]
    first = moment_pass(records, [c[0] for c in union], [c[1] for c in union], n0)
    means = first.pooled_means()
    levels = means if remove_mean else np.zeros_like(means)
    records.levels = (levels[ny:], levels[:ny])
    moments = [centred_moments(first, c, levels) for c in cols]
    m = moments[0][2]
    if m <= d:
        raise EstimationError(
            f"ARX(na={na}, nb={nb}, nk={nk}) has {d} parameters per output and needs at least "
            f"{d + 1} usable samples; the data give {m} usable of {sum(records.lengths)}",
            hint="use a longer record or lower orders",
        )
    factors: list = [None] * ny
    for i, (gram, _, _) in enumerate(moments):
        got = gram_factor(gram, cfg.ridge)
        if got is not None:
            factors[i] = (got[0], "gram")
    refused = [i for i in range(ny) if factors[i] is None]
    if refused:
        for i, r_aug in zip(refused, _qr_pass(records, refused, na, nb, nk, n0, cfg.ridge),
                            strict=True):  # fmt: skip
            factors[i] = (r_aug, "qr")
    thetas, covs, sses, conds, paths, res_means, fits = [], [], [], [], [], [], []
    for i, ((r_aug, path), (gram, sums, _)) in enumerate(zip(factors, moments, strict=True)):
        r = r_aug[:d, :d]
        if path == "qr" and cfg.ridge == 0 and numerical_rank(r, max(m, d) * _EPS) < d:
            raise EstimationError(
                f"the ARX(na={na}, nb={nb}, nk={nk}) regressor of output "
                f"'{records.outputs[i].name}' is rank deficient (numerical rank "
                f"{numerical_rank(r, max(m, d) * _EPS)} of {d} columns)",
                hint="use a richer excitation or lower orders",
            )
        theta, r = split_triangle(r_aug)
        sse = max(float(r_aug[d, d]) ** 2 - cfg.ridge * float(theta @ theta), 0.0)
        rinv = sla.solve_triangular(r, np.eye(d), check_finite=False)
        sigma2 = sse / (m - d)
        thetas.append(theta)
        covs.append(sigma2 * (rinv @ rinv.T))
        sses.append(sse)
        conds.append(scaled_condition(r))
        paths.append(path)
        res_means.append(float((sums[d] - sums[:d] @ theta) / m))
        css = float(gram[d, d]) - float(sums[d]) ** 2 / m
        fits.append(_fit_percent(sse, css))
    info = {
        "method": "least squares",
        "factorization": [_FACTOR_NAMES[p] for p in paths],
        "orders": {"na": na, "nb": nb, "nk": nk},
        "n_records": len(records.streams),
        "n_samples": int(sum(records.lengths)),
        "n_used": int(m),
        "first_sample": n0,
        "ridge": float(cfg.ridge),
        "condition_number": conds,
    }
    blocks = [block_from_theta(t, na, nb, nk) for t in thetas]
    model = polynomial_model("arx", records, blocks, sses, m, covs, fits, info)
    return model, res_means, first


def polynomial_model(structure, records, blocks, sses, n, covs, fit_percent, info) -> Model:
    """The :class:`Model` that :func:`sysdiag.identify.arx.assemble_model` builds, from sums
    (``n`` residual rows, ``fit_percent`` per output) instead of the target arrays."""
    sse = np.asarray(sses, dtype=float)
    dims = [c.shape[0] for c in covs]
    fit = sse_criteria(sse, int(n), int(sum(dims)))
    fit["fit_percent"] = list(fit_percent)
    return Model(
        structure=structure,
        ts=float(records.ts),
        inputs=list(records.inputs),
        outputs=list(records.outputs),
        poly=list(blocks),
        noise_variance=sse / np.maximum(n - np.array(dims), 1),
        covariance=sla.block_diag(*covs),
        fit=fit,
        info=info,
    )


def _fit_percent(sse: float, css: float) -> float:
    """NRMSE fit in percent from the residual and the centred target sums of squares."""
    with np.errstate(divide="ignore", invalid="ignore"):
        den = np.float64(math.sqrt(max(css, 0.0)))
        return float(100.0 * (1.0 - np.float64(math.sqrt(sse)) / den))


def _qr_pass(records: StreamedRecords, outputs, na, nb, nk, n0: int, ridge: float):
    """Triangular factors of the centred ``[Phi | y]`` of `outputs` by a streamed QR (a pass)."""
    d = n_columns(na, nb)
    acc: list = [None] * len(outputs)
    for _r, b in records.blocks(lead=n0):
        u, y = records.centred(b)
        lo = first_row(b.start, b.lead, n0)
        if u.shape[0] <= lo:
            continue
        for k, i in enumerate(outputs):
            part = arx_triangle([(np.ascontiguousarray(y[:, i]), u)], na, nb, nk, lo)
            acc[k] = part if acc[k] is None else _stack(acc[k], part)
    out = []
    for r_aug in acc:
        if ridge > 0:
            rows = np.zeros((d, d + 1))
            rows[np.arange(d), np.arange(d)] = math.sqrt(ridge)
            r_aug = _stack(r_aug, rows)
        out.append(np.triu(r_aug))
    return out


def _stack(top: np.ndarray, bottom: np.ndarray) -> np.ndarray:
    return np.triu(qr_triangle(np.asfortranarray(np.vstack([top, bottom]))))
