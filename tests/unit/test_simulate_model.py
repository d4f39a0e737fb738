"""Simulation, k-step prediction and residuals of a model on data, against known truths:
python-control's forced response, the estimators' own prediction errors, a brute-force
conditional-expectation predictor and a noise-free record with a non-zero initial state."""

from __future__ import annotations

import control
import numpy as np
import pytest
from scipy.signal import lfilter, lfiltic

from sysdiag.data import Channel, IOData
from sysdiag.errors import InputDataError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.registry import fit
from sysdiag.model.simulate import (
    noise_impulse_response,
    predict,
    prediction_start,
    residuals,
    simulate,
    transient_length,
)
from sysdiag.model.types import Model, PolyBlock, StateSpaceBlock

SIM_TOL = 1e-10  # relative: two exact linear recursions in floating point
RESID_TOL = 1e-10  # relative to the RMS error: the same predictor computed twice
# The subspace estimator subtracts the fitted initial response only inside its window (where it
# has decayed to 1e-8), simulate_model over the whole record: they differ by that remainder.
SS_RESID_TOL = 1e-8
TS = 0.1
N = 400

A4 = [1.0, -3.0077, 3.5001, -1.8096, 0.3407]  # the twin rotor of configs/trms.yaml
B4 = [0.0097, -0.0086, 0.006, 0.0284]


def _rng(seed: int = 0):
    return np.random.default_rng(seed)


def _poly_model(A, B, C=(1.0,), D=(1.0,), F=(1.0,), nk=1, structure="poly", n_inputs=1):
    Bs = B if n_inputs > 1 else [B]
    Fs = F if n_inputs > 1 else [F]
    nks = nk if n_inputs > 1 else [nk]
    block = PolyBlock(A, Bs, C, D, Fs, nks)
    return Model(structure, TS, _channels("u", n_inputs), _channels("y", 1), poly=[block])


def _channels(prefix, n):
    role = "input" if prefix == "u" else "output"
    return [Channel(f"{prefix}{i + 1}", role=role) for i in range(n)]


def _armax_data(seed: int = 1, n: int = N, c=(1.0, 0.5), noise_std: float = 0.01) -> IOData:
    rng = _rng(seed)
    u = rng.choice([-1.0, 1.0], n)
    e = noise_std * rng.standard_normal(n)
    y = lfilter(np.concatenate([[0.0], B4]), A4, u) + lfilter(c, A4, e)
    return IOData(u, y, TS)


# -- free run against python-control ---------------------------------------------------------------


def test_free_run_matches_control_forced_response_siso():
    model = _poly_model(A4, B4, C=[1.0, 0.5], nk=2)
    u = _rng(2).standard_normal(N)
    y = simulate(model, u[:, None])[:, 0]
    ref = control.forced_response(model.to_control(), T=TS * np.arange(N), U=u).outputs
    assert np.max(np.abs(y - ref)) <= SIM_TOL * np.max(np.abs(ref))


def test_free_run_matches_control_for_two_inputs_with_f_polynomials():
    model = _poly_model(
        [1.0, -0.7],
        [[0.5, 0.2], [1.0]],
        F=[[1.0, -0.5], [1.0, -1.2, 0.5]],
        nk=[1, 3],
        n_inputs=2,
    )
    u = _rng(3).standard_normal((N, 2))
    y = simulate(model, u)[:, 0]
    t = TS * np.arange(N)
    ref = sum(  # python-control converts MIMO transfer functions only with slycot: per input
        control.forced_response(control.tf(*model.transfer(0, j), TS), T=t, U=u[:, j]).outputs
        for j in range(2)
    )
    assert np.max(np.abs(y - ref)) <= SIM_TOL * np.max(np.abs(ref))


def test_free_run_matches_control_for_state_space():
    a = np.array([[0.9, 0.2], [-0.2, 0.8]])
    b = np.array([[1.0, 0.0], [0.5, 1.0]])
    c = np.array([[1.0, 0.0], [0.3, 1.0]])
    d = np.array([[0.0, 0.1], [0.0, 0.0]])
    ss = StateSpaceBlock(a, b, c, d, K=np.eye(2) * 0.3)
    model = Model("ss", TS, _channels("u", 2), _channels("y", 2), ss=ss)
    u = _rng(4).standard_normal((N, 2))
    y = simulate(model, u)
    ref = control.forced_response(model.to_control(), T=TS * np.arange(N), U=u.T).outputs.T
    assert np.max(np.abs(y - ref)) <= SIM_TOL * np.max(np.abs(ref))


def test_estimated_initial_state_recovers_a_noise_free_record_started_away_from_rest():
    model = _poly_model(A4, B4, nk=1)
    u = _rng(5).standard_normal(N)
    num = np.concatenate([[0.0], B4])
    zi = lfiltic(num, A4, y=[0.4, 0.1, -0.3, 0.2])  # the plant was moving before the record
    y = lfilter(num, A4, u, zi=zi)[0]
    data = IOData(u, y, TS)
    est = simulate(model, data, initial_state="estimate")[:, 0]
    rest = simulate(model, data, initial_state="zero")[:, 0]
    assert np.max(np.abs(est - y)) <= 1e-8 * np.max(np.abs(y))
    assert np.max(np.abs(rest - y)) > 0.1 * np.max(np.abs(y))
    e = residuals(model, data, initial_state="estimate")[:, 0]
    assert np.max(np.abs(e)) <= 1e-8 * np.max(np.abs(y))


def test_estimate_needs_the_output_and_modes_are_checked():
    model = _poly_model([1.0, -0.5], [1.0])
    with pytest.raises(InputDataError, match="measured output"):
        simulate(model, np.ones((10, 1)), initial_state="estimate")
    with pytest.raises(InputDataError, match="initial_state"):
        simulate(model, np.ones((10, 1)), initial_state="guess")
    with pytest.raises(InputDataError, match="input"):
        simulate(model, np.ones((10, 2)))


# -- residuals equal the estimators' own prediction errors ----------------------------------------


def _spy_pem(monkeypatch):
    import sysdiag.identify.pem.estimator as pem

    captured = []
    original = pem.minimize

    def spy(*args, **kwargs):
        res = original(*args, **kwargs)
        captured.append(res)
        return res

    monkeypatch.setattr(pem, "minimize", spy)
    return captured


def _spy_arx(monkeypatch):
    import sysdiag.identify.arx as arx

    captured = []
    original = arx.fit_arx_block

    def spy(*args, **kwargs):
        res = original(*args, **kwargs)
        captured.append(res)
        return res

    monkeypatch.setattr(arx, "fit_arx_block", spy)
    return captured


@pytest.mark.parametrize(
    "cfg",
    [
        {"structure": "armax", "na": 4, "nb": 4, "nc": 1, "nk": 1},
        # one start: with several (nf >= 3 tries all), the spy's last search need not be the
        # one that won
        {"structure": "oe", "nb": 4, "nf": 4, "nk": 1, "starts": "single"},
        {"structure": "bj", "nb": 2, "nc": 1, "nd": 2, "nf": 2, "nk": 2},
    ],
    ids=["armax", "oe", "bj"],
)
def test_residuals_equal_the_pem_estimators_errors(monkeypatch, cfg):
    data = _armax_data()
    captured = _spy_pem(monkeypatch)
    model = fit(data, IdentifyConfig(**cfg)).model
    own = np.concatenate(captured[-1].errors)
    e = residuals(model, data, initial_state="zero")[:, 0]
    start = prediction_start(model, "zero", 0, data.n_samples)
    assert np.all(np.isnan(e[:start]))
    assert e[start:].shape == own.shape
    scale = np.sqrt(np.mean(own**2))
    np.testing.assert_allclose(e[start:], own, rtol=0, atol=RESID_TOL * scale)
    assert np.mean(e[start:] ** 2) == pytest.approx(model.fit["loss"], rel=RESID_TOL)


def test_residuals_equal_the_arx_estimators_errors(monkeypatch):
    data = _armax_data(seed=6)
    captured = _spy_arx(monkeypatch)
    model = fit(data, IdentifyConfig(structure="arx", na=2, nb=3, nk=2)).model
    own = captured[-1].residuals
    e = residuals(model, data, initial_state="zero")[:, 0]
    start = prediction_start(model, "zero", 0, data.n_samples)
    assert start == 4  # max(na, nk + nb - 1): the estimator's first regression row
    scale = np.sqrt(np.mean(own**2))
    np.testing.assert_allclose(e[start:], own, rtol=0, atol=RESID_TOL * scale)
    assert np.mean(e[start:] ** 2) == pytest.approx(model.fit["loss"], rel=RESID_TOL)


def test_residuals_equal_the_subspace_estimators_errors():
    from sysdiag.identify.subspace.estimators import prediction_errors

    data = _armax_data(seed=7, n=600)
    # block rows pinned: SS_RESID_TOL is the remainder of this model's initial response
    cfg = IdentifyConfig(structure="n4sid", order=4, block_rows=10)
    model = fit(data, cfg).model
    u0, y0 = model.offset_arrays()  # the estimator saw the deviations from the data's means
    own = prediction_errors(model.ss, data.u - u0, data.y - y0)
    e = residuals(model, data, initial_state="estimate")
    np.testing.assert_allclose(e, own, rtol=0, atol=SS_RESID_TOL * np.sqrt(np.mean(own**2)))


# -- k-step prediction -----------------------------------------------------------------------------


def _brute_force_armax(model: Model, data: IOData, k: int, e1: np.ndarray) -> np.ndarray:
    """E[y(t) | y up to t-k, u]: run A y = B u + C e forward from t-k with future e = 0."""
    b = model.poly[0]
    a, c = b.A, b.C
    bq = np.concatenate([np.zeros(b.nk[0]), b.B[0]])
    y, u = data.y[:, 0], data.u[:, 0]
    out = np.full(y.size, np.nan)
    for t in range(y.size):
        s = t - k
        yy = {tau: y[tau] for tau in range(max(0, s - len(a)), s + 1)}
        for tau in range(s + 1, t + 1):
            acc = -sum(a[i] * yy.get(tau - i, 0.0) for i in range(1, len(a)))
            acc += sum(bq[i] * u[tau - i] for i in range(len(bq)) if tau - i >= 0)
            acc += sum(c[i] * e1[tau - i] for i in range(1, len(c)) if 0 <= tau - i <= s)
            yy[tau] = acc
        out[t] = yy[t]
    return out


@pytest.mark.parametrize("k", [1, 2, 5])
def test_k_step_prediction_is_the_conditional_expectation(k):
    model = _poly_model(A4, B4, C=[1.0, 0.5, 0.2], nk=1, structure="armax")
    data = _armax_data(seed=8, n=200, c=(1.0, 0.5, 0.2))
    e1 = np.nan_to_num(residuals(model, data, initial_state="zero")[:, 0])
    y_hat = predict(model, data, horizon=k, initial_state="zero")[:, 0]
    ref = _brute_force_armax(model, data, k, e1)
    start = prediction_start(model, "zero", 0, data.n_samples) + k - 1
    scale = np.max(np.abs(data.y))
    np.testing.assert_allclose(y_hat[start:], ref[start:], rtol=0, atol=SIM_TOL * scale)


def test_one_step_prediction_is_output_minus_residuals_and_oe_predicts_by_simulation():
    data = _armax_data(seed=9)
    armax = _poly_model(A4, B4, C=[1.0, 0.5])
    np.testing.assert_allclose(
        predict(armax, data, 1, "estimate"), data.y - residuals(armax, data, "estimate")
    )
    oe = _poly_model([1.0], B4, F=A4)
    for k in (1, 3, 10):
        np.testing.assert_allclose(predict(oe, data, k, "zero"), simulate(oe, data), atol=1e-12)
    np.testing.assert_allclose(predict(armax, data, None, "zero"), simulate(armax, data))


def test_noise_impulse_response_is_c_over_a_d_and_c_a_k_for_state_space():
    model = _poly_model([1.0, -0.5], [1.0], C=[1.0, 0.3], D=[1.0, -0.2])
    h = noise_impulse_response(model, 4)[:, 0, 0]
    impulse = np.eye(1, 4)[0]
    np.testing.assert_allclose(h, lfilter([1.0, 0.3], np.convolve([1, -0.5], [1, -0.2]), impulse))
    a, c, kk = np.array([[0.5]]), np.array([[2.0]]), np.array([[0.1]])
    block = StateSpaceBlock(a, np.ones((1, 1)), c, np.zeros((1, 1)), K=kk)
    ss = Model("ss", TS, _channels("u", 1), _channels("y", 1), ss=block)
    np.testing.assert_allclose(noise_impulse_response(ss, 3)[:, 0, 0], [1.0, 0.2, 0.1])


def test_state_space_k_step_prediction_iterates_the_kalman_predictor():
    a = np.array([[0.8, 0.3], [0.0, 0.6]])
    b = np.array([[1.0], [0.5]])
    c = np.array([[1.0, 0.0]])
    kk = np.array([[0.4], [0.2]])
    block = StateSpaceBlock(a, b, c, np.zeros((1, 1)), K=kk)
    model = Model("ss", TS, _channels("u", 1), _channels("y", 1), ss=block)
    rng = _rng(10)
    u = rng.standard_normal(150)
    y = simulate(model, u[:, None])[:, 0] + 0.1 * rng.standard_normal(150)
    data = IOData(u, y, TS)
    k = 3
    x = np.zeros(2)
    states = []
    for t in range(150):  # one-step Kalman predictor x(t|t-1)
        states.append(x.copy())
        x = a @ x + b[:, 0] * u[t] + kk[:, 0] * (y[t] - c @ x)
    ref = np.full(150, np.nan)
    for t in range(k - 1, 150):
        xs = states[t - k + 1]  # x(t-k+1 | t-k)
        for tau in range(t - k + 1, t):
            xs = a @ xs + b[:, 0] * u[tau]
        ref[t] = (c @ xs)[0]
    y_hat = predict(model, data, k, "zero")[:, 0]
    np.testing.assert_allclose(y_hat[k - 1 :], ref[k - 1 :], atol=SIM_TOL * np.max(np.abs(y)))


def test_discard_drops_the_transient_and_zero_keeps_the_estimators_start():
    model = _poly_model(A4, B4, C=[1.0, 0.5], structure="armax")
    data = _armax_data(seed=11)
    n = data.n_samples
    length = transient_length(model, n, predictor=True)
    assert 4 < length < n
    e = residuals(model, data, "discard")
    assert np.all(np.isnan(e[:length])) and np.all(np.isfinite(e[length:]))
    assert prediction_start(model, "discard", 7, n) == 7
    assert prediction_start(model, "zero", 0, n) == 4
    assert prediction_start(model, "estimate", 0, n) == 0
