"""A model on data: free-run simulation, k-step-ahead prediction and prediction errors.

Polynomial models (one block per output, see :mod:`sysdiag.model.types`) with ``G_j = B_j / (A F_j)
q^-nk_j`` and ``H = C / (A D)``:

* simulation: ``y_sim = sum_j G_j u_j``;
* one-step predictor ``y_hat = (1 - D A / C) y + sum_j D B_j / (C F_j) q^-nk_j u_j``, i.e. the
  errors ``e_1 = D / C (A y - sum_j B_j / F_j q^-nk_j u_j)``, computed by
  :func:`sysdiag.model.predictor.one_step_errors`, the function the estimators minimise;
* k-step predictor ``y_hat(t|t-k) = y(t) - Hbar_k(q) e_1(t)`` with ``Hbar_k = sum_{i<k} h_i
  q^-i`` the first ``k`` impulse-response coefficients of ``H`` (the polynomial division
  ``H = Hbar_k + q^-k R_k``): the errors of the k-step predictor are the one-step errors
  filtered by the truncated noise model. ``k = 1`` is the one-step predictor; OE models
  (``H = 1``) predict by simulation at every horizon.

State-space models (innovations form ``x+ = A x + B u + K e``, ``y = C x + D u + e``) use the
Kalman predictor ``x_hat+ = (A - K C) x_hat + (B - K D) u + K y``; its k-step form is the same
filter of the one-step errors with ``h_0 = I``, ``h_i = C A^(i-1) K`` (the Kalman predictor
iterated ``k - 1`` steps without measurement updates).

Initial state (``initial_state``)
---------------------------------
``"zero"``
    Filters from rest, with the estimators' conventions: a polynomial predictor starts at
    ``n0 = na + nd`` (``t < n0`` needs outputs from before the record), and the equation-error
    estimators (``arx``, ``iv``, ``rls`` structures) at ``max(na, nk_j + nb_j - 1)``, the
    first row of their regression. The residuals of a fitted model on its estimation data are
    then the estimator's own prediction errors, sample for sample. State space: ``x0 = 0``.
``"estimate"``
    The filters' free responses from an unknown initial state are fitted by least squares to
    the errors (prediction) or to the measured output (simulation) over the first samples:
    until the slowest free response has decayed by ``X0_DECAY``, at least ``X0_MIN_FACTOR``
    samples per unknown, at most ``X0_WINDOW_MAX`` (:mod:`sysdiag.model.statespace`; the
    subspace estimator fits its initial states on the same window, so that a state-space
    model's residuals match its estimator's). Every sample is then usable.
``"discard"``
    Filters from rest and the transient dropped: ``discard_samples`` samples, or when that
    is 0 the samples until the slowest free response has decayed by ``DISCARD_DECAY``.

Offsets
-------
A model with offsets (``Model.offsets``, the estimation data's means) describes the deviations
from its operating point ``(u0, y0)``: every function here takes the record as measured,
simulates and predicts ``y0 + G (u - u0)`` and filters ``y - y0``, so that another record is
judged against the model's levels (a record whose output level moved shows it in the errors).
Use :meth:`Model.without_offsets` for data whose levels were removed otherwise.

In every mode ``discard_samples`` (when positive) is also the least number of samples dropped.
:func:`predict` and :func:`residuals` return full-length arrays with NaN at the samples they do
not predict; :func:`simulate` returns the whole free run and :func:`evaluation_start` says
from which sample a fit should be scored.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.signal import lfilter, lfiltic

from sysdiag.data import IOData
from sysdiag.errors import InputDataError
from sysdiag.model.predictor import one_step_errors, simulate_block
from sysdiag.model.statespace import (
    X0_DECAY,
    X0_MIN_FACTOR,
    X0_WINDOW_MAX,
    fit_initial_state,
    simulate_discrete_ss,
)
from sysdiag.model.types import Model, PolyBlock, StateSpaceBlock

INITIAL_STATES = ("estimate", "zero", "discard")
#: Relative level of the free response below which ``"discard"`` considers the transient over.
DISCARD_DECAY = 1e-3
#: Relative singular-value cut-off of the initial-state least squares (redundant free responses).
X0_RCOND = 1e-10
#: Structures whose estimator starts its residuals at the first full regression row.
EQUATION_ERROR_STRUCTURES = ("arx", "iv", "rls")


# -- public API -----------------------------------------------------------------------------------


def simulate(
    model: Model,
    u: np.ndarray | IOData,
    y: np.ndarray | None = None,
    initial_state: str = "zero",
) -> np.ndarray:
    """Free-run (noise-free) response of the model's deterministic part to an input.

    Parameters
    ----------
    model : Model
        Polynomial or state-space model (its offsets applied, see the module docstring).
    u : ndarray, shape (N, nu), or IOData
        Input; an IOData also supplies ``y``.
    y : ndarray, shape (N, ny), optional
        Measured output, needed by ``initial_state="estimate"``.
    initial_state : {"zero", "estimate", "discard"}
        ``"estimate"`` fits the initial state to ``y`` by least squares over the first
        samples; ``"zero"`` and ``"discard"`` simulate from rest (see the module docstring).

    Returns
    -------
    ndarray, shape (N, ny)
        ``y0 + sum_j B_j / (A F_j) q^-nk_j (u_j - u0_j)`` per output, or ``y0 + C x + D (u -
        u0)`` of the state space (``u0, y0`` the model's offsets).

    Raises
    ------
    InputDataError
        Input of the wrong shape, ``"estimate"`` without ``y``, unknown ``initial_state``.
    """
    if isinstance(u, IOData):
        y = u.y if y is None else y
        u = u.u
    u0, y0 = model.offset_arrays()
    u = _check_input(model, u) - u0
    _check_mode(initial_state)
    if initial_state == "estimate":
        if y is None:
            raise InputDataError("initial_state 'estimate' needs the measured output")
        y = _check_output(model, y, u.shape[0]) - y0
    if model.ss is not None:
        ss = model.ss
        y_sim = simulate_discrete_ss(ss.A, ss.B, ss.C, ss.D, u)[0]
        if initial_state == "estimate":
            y_sim += _ss_free_fit(ss.A, ss.C, y - y_sim)
        return y_sim + y0
    out = np.empty((u.shape[0], model.n_outputs))
    for i, block in enumerate(model.poly):
        out[:, i] = simulate_block(block, u)
        if initial_state == "estimate":
            out[:, i] += _free_fit(_sim_terms(block), y[:, i] - out[:, i])
    return out + y0


def residuals(
    model: Model, data: IOData, initial_state: str = "zero", discard_samples: int = 0
) -> np.ndarray:
    """One-step-ahead prediction errors ``y - y_hat(t|t-1)``.

    Parameters
    ----------
    model : Model
        Polynomial or state-space model.
    data : IOData
        Record with the model's channels.
    initial_state : {"zero", "estimate", "discard"}
        See the module docstring; ``"zero"`` reproduces the estimators' own prediction errors.
    discard_samples : int
        Samples dropped at least from the start.

    Returns
    -------
    ndarray, shape (N, ny)
        The errors; NaN before :func:`prediction_start`.
    """
    u, y = _check_data(model, data)
    _check_mode(initial_state)
    if model.ss is not None:
        e = _ss_errors(model.ss, u, y, initial_state == "estimate")
    else:
        estimate = initial_state == "estimate"
        cols = [_poly_errors(b, u, y[:, i], estimate) for i, b in enumerate(model.poly)]
        e = np.column_stack(cols)
    e[: prediction_start(model, initial_state, discard_samples, u.shape[0])] = np.nan
    return e


def predict(
    model: Model,
    data: IOData,
    horizon: int | None = 1,
    initial_state: str = "zero",
    discard_samples: int = 0,
) -> np.ndarray:
    """k-step-ahead prediction ``y_hat(t|t-k)`` from the outputs up to ``t - k`` and the inputs.

    Parameters
    ----------
    model : Model
        Polynomial or state-space model.
    data : IOData
        Record with the model's channels.
    horizon : int or None
        ``k >= 1``; None (or infinity) is the free-run simulation.
    initial_state : {"zero", "estimate", "discard"}
        See the module docstring.
    discard_samples : int
        Samples dropped at least from the start.

    Returns
    -------
    ndarray, shape (N, ny)
        Predicted output; NaN before :func:`prediction_start` (or :func:`evaluation_start` for
        the simulation).
    """
    if horizon is None or (isinstance(horizon, float) and math.isinf(horizon)):
        y_sim = simulate(model, data, initial_state=initial_state)
        y_sim[: evaluation_start(model, initial_state, discard_samples, data.n_samples)] = np.nan
        return y_sim
    k = int(horizon)
    if k < 1:
        raise InputDataError(f"prediction horizon must be >= 1, got {horizon}")
    e1 = residuals(model, data, initial_state, discard_samples)
    start = prediction_start(model, initial_state, discard_samples, data.n_samples)
    ek = _filter_errors(noise_impulse_response(model, k), np.nan_to_num(e1, nan=0.0))
    y_hat = data.y - ek
    y_hat[:start] = np.nan
    return y_hat


def noise_impulse_response(model: Model, length: int) -> np.ndarray:
    """First ``length`` impulse-response coefficients of the noise model ``H``.

    Returns
    -------
    ndarray, shape (length, ny, ny)
        ``h_0 = I``; polynomial models are diagonal (``C / (A D)`` per output), state space
        ``h_i = C A^(i-1) K`` (zero without ``K``).
    """
    ny = model.n_outputs
    h = np.zeros((length, ny, ny))
    if model.ss is not None:
        h[0] = np.eye(ny)
        ss = model.ss
        if ss.K is not None:
            ca = ss.C.copy()
            for i in range(1, length):
                h[i] = ca @ ss.K
                ca = ca @ ss.A
        return h
    impulse = np.zeros(length)
    impulse[0] = 1.0
    for i, b in enumerate(model.poly):
        h[:, i, i] = lfilter(b.C, np.convolve(b.A, b.D), impulse)
    return h


def prediction_start(model: Model, initial_state: str, discard_samples: int, n: int) -> int:
    """First sample of :func:`residuals` and :func:`predict` (see the module docstring)."""
    _check_mode(initial_state)
    if initial_state == "estimate" or model.ss is not None:
        start = 0
    else:
        start = max(_zero_start(b, model.structure) for b in model.poly)
    if initial_state == "discard" and discard_samples == 0:
        start = max(start, transient_length(model, n, predictor=True))
    return int(min(max(start, discard_samples), n))


def evaluation_start(model: Model, initial_state: str, discard_samples: int, n: int) -> int:
    """First sample from which a free run (:func:`simulate`) should be scored."""
    _check_mode(initial_state)
    start = discard_samples
    if initial_state == "discard" and discard_samples == 0:
        start = transient_length(model, n, predictor=False)
    return int(min(start, n))


def transient_length(model: Model, n: int, predictor: bool, decay: float = DISCARD_DECAY) -> int:
    """Samples until the slowest free response of the simulation or predictor filters has
    decayed by ``decay`` (the whole record when a filter is not strictly stable)."""
    if model.ss is not None:
        a = model.ss.A
        if predictor and model.ss.K is not None:
            a = a - model.ss.K @ model.ss.C
        rho = _spectral_radius(a)
        dim = a.shape[0]
    else:
        dens = []
        for b in model.poly:
            dens += _predictor_dens(b) if predictor else [np.convolve(b.A, f) for f in b.F]
        rho = max((_root_radius(d) for d in dens), default=0.0)
        dim = max(len(d) - 1 for d in dens) if dens else 0
    return min(n, _decay_length(rho, dim, decay, minimum=dim))


# -- polynomial models ----------------------------------------------------------------------------


def _zero_start(block: PolyBlock, structure: str) -> int:
    o = block.orders
    if structure in EQUATION_ERROR_STRUCTURES:
        lags = [k + b - 1 for b, k in zip(o["nb"], o["nk"], strict=True) if b > 0]
        return max([o["na"] + o["nd"], *lags])
    return o["na"] + o["nd"]


def _delayed(b: np.ndarray, nk: int) -> np.ndarray:
    return np.concatenate([np.zeros(nk), b]) if b.size else np.zeros(1)


def _sim_terms(block: PolyBlock) -> list[tuple[int, np.ndarray]]:
    """``(len(num), den)`` of every input's ``B_j q^-nk_j / (A F_j)``."""
    return [
        (len(_delayed(block.B[j], block.nk[j])), np.convolve(block.A, block.F[j]))
        for j in range(len(block.B))
        if block.B[j].size
    ]


def _predictor_terms(block: PolyBlock) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """``e = sum num/den x``: ``(num, den, channel)``, channel -1 for the output."""
    terms = [(np.convolve(block.D, block.A), block.C, -1)]
    for j in range(len(block.B)):
        if block.B[j].size:
            num = -np.convolve(block.D, _delayed(block.B[j], block.nk[j]))
            terms.append((num, np.convolve(block.C, block.F[j]), j))
    return terms


def _predictor_dens(block: PolyBlock) -> list[np.ndarray]:
    return [den for _, den, _ in _predictor_terms(block)]


def _poly_errors(block: PolyBlock, u: np.ndarray, y: np.ndarray, estimate: bool) -> np.ndarray:
    with np.errstate(all="ignore"):
        if not estimate:
            return one_step_errors(block, np.ascontiguousarray(u.T), y)[0]
        terms = _predictor_terms(block)
        e = np.zeros(y.size)
        for num, den, ch in terms:
            e += lfilter(num, den, y if ch < 0 else u[:, ch])
    return e - _free_fit([(len(num), den) for num, den, _ in terms], e)


def _groups(terms: list[tuple[int, np.ndarray]]) -> list[tuple[np.ndarray, int]]:
    """The free responses of a sum of filters ``num_k / den_k`` from unknown initial states.

    A filter leaving an initial state responds as ``1/den`` to a sequence on its first
    ``max(len(num), len(den)) - 1`` samples, so ``(den, dim)`` pairs describe every transient;
    terms with the same denominator share one pair.
    """
    groups: list[tuple[np.ndarray, int]] = []
    for n_num, den in terms:
        dim = max(n_num, len(den)) - 1
        for g, (d, m) in enumerate(groups):
            if len(d) == len(den) and np.array_equal(d, den):
                groups[g] = (d, max(m, dim))
                break
        else:
            groups.append((np.asarray(den, dtype=float), dim))
    return [(d, m) for d, m in groups if m > 0]


def _free_fit(terms: list[tuple[int, np.ndarray]], target: np.ndarray) -> np.ndarray:
    """The free response of the filters that best fits ``target`` over the first samples.

    The unknowns are fitted on the window of the module docstring; the fitted transient is
    then rebuilt over the whole record by one filter pass per denominator.
    """
    groups = _groups(terms)
    n = target.size
    dim = sum(m for _, m in groups)
    if dim == 0 or n == 0:
        return np.zeros(n)
    rho = max(_root_radius(d) for d, _ in groups)
    nw = min(n, _decay_length(rho, dim, X0_DECAY, minimum=X0_MIN_FACTOR * dim), X0_WINDOW_MAX)
    cols = []
    with np.errstate(all="ignore"):
        for den, m in groups:
            for i in range(min(m, nw)):
                impulse = np.zeros(nw)
                impulse[i] = 1.0
                cols.append(lfilter([1.0], den, impulse))
    basis = np.column_stack(cols)
    if not (np.all(np.isfinite(target[:nw])) and np.all(np.isfinite(basis))):
        return np.zeros(n)
    x0 = np.linalg.lstsq(basis, target[:nw], rcond=X0_RCOND)[0]
    out, pos = np.zeros(n), 0
    with np.errstate(all="ignore"):
        for den, m in groups:
            k = min(m, nw)
            seq = np.zeros(n)
            seq[:k] = x0[pos : pos + k]
            out += lfilter([1.0], den, seq)
            pos += k
    return out


# -- state-space models ---------------------------------------------------------------------------


def _ss_errors(ss: StateSpaceBlock, u: np.ndarray, y: np.ndarray, estimate: bool) -> np.ndarray:
    a, b, c, d = ss.predictor()
    with np.errstate(all="ignore"):
        e = y - simulate_discrete_ss(a, b, c, d, np.hstack([u, y]))[0]
    if estimate:
        e -= _ss_free_fit(a, c, e)
    return e


def _ss_free_fit(a: np.ndarray, c: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``C a^t x0`` over the whole record, ``x0`` fitted to ``target`` on its first samples."""
    fitted = fit_initial_state(a, c, target)
    if fitted is None:
        return np.zeros_like(target)
    n, ny, n_samp = a.shape[0], c.shape[0], target.shape[0]
    zeros_in = np.zeros((n_samp, 1))
    with np.errstate(all="ignore"):
        free = simulate_discrete_ss(
            a, np.zeros((n, 1)), c, np.zeros((ny, 1)), zeros_in, x0=fitted[0]
        )
    return free[0]


# -- helpers --------------------------------------------------------------------------------------


def _filter_errors(h: np.ndarray, e1: np.ndarray) -> np.ndarray:
    """``sum_i h_i e1(t - i)`` (matrix taps ``h``, shape (k, ny, ny))."""
    out = np.zeros_like(e1)
    for i in range(h.shape[0]):
        if not np.any(h[i]):
            continue
        out[i:] += e1[: e1.shape[0] - i] @ h[i].T
    return out


def _decay_length(rho: float, dim: int, decay: float, minimum: int) -> int:
    if dim == 0:
        return 0
    if not (0.0 <= rho < 1.0) or not math.isfinite(rho):
        return np.iinfo(np.int64).max
    if rho == 0.0:
        return max(minimum, dim)
    return max(minimum, dim, math.ceil(math.log(decay) / math.log(rho)) + dim)


def _root_radius(poly: np.ndarray) -> float:
    poly = np.trim_zeros(np.asarray(poly, dtype=float), "b")
    if poly.size <= 1:
        return 0.0
    return float(np.max(np.abs(np.roots(poly))))


def _spectral_radius(a: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(a)))) if a.size else 0.0


def _check_mode(initial_state: str) -> None:
    if initial_state not in INITIAL_STATES:
        raise InputDataError(
            f"initial_state must be one of {', '.join(INITIAL_STATES)}, got {initial_state!r}"
        )


def _check_input(model: Model, u) -> np.ndarray:
    u = np.asarray(u, dtype=float)
    if u.ndim == 1:
        u = u[:, None]
    if u.ndim != 2 or u.shape[1] != model.n_inputs:
        raise InputDataError(f"input has shape {u.shape}; the model has {model.n_inputs} input(s)")
    return u


def _check_output(model: Model, y, n: int) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    if y.ndim == 1:
        y = y[:, None]
    if y.shape != (n, model.n_outputs):
        raise InputDataError(
            f"output has shape {y.shape}; expected ({n}, {model.n_outputs}) for this model"
        )
    return y


def _check_data(model: Model, data: IOData) -> tuple[np.ndarray, np.ndarray]:
    """The record's input and output as deviations from the model's offsets."""
    u0, y0 = model.offset_arrays()
    u = _check_input(model, data.u)
    return u - u0, _check_output(model, data.y, u.shape[0]) - y0


# -- streamed: a long record block by block -------------------------------------------------------

#: Samples the first block of a streamed record must hold (unless the record is shorter): the
#: initial-state window of ``"estimate"`` (at most ``X0_WINDOW_MAX``) and the filters' orders.
STREAM_FIRST_BLOCK_MIN = X0_WINDOW_MAX + 1024


class StreamedPrediction:
    """:func:`simulate`, :func:`residuals` and :func:`predict` of one record fed block by block.

    Every filter carries its state from one block to the next (``lfilter`` states, the state
    vector of a state space, the last ``horizon - 1`` errors of the k-step filter); with
    ``"estimate"`` the initial state is fitted on the first block exactly as on the whole record
    (its window lies inside the first block) and its free response continued through the later
    blocks. The outputs equal the in-memory functions' to rounding.

    Parameters
    ----------
    model : Model
        Polynomial or state-space model (its offsets applied, as the in-memory functions do).
    n_samples : int
        Length of the record (for :func:`prediction_start` and :func:`evaluation_start`).
    initial_state : {"zero", "estimate", "discard"}
        The simulation's and the predictor's initial state (see the module docstring).
    discard_samples : int
        Samples dropped at least from the start.
    horizon : int
        ``k`` of the k-step prediction.
    errors : bool
        Whether to compute the errors and the prediction (False: the simulation alone; ``step``
        returns None for them).
    """

    def __init__(
        self,
        model: Model,
        n_samples: int,
        initial_state: str = "zero",
        discard_samples: int = 0,
        horizon: int = 1,
        errors: bool = True,
    ):
        _check_mode(initial_state)
        if int(horizon) < 1:
            raise InputDataError(f"prediction horizon must be >= 1, got {horizon}")
        self.model = model
        self.n = int(n_samples)
        self.estimate = initial_state == "estimate"
        self.start = prediction_start(model, initial_state, discard_samples, self.n)
        self.sim_start = evaluation_start(model, initial_state, discard_samples, self.n)
        self.h = noise_impulse_response(model, int(horizon))
        self.u0, self.y0 = model.offset_arrays()
        self.pos = 0
        self._e_hist = np.zeros((int(horizon) - 1, model.n_outputs))
        if model.ss is not None:
            self._sim = _SsSimulation(model.ss)
            self._err = _SsErrors(model.ss, self.estimate) if errors else None
        else:
            self._sim = _PolySimulation(model.poly)
            self._err = _PolyErrors(model.poly, self.estimate) if errors else None

    def step(self, u: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The next block: input ``u`` (n, nu) and output ``y`` (n, ny) as measured.

        Returns
        -------
        y_sim, e, y_pred : ndarray, shape (n, ny)
            The block's samples of ``simulate(model, data, initial_state=...)``, of
            ``residuals(...)`` (NaN before :attr:`start`) and of ``predict(..., horizon)``.
        """
        n = u.shape[0]
        first = self.pos == 0
        if first and n < min(self.n, STREAM_FIRST_BLOCK_MIN):
            raise ValueError(
                f"the first block holds {n} samples, fewer than {STREAM_FIRST_BLOCK_MIN}"
            )
        du = _check_input(self.model, u) - self.u0
        dy = _check_output(self.model, y, n) - self.y0
        with np.errstate(all="ignore"):
            y_sim = self._sim.step(du, dy, self.estimate, first) + self.y0
            if self._err is None:
                self.pos += n
                return y_sim, None, None
            e = self._err.step(du, dy, first, self.pos)
            idx = self.pos + np.arange(n)
            e[idx < self.start] = np.nan
            ek = self._k_step(np.nan_to_num(e, nan=0.0))
            y_pred = y - ek
            y_pred[idx < self.start] = np.nan
        self.pos += n
        return y_sim, e, y_pred

    def _k_step(self, e1: np.ndarray) -> np.ndarray:
        """:func:`_filter_errors` of the block, the previous ``k - 1`` errors as its history."""
        k = self.h.shape[0]
        if k == 1:
            return e1 @ self.h[0].T
        full = np.concatenate([self._e_hist, e1])
        out = _filter_errors(self.h, full)[k - 1 :]
        self._e_hist = full[-(k - 1) :]
        return out


class _FreeTail:
    """Continuation of a fitted free response (a sum of ``1 / den`` responses to sequences on
    the first samples) past the block it was fitted on: the recursion of the product of the
    denominators, started from the response's last samples."""

    def __init__(self, free: np.ndarray, dens: list[np.ndarray]):
        a = np.ones(1)
        for d in dens:
            a = np.convolve(a, d)
        self.a = a
        order = a.size - 1
        self.zi = lfiltic([1.0], a, free[::-1][:order]) if order else None

    def next(self, n: int) -> np.ndarray:
        if self.zi is None:
            return np.zeros(n)
        out, self.zi = lfilter([1.0], self.a, np.zeros(n), zi=self.zi)
        return out


class _Filter:
    """``lfilter(b, a, x)`` over consecutive blocks (its state carried)."""

    def __init__(self, b, a):
        self.b, self.a = np.asarray(b, dtype=float), np.asarray(a, dtype=float)
        self.zi = np.zeros(max(self.b.size, self.a.size) - 1)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.zi.size == 0:
            return lfilter(self.b, self.a, x)
        out, self.zi = lfilter(self.b, self.a, x, zi=self.zi)
        return out


class _Delay:
    """``x`` delayed by ``nk`` samples over consecutive blocks (zeros first)."""

    def __init__(self, nk: int):
        self.hist = np.zeros(int(nk))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if self.hist.size == 0:
            return x
        full = np.concatenate([self.hist, x])
        self.hist = full[-self.hist.size :]
        return full[: x.size]


class _PolySimulation:
    def __init__(self, blocks):
        self.blocks = blocks
        self.filters = [
            [(j, _Filter(_delayed(b.B[j], b.nk[j]), np.convolve(b.A, b.F[j])))
             for j in range(len(b.B)) if b.B[j].size]
            for b in blocks
        ]  # fmt: skip
        self.tails: list[_FreeTail | None] = [None] * len(blocks)

    def step(self, u, y, estimate: bool, first: bool) -> np.ndarray:
        out = np.empty((u.shape[0], len(self.blocks)))
        for i, block in enumerate(self.blocks):
            col = np.zeros(u.shape[0])
            for j, f in self.filters[i]:
                col += f(u[:, j])
            if estimate:
                if first:
                    terms = _sim_terms(block)
                    free = _free_fit(terms, y[:, i] - col)
                    self.tails[i] = _FreeTail(free, [d for d, _ in _groups(terms)])
                else:
                    free = self.tails[i].next(u.shape[0])
                col += free
            out[:, i] = col
        return out


class _PolyErrors:
    """:func:`sysdiag.model.predictor.one_step_errors` (or the ``"estimate"`` form of
    :func:`_poly_errors`) per output, over consecutive blocks."""

    def __init__(self, blocks, estimate: bool):
        self.blocks, self.estimate = blocks, estimate
        self.state = []
        for b in blocks:
            if estimate:
                terms = _predictor_terms(b)
                self.state.append({
                    "terms": [(_Filter(num, den), ch) for num, den, ch in terms],
                    "fit_terms": [(len(num), den) for num, den, _ in terms],
                    "tail": None,
                })  # fmt: skip
                continue
            o = b.poly_orders
            inputs = [
                (j, _Delay(o.nk[j]), _Filter(b.B[j], b.F[j]))
                for j in range(o.n_inputs)
                if b.B[j].size
            ]
            self.state.append({
                "inputs": inputs,
                "a": _Filter(b.A, [1.0]) if o.na else None,
                "d": _Filter(b.D, [1.0]) if o.nd else None,
                "c": _Filter([1.0], b.C) if o.nc else None,
                "n_start": o.n_start,
            })  # fmt: skip

    def step(self, u, y, first: bool, pos: int) -> np.ndarray:
        e = np.empty((u.shape[0], len(self.blocks)))
        for i, st in enumerate(self.state):
            if self.estimate:
                col = np.zeros(u.shape[0])
                for f, ch in st["terms"]:
                    col += f(y[:, i] if ch < 0 else u[:, ch])
                if first:
                    free = _free_fit(st["fit_terms"], col)
                    st["tail"] = _FreeTail(free, [d for d, _ in _groups(st["fit_terms"])])
                else:
                    free = st["tail"].next(u.shape[0])
                e[:, i] = col - free
                continue
            v = st["a"](y[:, i]) if st["a"] is not None else y[:, i].copy()
            for j, delay, f in st["inputs"]:
                v -= f(delay(u[:, j]))
            g = st["d"](v) if st["d"] is not None else v.copy()
            g[: max(st["n_start"] - pos, 0)] = 0.0
            e[:, i] = st["c"](g) if st["c"] is not None else g
        return e


class _SsSimulation:
    def __init__(self, ss: StateSpaceBlock):
        self.ss = ss
        self.x = np.zeros(ss.A.shape[0])
        self.x_free = None

    def step(self, u, y, estimate: bool, first: bool) -> np.ndarray:
        ss = self.ss
        y_sim, self.x = simulate_discrete_ss(ss.A, ss.B, ss.C, ss.D, u, x0=self.x)
        if estimate:
            y_sim = y_sim + self._free(ss.A, ss.C, y - y_sim, first)
        return y_sim

    def _free(self, a, c, target, first: bool) -> np.ndarray:
        if first:
            fitted = fit_initial_state(a, c, target)
            self.x_free = None if fitted is None else fitted[0]
        if self.x_free is None:
            return np.zeros_like(target)
        n, ny = a.shape[0], c.shape[0]
        free, self.x_free = simulate_discrete_ss(
            a, np.zeros((n, 1)), c, np.zeros((ny, 1)), np.zeros((target.shape[0], 1)),
            x0=self.x_free,
        )  # fmt: skip
        return free


class _SsErrors(_SsSimulation):
    def __init__(self, ss: StateSpaceBlock, estimate: bool):
        super().__init__(ss)
        self.pred = ss.predictor()
        self.estimate = estimate

    def step(self, u, y, first: bool, pos: int) -> np.ndarray:
        a, b, c, d = self.pred
        y_hat, self.x = simulate_discrete_ss(a, b, c, d, np.hstack([u, y]), x0=self.x)
        e = y - y_hat
        if self.estimate:
            e = e - self._free(a, c, e, first)
        return e
