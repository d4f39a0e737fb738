"""Identify the baseline's structure on the part of a record after a change; probe a new mode.

A segment that starts in the middle of a record starts with the system in motion. For an
output-error model ``y = sum_j B_j/F_j q^-nk_j u_j + e`` simulated from rest on the segment,
the state at the segment's start leaves a free response that the model cannot produce, and on
a lightly damped plant it carries more energy than all the noise of the segment: a plain refit
would fit that transient. Here the free response is estimated with the model: it lies in the
span of the impulse responses of ``q^-i / F_j``, ``i = 0 .. D_j - 1`` with
``D_j = max(nb_j + nk_j - 1, nf_j)`` (the state dimension of input ``j``'s filter), so the
segment's prediction error is::

    e(t) = y(t) - sum_j [B_j/F_j q^-nk_j u_j](t) - sum_j sum_i s_ji [q^-i / F_j] delta(t)

and ``(theta, s)`` are found by Levenberg-Marquardt Gauss-Newton from the baseline (central
differences for ``theta``, exact columns for ``s``). The covariance is ``sigma^2 (J^T J)^-1``,
of which the ``theta`` block is kept. Models with an ``A`` or noise polynomials (ARX, ARMAX,
BJ) are refitted on the segment by their own estimator, whose predictor starts after
``na + nd`` samples.

New mode (:func:`probe_new_mode`). A multi-mode structure that develops a new resonance (a
crack, a loose part) is not described by the baseline's orders: identified again on the new
record, the baseline's structure leaves non-white residuals. The denominator order is then
raised by two (``nf`` of an output-error or Box-Jenkins model, ``na`` of an ARX or ARMAX one,
and ``nb`` with it, so that the new mode has its own residue) and the loss of the larger model
compared with the baseline-order refit by the likelihood ratio ``N log(V_same / V_larger)``,
``chi^2(extra parameters)`` when no mode was added. When it is significant, the mode of the
larger model farthest from every baseline mode is reported.
"""

from __future__ import annotations

import copy
import math

import numpy as np
from scipy import stats
from scipy.signal import lfilter

from sysdiag.data import IOData
from sysdiag.diagnosis.isolation import modes
from sysdiag.diagnosis.param_change import refit
from sysdiag.diagnosis.types import DetectorResult, Fault
from sysdiag.errors import EstimationError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.model.types import Model

#: Gauss-Newton iterations at most, relative loss change that stops them, relative step.
MAX_ITER = 30
TOL = 1e-10
REL_STEP = 1e-6
LM_LAMBDA0 = 1e-4
LM_UP, LM_DOWN, LM_MAX = 10.0, 0.1, 1e6


def _sim(block, u_rows: np.ndarray) -> np.ndarray:
    out = np.zeros(u_rows.shape[1])
    for j in range(len(block.B)):
        num, den = block.transfer(j)
        out += lfilter(num, den, u_rows[j])
    return out


def _free_basis(block, n: int) -> np.ndarray:
    """Columns ``[q^-i / F_j] delta`` spanning the free responses of every input's filter."""
    cols = []
    impulse = np.zeros(n)
    impulse[0] = 1.0
    for j, f in enumerate(block.F):
        dim = max(len(block.B[j]) + block.nk[j] - 1, len(f) - 1)
        for i in range(dim):
            cols.append(lfilter(np.concatenate([np.zeros(i), [1.0]]), f, impulse))
    return np.column_stack(cols) if cols else np.zeros((n, 0))


def _residual(block0, theta: np.ndarray, s: np.ndarray, u_rows, y):
    blk = block0.with_parameters(theta)
    with np.errstate(all="ignore"):
        return y - _sim(blk, u_rows) - _free_basis(blk, y.size) @ s


def _oe_segment(baseline: Model, seg: IOData) -> Model:
    block0 = baseline.poly[0]
    theta = block0.parameter_vector()
    u_rows = np.ascontiguousarray(seg.u.T, dtype=float)
    y = np.ascontiguousarray(seg.y[:, 0], dtype=float)
    basis = _free_basis(block0, y.size)
    s = np.linalg.lstsq(basis, y - _sim(block0, u_rows), rcond=None)[0]
    d, m = theta.size, s.size
    std = np.sqrt(np.clip(np.diag(baseline.covariance), 0.0, None))
    steps = np.maximum(REL_STEP * np.abs(theta), 1e-3 * std) + 1e-12
    r = _residual(block0, theta, s, u_rows, y)
    loss, lam = float(r @ r), LM_LAMBDA0
    jac = None
    for _ in range(MAX_ITER):
        jac = np.empty((y.size, d + m))
        for i in range(d):
            tp, tm = theta.copy(), theta.copy()
            tp[i] += steps[i]
            tm[i] -= steps[i]
            jac[:, i] = (_residual(block0, tp, s, u_rows, y)
                         - _residual(block0, tm, s, u_rows, y)) / (2 * steps[i])  # fmt: skip
        jac[:, d:] = -_free_basis(block0.with_parameters(theta), y.size)
        scale = np.linalg.norm(jac, axis=0)
        scale[scale == 0] = 1.0
        improved = False
        while lam <= LM_MAX:
            lhs = np.vstack([jac / scale, np.sqrt(lam) * np.eye(d + m)])
            p = np.linalg.lstsq(lhs, np.concatenate([-r, np.zeros(d + m)]), rcond=None)[0] / scale
            t_theta, t_s = theta + p[:d], s + p[d:]
            t_r = _residual(block0, t_theta, t_s, u_rows, y)
            t_loss = float(t_r @ t_r)
            if np.isfinite(t_loss) and t_loss < loss:
                improved, lam = True, max(lam * LM_DOWN, 1e-12)
                break
            lam *= LM_UP
        if not improved:
            break
        rel = (loss - t_loss) / loss
        theta, s, r, loss = t_theta, t_s, t_r, t_loss
        if rel < TOL:
            break
    if jac is None or not np.isfinite(loss):
        raise EstimationError("segment refit after the change did not converge")
    sigma2 = loss / max(y.size - d - m, 1)
    cov = sigma2 * np.linalg.pinv(jac.T @ jac)[:d, :d]
    out = copy.copy(baseline)
    out.poly = [block0.with_parameters(theta)]
    out.covariance = cov
    out.noise_variance = np.array([sigma2])
    out.fit = {"n_samples": int(y.size), "loss": loss / y.size, "n_params": d + m}
    out.info = {"method": "segment Gauss-Newton with free-response terms", "ic_terms": s.tolist()}
    return out


def segment_refit(baseline: Model, data: IOData, k0: int, icfg: IdentifyConfig) -> Model:
    """The baseline's structure identified on ``data[k0:]`` (see the module docstring).

    Parameters
    ----------
    baseline : Model
        Healthy model (start point; its orders are kept).
    data : IOData
        The preprocessed record.
    k0 : int
        First sample after the change.
    icfg : IdentifyConfig
        The baseline's identify config (structures other than single-output OE).

    Returns
    -------
    Model
        With the parameter covariance of the segment's estimate.
    """
    seg = data.select(k0)
    if baseline.structure == "oe" and baseline.n_outputs == 1:
        return _oe_segment(baseline, seg)
    return refit(seg, icfg)


#: Poles added by the probe.
EXTRA_POLES = 2


def _larger(icfg: IdentifyConfig) -> IdentifyConfig:
    def plus(v):
        return [x + EXTRA_POLES for x in v] if isinstance(v, list) else (v or 0) + EXTRA_POLES

    if icfg.structure in ("oe", "bj"):
        return icfg.model_copy(update={"nf": plus(icfg.nf), "nb": plus(icfg.nb)})
    return icfg.model_copy(update={"na": plus(icfg.na), "nb": plus(icfg.nb)})


def probe_new_mode(
    baseline: Model,
    m1: Model,
    seg: IOData,
    icfg: IdentifyConfig,
    detector: DetectorResult,
    alpha: float,
    since: float | None,
) -> list[Fault]:
    """A ``new_mode`` fault when two more poles fit the record significantly better, else [].

    Parameters
    ----------
    baseline, m1 : Model
        The baseline and its structure identified on the record.
    seg : IOData
        The (preprocessed) data the refit used.
    icfg : IdentifyConfig
        The baseline's identify config.
    detector : DetectorResult
        The parameter detector whose alarm is explained.
    alpha : float
        Level of the likelihood-ratio test.
    since : float or None
        Change time inside the record.
    """
    try:
        big = refit(seg, _larger(icfg))
    except EstimationError:
        return []
    n = int(m1.fit.get("n_samples") or seg.n_samples)
    v_same, v_big = float(m1.fit.get("loss") or 0), float(big.fit.get("loss") or 0)
    extra = big.parameter_vector().size - m1.parameter_vector().size
    if v_same <= 0 or v_big <= 0 or extra <= 0:
        return []
    lr = n * math.log(v_same / v_big)
    thr = float(stats.chi2.ppf(1.0 - alpha, extra))
    if lr <= thr:
        return []
    known = [fn for fn, _ in modes(baseline)]
    found = modes(big)
    if not found:
        return []

    def distance(fn: float) -> float:
        return min((abs(math.log(fn / k)) for k in known), default=math.inf)

    fn, zeta = max(found, key=lambda mz: distance(mz[0]))
    return [Fault(
        "new_mode", None, None, detector.name, detector.statistic, detector.threshold,
        value=fn, unit="Hz", since=since,
        note=f"two more poles fit significantly better (LR {lr:.3g} > {thr:.3g}); the added "
        f"mode has damping ratio {zeta:.3g}",
        details={"likelihood_ratio": lr, "threshold": thr},
    )]  # fmt: skip
