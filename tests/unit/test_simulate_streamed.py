"""A model's simulation, residuals and k-step prediction over a record fed block by block equal
the in-memory ones (every filter's state carried; the initial state fitted on the first block)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from sysdiag.data import Channel, IOData
from sysdiag.model.simulate import (
    STREAM_FIRST_BLOCK_MIN,
    StreamedPrediction,
    predict,
    residuals,
    simulate,
)
from sysdiag.model.types import Model, PolyBlock, StateSpaceBlock

#: The same recursions cut at block boundaries (a state space's Markov blocks regrouped, a fitted
#: free response continued by the product of its denominators): rounding only.
STREAM_TOL = 1e-10
TS = 0.01
N = 3 * STREAM_FIRST_BLOCK_MIN + 517
BLOCK = STREAM_FIRST_BLOCK_MIN + 100

A2 = [1.0, -1.6, 0.8]


def _channels(prefix, n):
    role = "input" if prefix == "u" else "output"
    return [Channel(f"{prefix}{i + 1}", role=role) for i in range(n)]


def _model(kind: str) -> Model:
    offsets = {"u": [0.2, -0.1], "y": [1.5]}
    if kind == "ss":
        a = np.array([[0.9, 0.2], [-0.2, 0.85]])
        ss = StateSpaceBlock(
            a, [[1.0, 0.0], [0.5, 1.0]], [[1.0, 0.3]], [[0.0, 0.1]], K=[[0.4], [0.1]]
        )
        return Model("n4sid", TS, _channels("u", 2), _channels("y", 1), ss=ss, offsets=offsets)
    if kind == "arx":
        block = PolyBlock(A2, [[0.5, 0.2], [0.3]], [1.0], [1.0], [[1.0], [1.0]], [1, 2])
        structure = "arx"
    elif kind == "armax":
        block = PolyBlock(A2, [[0.5, 0.2], [0.3]], [1.0, 0.5], [1.0], [[1.0], [1.0]], [1, 0])
        structure = "armax"
    else:  # bj-like: every polynomial
        block = PolyBlock(
            [1.0], [[0.5, 0.2], [0.3]], [1.0, 0.4], [1.0, -0.7], [A2, [1.0, -0.5]], [2, 1]
        )
        structure = "bj"
    return Model(structure, TS, _channels("u", 2), _channels("y", 1), poly=[block], offsets=offsets)


def _data(seed=0) -> IOData:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((N, 2)) + [0.2, -0.1]
    y = lfilter([0.0, 0.5, 0.2], A2, u[:, 0]) + lfilter([0.0, 0.0, 0.3], [1.0, -0.5], u[:, 1])
    y = y + 3.0 * 0.9 ** np.arange(N) + 0.05 * rng.standard_normal(N) + 1.5  # a transient
    return IOData(u, y[:, None], TS)


def _streamed(model, data, initial_state, horizon):
    sp = StreamedPrediction(model, data.n_samples, initial_state, 0, horizon)
    parts = [sp.step(data.u[k : k + BLOCK], data.y[k : k + BLOCK]) for k in range(0, N, BLOCK)]
    return [np.concatenate([p[i] for p in parts]) for i in range(3)], sp


def _close(actual, desired):
    scale = float(np.nanmax(np.abs(desired)))
    np.testing.assert_allclose(actual, desired, rtol=STREAM_TOL, atol=STREAM_TOL * scale)


@pytest.mark.parametrize("kind", ["arx", "armax", "bj", "ss"])
@pytest.mark.parametrize("initial_state", ["zero", "estimate", "discard"])
@pytest.mark.parametrize("horizon", [1, 3])
def test_streamed_equals_in_memory(kind, initial_state, horizon):
    model, data = _model(kind), _data()
    (y_sim, e, y_pred), sp = _streamed(model, data, initial_state, horizon)
    _close(y_sim, simulate(model, data, initial_state=initial_state))
    ref_e = residuals(model, data, initial_state)
    np.testing.assert_array_equal(np.isnan(e), np.isnan(ref_e))
    _close(e, ref_e)
    ref_pred = predict(model, data, horizon, initial_state)
    np.testing.assert_array_equal(np.isnan(y_pred), np.isnan(ref_pred))
    _close(y_pred, ref_pred)


def test_a_first_block_shorter_than_the_initial_state_window_is_refused():
    model, data = _model("armax"), _data()
    sp = StreamedPrediction(model, N, "estimate")
    with pytest.raises(ValueError, match="first block"):
        sp.step(data.u[:100], data.y[:100])
