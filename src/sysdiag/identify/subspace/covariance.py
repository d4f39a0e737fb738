"""Parameter covariance of a subspace model by a residual bootstrap.

A subspace estimate is not the minimiser of a likelihood, so ``sigma^2 (J^T J)^-1`` would
describe the prediction-error estimate, not this one (for coloured inputs the subspace estimate
is the less efficient). The covariance is therefore that of the estimator itself, by a
parametric residual bootstrap:

1. the output noise ``v = y - y_sim`` is the model's simulation error on the estimation records
   (initial state fitted); per output a Yule-Walker AR model of order ``SIEVE_ORDER`` whitens
   it into ``w`` (a sieve bootstrap: the noise keeps its spectrum whatever the estimated Kalman
   gain says -- the subspace ``K`` from the residual covariances can put a noise peak of 30 dB
   at a lightly damped mode where the noise is white, and replicates built from it spread four
   times too wide there);
2. a replicate record keeps the measured input and replaces the output by the model's
   noise-free response from rest plus ``v*``, the AR models driven by rows of ``w`` drawn with
   replacement (whole rows, so the outputs' noise keeps its cross-correlation; seeded,
   ``numpy.random.default_rng(seed)``; ``SIEVE_BURN_IN`` samples discarded first);
3. the replicate is estimated by the same method, order and block rows;
4. its state basis is brought into the model's by the similarity ``T`` that best maps its
   ``A, B, C`` onto the model's (:func:`align`), so that the entries of ``(A, B, C, D, K)`` are
   comparable across replicates;
5. the covariance is the sample covariance of the aligned parameter vectors.

The parameter vector is ``vec(A), vec(B), vec(C), vec(D), vec(K)`` (each row-major), see
:func:`sysdiag.model.ss_parameters.ss_parameter_vector`. It carries the similarity directions
too: in the model's basis they are pinned by the alignment, so their spread is only what the
alignment leaves. Functions of the model that do not depend on the basis (frequency responses,
poles) get their uncertainty from it by the delta method or by drawing parameter vectors.

Records longer than ``MAX_BOOTSTRAP_SAMPLES`` in all are cut to that many samples (each record
in proportion to its length, from its start) for the replicates, and the covariance is scaled by
``N_used / N`` (the subspace estimate's covariance decays like ``1/N``), which bounds the cost at
``replicates`` estimates on ``MAX_BOOTSTRAP_SAMPLES`` samples.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy import linalg
from scipy.signal import lfilter

from sysdiag.data import IOData
from sysdiag.errors import EstimationError
from sysdiag.model.ss_parameters import LAYOUT, ss_parameter_vector
from sysdiag.model.statespace import simulate_discrete_ss
from sysdiag.model.types import StateSpaceBlock

#: Default number of bootstrap replicates (``identify.bootstrap``): the relative standard error
#: of a bootstrap standard deviation is about ``1 / sqrt(2 B)``, 7 % at 100.
DEFAULT_REPLICATES = 100
#: Replicates are estimated on at most this many samples (all records together).
MAX_BOOTSTRAP_SAMPLES = 10_000
#: Order of the noise's AR (sieve) model, at most one lag per ``SIEVE_SAMPLES_PER_LAG``
#: samples, and the noise samples generated and dropped before each replicate's.
SIEVE_ORDER = 30
SIEVE_SAMPLES_PER_LAG = 20
SIEVE_BURN_IN = 1000
#: Fewest replicates that must succeed for a covariance (else none, with a warning).
MIN_REPLICATES = 10

Refit = Callable[[list[IOData]], StateSpaceBlock]


def align(rep: StateSpaceBlock, ref: StateSpaceBlock) -> StateSpaceBlock:
    """`rep` in the state basis of `ref`, by the similarity ``T`` closest to mapping one onto
    the other.

    ``T^-1 A_rep T = A_ref``, ``T^-1 B_rep = B_ref``, ``C_rep T = C_ref`` hold exactly for an
    equivalent pair; multiplied out they are linear in ``T`` (``A_rep T - T A_ref = 0``,
    ``T B_ref = B_rep``, ``C_rep T = C_ref``) and are solved together by least squares. Using
    ``A``, ``B`` and ``C`` keeps ``T`` well determined where the observability matrix alone is
    nearly rank deficient (poles close to 1: fast sampling of slow or lightly damped modes).

    Parameters
    ----------
    rep, ref : StateSpaceBlock
        Models of the same order.

    Returns
    -------
    StateSpaceBlock
        ``(T^-1 A T, T^-1 B, C T, D, T^-1 K)``.
    """
    n = ref.A.shape[0]
    if n == 0:
        return rep
    eye = np.eye(n)
    # column-major vec: vec(X T Y) = (Y^T kron X) vec(T)
    lhs = np.vstack(
        [
            np.kron(eye, rep.A) - np.kron(ref.A.T, eye),
            np.kron(ref.B.T, eye),
            np.kron(eye, rep.C),
        ]
    )
    rhs = np.concatenate([np.zeros(n * n), rep.B.ravel(order="F"), ref.C.ravel(order="F")])
    t = np.linalg.lstsq(lhs, rhs, rcond=None)[0].reshape(n, n, order="F")
    ti = np.linalg.inv(t)
    k = None if rep.K is None else ti @ rep.K
    return StateSpaceBlock(ti @ rep.A @ t, ti @ rep.B, rep.C @ t, rep.D, k)


def noise_residuals(ss: StateSpaceBlock, records: list[IOData]) -> list[np.ndarray]:
    """Centred simulation errors ``y - y_sim`` per record (initial state fitted)."""
    from sysdiag.identify.subspace.estimators import simulation_errors

    out = []
    for rec in records:
        v = simulation_errors(ss, rec.u, rec.y)
        out.append(v - v.mean(axis=0))
    return out


def yule_walker(v: list[np.ndarray], order: int) -> np.ndarray:
    """Monic AR polynomial ``[1, a_1 .. a_p]`` of one channel's series (records pooled).

    The biased autocorrelation makes the Toeplitz system positive definite, so the AR model
    is stable; a series of zeros gives ``[1, 0, ..., 0]``.
    """
    r = np.zeros(order + 1)
    for x in v:
        n = x.size
        for k in range(min(order + 1, n)):
            r[k] += float(np.dot(x[k:], x[: n - k]))
    if not r[0] > 0:
        return np.concatenate([[1.0], np.zeros(order)])
    a = linalg.solve_toeplitz(r[:-1], -r[1:])
    return np.concatenate([[1.0], a])


def sieve(noise: list[np.ndarray], order: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Per-output AR polynomials of the noise and the pooled whitened rows ``(N, ny)``."""
    ny = noise[0].shape[1]
    polys = [yule_walker([v[:, i] for v in noise], order) for i in range(ny)]
    white = np.vstack(
        [np.column_stack([lfilter(polys[i], [1.0], v[:, i]) for i in range(ny)]) for v in noise]
    )
    return polys, white - white.mean(axis=0)


def _cut(records: list[IOData], max_samples: int) -> list[IOData]:
    total = sum(r.n_samples for r in records)
    if total <= max_samples:
        return list(records)
    return [r.select(0, max(1, int(r.n_samples * max_samples / total))) for r in records]


def replicate_records(
    ss: StateSpaceBlock,
    records: list[IOData],
    polys: list[np.ndarray],
    white: np.ndarray,
    rng: np.random.Generator,
) -> list[IOData]:
    """The records with outputs ``y_sim + v*`` (noise-free response plus sieve noise)."""
    out = []
    for rec in records:
        n = rec.n_samples
        w = white[rng.integers(0, white.shape[0], n + SIEVE_BURN_IN)]
        v = np.column_stack(
            [lfilter([1.0], p, w[:, i])[SIEVE_BURN_IN:] for i, p in enumerate(polys)]
        )
        y, _ = simulate_discrete_ss(ss.A, ss.B, ss.C, ss.D, rec.u)
        out.append(IOData(rec.u, y + v, rec.ts, list(rec.inputs), list(rec.outputs), rec.t0))
    return out


def bootstrap_covariance(
    ss: StateSpaceBlock,
    records: list[IOData],
    refit: Refit,
    replicates: int = DEFAULT_REPLICATES,
    seed: int = 0,
    max_samples: int = MAX_BOOTSTRAP_SAMPLES,
) -> tuple[np.ndarray | None, dict]:
    """Residual-bootstrap covariance of the model's parameter vector (see the module docstring).

    Parameters
    ----------
    ss : StateSpaceBlock
        The estimate.
    records : list of IOData
        Its estimation records.
    refit : callable
        ``refit(records) -> StateSpaceBlock``: the same estimator (method, order, block rows).
    replicates : int
        Number of bootstrap replicates.
    seed : int
        Seed of the resampling.
    max_samples : int
        Replicates use at most this many samples (covariance scaled by ``N_used / N``).

    Returns
    -------
    covariance : ndarray or None
        None when fewer than ``MIN_REPLICATES`` replicates could be estimated or the model is
        unstable (its replicates diverge).
    info : dict
        ``method``, ``replicates`` (asked), ``succeeded``, ``seed``, ``samples_used``,
        ``scale``, ``noise_ar_order``, ``parameters`` (the layout) and ``note`` (why there is
        none, or "").
    """
    n_tot = sum(r.n_samples for r in records)
    used = _cut(records, max_samples)
    n_used = sum(r.n_samples for r in used)
    info = {
        "method": "residual (sieve) bootstrap: AR-whitened output noise resampled, replicates "
        "re-estimated and aligned to the model's state basis",
        "replicates": int(replicates),
        "succeeded": 0,
        "seed": int(seed),
        "samples_used": int(n_used),
        "scale": n_used / n_tot,
        "parameters": LAYOUT,
        "note": "",
    }
    n = ss.A.shape[0]
    if n and np.max(np.abs(np.linalg.eigvals(ss.A))) >= 1.0:
        info["note"] = "unstable model: no bootstrap covariance"
        return None, info
    noise = noise_residuals(ss, records)
    if not all(np.all(np.isfinite(v)) for v in noise):
        info["note"] = "non-finite simulation errors: no bootstrap covariance"
        return None, info
    order = max(1, min(SIEVE_ORDER, n_tot // SIEVE_SAMPLES_PER_LAG))
    polys, white = sieve(noise, order)
    info["noise_ar_order"] = order
    return replicate_covariance(ss, used, polys, white, seed, replicates, refit, info)


def replicate_covariance(ss, used, polys, white, seed: int, replicates: int, refit, info: dict):
    """The bootstrap covariance of the model's parameters from ``replicates`` refits of
    replicated records (the noise redrawn from ``white`` through the sieve ``polys``).

    Parameters
    ----------
    ss : StateSpaceBlock
        The estimate the replicates are aligned to.
    used : list of IOData
        The records the replicates are built on (levels removed).
    polys, white
        The noise sieve and its whitened rows (:func:`sieve`, or drawn from a long record).
    seed, replicates : int
        The replicates' seed and number.
    refit : callable
        ``refit(records) -> StateSpaceBlock``.
    info : dict
        The covariance record, with its ``scale``; ``succeeded`` and ``note`` are set here.

    Returns
    -------
    (ndarray or None, dict)
        The covariance (None with fewer than :data:`MIN_REPLICATES` successes) and ``info``.
    """
    rng = np.random.default_rng(seed)
    thetas = []
    for _ in range(int(replicates)):
        reps = replicate_records(ss, used, polys, white, rng)
        try:
            with np.errstate(all="ignore"):
                est = refit(reps)
                theta = ss_parameter_vector(align(est, ss))
        except (EstimationError, np.linalg.LinAlgError, ValueError):
            continue
        if np.all(np.isfinite(theta)):
            thetas.append(theta)
    info["succeeded"] = len(thetas)
    if len(thetas) < MIN_REPLICATES:
        info["note"] = f"only {len(thetas)} replicates could be estimated: no covariance"
        return None, info
    cov = np.cov(np.array(thetas), rowvar=False) * info["scale"]
    return 0.5 * (cov + cov.T), info
