"""Recursive estimators (RLS, Kalman-filter form, recursive OE), each against a known truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.recursive import estimators as recursive
from sysdiag.identify.recursive.estimators import (
    RecursiveTrajectory,
    fit_recursive,
    modal_trajectory,
)
from sysdiag.identify.recursive.kernels import numba_available
from sysdiag.plants.simulate import simulate
from sysdiag.testing.recursive_throughput import throughput

# --- tolerances -----------------------------------------------------------------------------
#: RLS with lambda = 1 against the regularised batch least squares (relative, end of record).
BATCH_REL_TOL = 1e-6
#: Recursive covariance against the batch one (relative).
COV_REL_TOL = 1e-6
#: Noise-variance estimate against the true equation-noise variance (relative).
NOISE_VAR_REL_TOL = 0.1
#: Nozzle: natural-frequency band (relative) before and after the stiffness drop.
FREQ_TOL = 0.01
#: Nozzle: plain RLS's RMS frequency error before the drop is at least this many times rpem's.
RLS_BIAS_RATIO = 10.0
#: Kalman form: RMS tracking error at most this fraction of lambda = 1 RLS's.
KALMAN_GAIN = 0.5
#: Output-error recursions on a well-damped plant: absolute parameter error at the end.
OE_PARAM_TOL = 0.05
#: Modal conversion of exact ZOH poles (relative).
MODAL_REL_TOL = 1e-9
#: numba-compiled loop against the plain Python one (relative to each parameter's largest value).
JIT_REL_TOL = 1e-12

# --- plants ---------------------------------------------------------------------------------
ARX_A = [1.0, -1.5, 0.7]
ARX_B = [1.0, 0.5]
ARX_NOISE_STD = 0.1
ARX_SAMPLES = 2000

NOZZLE = {"type": "sdof", "m": 2.0, "k": 6000.0, "c": 5.0, "output": "displacement"}
NOZZLE_TS = 0.002
NOZZLE_DURATION = 20.0
NOZZLE_FAULT_AT = 10.0
NOZZLE_STIFFNESS_CHANGE = -0.10
NOZZLE_SNR_DB = 40.0
NOZZLE_FORGETTING = 0.995
#: End of the initial convergence window: from here to the drop the estimate is within 1 %.
NOZZLE_CONVERGED = 2.0
#: The estimate is within 1 % of the new value from 2 s after the drop on.
NOZZLE_SETTLED = NOZZLE_FAULT_AT + 2.0
NOZZLE_SEEDS = (0, 1, 2, 3, 4)


def _arx_data(seed: int = 0, n: int = ARX_SAMPLES) -> IOData:
    plant = {"type": "polynomial", "ts": 1.0, "A": ARX_A, "B": ARX_B, "nk": 1}
    u = np.random.default_rng(seed).standard_normal(n)
    sim = simulate(plant, u, 1.0, noise={"std": ARX_NOISE_STD, "use_model": True}, seed=seed + 1)
    return IOData(sim.u_applied, sim.y, 1.0)


def _cfg(**kw) -> IdentifyConfig:
    base = {"structure": "rls", "rls_method": "rls", "na": 2, "nb": 2, "nk": 1}
    base.update(kw)
    return IdentifyConfig(**base)


def _arx_regressor(u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Rows ``[-y(t-1), -y(t-2), u(t-1), u(t-2)]``, zeros before the record."""
    lag = lambda x, k: np.concatenate([np.zeros(k), x[:-k]])  # noqa: E731
    return np.column_stack([-lag(y, 1), -lag(y, 2), lag(u, 1), lag(u, 2)])


def _ridge_lstsq(phi: np.ndarray, y: np.ndarray, prior_precision: np.ndarray) -> np.ndarray:
    """argmin ||y - phi theta||^2 + theta^T diag(prior_precision) theta."""
    a = np.vstack([phi, np.diag(np.sqrt(prior_precision))])
    b = np.concatenate([y, np.zeros(phi.shape[1])])
    return np.linalg.lstsq(a, b, rcond=None)[0]


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


# --- 1. RLS = batch least squares -----------------------------------------------------------
def test_rls_lambda_one_equals_batch_least_squares():
    data = _arx_data()
    model, traj = fit_recursive(data, _cfg(), normalize=False)
    phi = _arx_regressor(data.u[:, 0], data.y[:, 0])
    prior = np.full(4, 1.0 / recursive.DEFAULT_P0)
    for stop in (ARX_SAMPLES // 10, ARX_SAMPLES):
        ref = _ridge_lstsq(phi[:stop], data.y[:stop, 0], prior)
        assert _rel(traj.theta[stop - 1], ref) < BATCH_REL_TOL
    np.testing.assert_allclose(model.parameter_vector(), traj.theta[-1])
    p_batch = np.linalg.inv(phi.T @ phi + np.diag(prior))
    sigma2 = float(model.noise_variance[0])
    assert _rel(model.covariance, sigma2 * p_batch) < COV_REL_TOL
    assert abs(sigma2 / ARX_NOISE_STD**2 - 1.0) < NOISE_VAR_REL_TOL
    np.testing.assert_allclose(traj.theta_std[-1], np.sqrt(np.diag(model.covariance)))


def test_normalised_rls_equals_batch_with_the_scaled_prior():
    data = _arx_data(seed=3)
    _, traj = fit_recursive(data, _cfg())
    rms_u = np.sqrt(np.mean(data.u[:, 0] ** 2))
    rms_y = np.sqrt(np.mean(data.y[:, 0] ** 2))
    scale = np.array([1.0, 1.0, rms_y / rms_u, rms_y / rms_u])
    prior = 1.0 / (recursive.DEFAULT_P0 * scale**2)
    phi = _arx_regressor(data.u[:, 0], data.y[:, 0])
    assert _rel(traj.theta[-1], _ridge_lstsq(phi, data.y[:, 0], prior)) < BATCH_REL_TOL


def test_rls_recovers_the_arx_plant():
    model, _ = fit_recursive(_arx_data(n=20000), _cfg())
    truth = np.array([*ARX_A[1:], *ARX_B])
    err = np.abs(model.parameter_vector() - truth)
    assert np.all(err < 4.0 * model.standard_errors() + 1e-12)
    assert model.structure == "rls"
    assert model.parameter_names() == ["a1", "a2", "b1_0", "b1_1"]
    assert model.info["method"] == "rls"


def test_kalman_without_drift_is_rls():
    data = _arx_data()
    _, rls = fit_recursive(data, _cfg())
    _, kal = fit_recursive(data, _cfg(rls_method="kalman", drift=0.0), noise_variance=0.5)
    np.testing.assert_allclose(kal.theta, rls.theta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(kal.noise_variance, 0.5, rtol=1e-12)


# --- 2. nozzle tracking ---------------------------------------------------------------------
def _nozzle(seed: int) -> IOData:
    n = int(round(NOZZLE_DURATION / NOZZLE_TS))
    force = np.random.default_rng(seed).standard_normal(n)
    fault = {"kind": "stiffness", "change": NOZZLE_STIFFNESS_CHANGE, "at": NOZZLE_FAULT_AT}
    sim = simulate(NOZZLE, force, NOZZLE_TS, {"snr_db": NOZZLE_SNR_DB}, [fault], seed=seed)
    return IOData(sim.u_applied, sim.y, NOZZLE_TS)


def _natural_hz(stiffness: float) -> float:
    return float(np.sqrt(stiffness / NOZZLE["m"]) / (2.0 * np.pi))


@pytest.mark.parametrize("seed", NOZZLE_SEEDS)
def test_rpem_tracks_the_nozzle_stiffness_drop(seed):
    data = _nozzle(seed)
    t = data.time
    f_old = _natural_hz(NOZZLE["k"])
    f_new = _natural_hz((1.0 + NOZZLE_STIFFNESS_CHANGE) * NOZZLE["k"])
    before = (t >= NOZZLE_CONVERGED) & (t < NOZZLE_FAULT_AT)
    after = t >= NOZZLE_SETTLED

    oe_cfg = _cfg(rls_method="rpem", na=0, nf=2, forgetting=NOZZLE_FORGETTING)
    model, traj = fit_recursive(data, oe_cfg)
    wn = modal_trajectory(traj)["wn_hz"]
    assert np.max(np.abs(wn[before] / f_old - 1.0)) < FREQ_TOL
    assert np.max(np.abs(wn[after] / f_new - 1.0)) < FREQ_TOL
    assert model.info["oe_form"] == "prefiltered"

    # plain RLS on the ARX regressor is biased by the output noise: far larger errors
    _, arx_traj = fit_recursive(data, _cfg(forgetting=NOZZLE_FORGETTING))
    wn_arx = modal_trajectory(arx_traj)["wn_hz"]
    rms_oe = np.sqrt(np.mean((wn[before] / f_old - 1.0) ** 2))
    rms_arx = np.sqrt(np.mean((wn_arx[before] / f_old - 1.0) ** 2))
    assert rms_arx > RLS_BIAS_RATIO * rms_oe


# --- 3. Kalman form tracks a drifting parameter ---------------------------------------------
def test_kalman_tracks_a_drifting_parameter_better_than_rls():
    n, a1 = 4000, -0.8
    rng = np.random.default_rng(7)
    u = rng.standard_normal(n)
    e = ARX_NOISE_STD * rng.standard_normal(n)
    b = np.linspace(1.0, 2.0, n)  # b(t) drifts by 1e-4 ... 2.5e-4 per sample
    y = np.zeros(n)
    for k in range(1, n):
        y[k] = -a1 * y[k - 1] + b[k] * u[k - 1] + e[k]
    data = IOData(u, y, 1.0)
    cfg = _cfg(na=1, nb=1)
    _, rls = fit_recursive(data, cfg)
    _, kal = fit_recursive(data, _cfg(na=1, nb=1, rls_method="kalman", drift=1e-6))
    tail = slice(n // 4, None)
    rms_rls = np.sqrt(np.mean((rls.theta[tail, 1] - b[tail]) ** 2))
    rms_kal = np.sqrt(np.mean((kal.theta[tail, 1] - b[tail]) ** 2))
    assert rms_kal < KALMAN_GAIN * rms_rls


# --- output-error recursions on a well-damped plant -----------------------------------------
OE_B, OE_F = [1.0, 0.5], [1.0, -1.5, 0.7]
#: Output-noise std relative to the clean output's.
OE_NOISE_REL = 0.05


@pytest.mark.parametrize("form", ["prefiltered", "gradient"])
def test_rpem_forms_converge_to_an_oe_plant(form):
    n = 5000
    rng = np.random.default_rng(11)
    u = rng.standard_normal(n)
    y0 = signal.lfilter([0.0, *OE_B], OE_F, u)
    y = y0 + OE_NOISE_REL * np.std(y0) * rng.standard_normal(n)
    model, traj = fit_recursive(IOData(u, y, 1.0), _cfg(rls_method="rpem", na=0, nf=2),
                                oe_form=form)  # fmt: skip
    truth = np.array([*OE_B, *OE_F[1:]])
    assert np.all(np.abs(model.parameter_vector() - truth) < OE_PARAM_TOL)
    assert model.poly[0].A.tolist() == [1.0]
    np.testing.assert_allclose(model.poly[0].F[0][1:], traj.theta[-1, 2:])
    assert model.parameter_names() == ["b1_0", "b1_1", "f1_1", "f1_2"]


def test_rpem_gradient_form_two_inputs():
    n = 6000
    rng = np.random.default_rng(5)
    u = rng.standard_normal((n, 2))
    b1, f1, b2, f2 = [1.0], [1.0, -0.8], [0.5, 0.3], [1.0, -1.2, 0.5]
    y = signal.lfilter([0.0, *b1], f1, u[:, 0]) + signal.lfilter([0.0, *b2], f2, u[:, 1])
    y = y + 0.01 * np.std(y) * rng.standard_normal(n)
    cfg = _cfg(rls_method="rpem", na=0, nb=[1, 2], nf=[1, 2])
    model, _ = fit_recursive(IOData(u, y, 1.0), cfg)
    assert model.info["oe_form"] == "gradient"
    truth = np.array([*b1, *b2, *f1[1:], *f2[1:]])
    assert np.all(np.abs(model.parameter_vector() - truth) < OE_PARAM_TOL)


# --- modal trajectory, arrays, multi-output -------------------------------------------------
def _trajectory(coef: np.ndarray, ts: float) -> RecursiveTrajectory:
    n, na = coef.shape
    theta = np.hstack([coef, np.ones((n, 1))])
    return RecursiveTrajectory(
        time=np.arange(n) * ts, theta=theta, theta_std=np.zeros_like(theta),
        names=[f"a{i + 1}" for i in range(na)] + ["b1_0"], noise_variance=np.zeros((n, 1)),
        prediction_error=np.zeros((n, 1)), ts=ts, method="rls",
        orders=[{"na": na, "nb": [1], "nf": [0], "nk": [1]}],
    )  # fmt: skip


def test_modal_trajectory_inverts_zoh_poles():
    ts, wn, zeta = 0.002, np.array([2 * np.pi * 8.7, 50.0]), np.array([0.02, 1.5])
    s_pairs = [np.roots([1.0, 2 * z * w, w * w]) for w, z in zip(wn, zeta, strict=True)]
    coef = np.array([np.real(np.poly(np.exp(s * ts)))[1:] for s in s_pairs])
    m = modal_trajectory(_trajectory(coef, ts))
    np.testing.assert_allclose(m["wn_hz"], wn / (2 * np.pi), rtol=MODAL_REL_TOL)
    np.testing.assert_allclose(m["zeta"], zeta, rtol=MODAL_REL_TOL)


def test_modal_trajectory_higher_order_sorted_per_pole():
    ts = 0.01
    poles = np.exp(ts * np.array([-1 + 20j, -1 - 20j, -2 + 60j, -2 - 60j]))
    coef = np.real(np.poly(poles))[1:][None, :]
    m = modal_trajectory(_trajectory(coef, ts))
    assert m["wn_hz"].shape == (1, 4)
    expect = np.sort(np.abs([-1 + 20j, -1 - 20j, -2 + 60j, -2 - 60j])) / (2 * np.pi)
    np.testing.assert_allclose(m["wn_hz"][0], expect, rtol=MODAL_REL_TOL)


def test_to_arrays_columns():
    data = _arx_data()
    _, traj = fit_recursive(data, _cfg())
    t, cols = traj.to_arrays()
    np.testing.assert_array_equal(t, data.time)
    names = ["a1", "a2", "b1_0", "b1_1"]
    assert list(cols) == [*names, *(f"{n}_std" for n in names), "noise_variance",
                          "prediction_error", "wn_hz", "zeta"]  # fmt: skip
    assert all(c.shape == (data.n_samples,) for c in cols.values())
    assert "wn_hz" not in traj.to_arrays(modal=False)[1]


def test_outputs_are_estimated_independently():
    a, b = _arx_data(seed=1), _arx_data(seed=2)
    both = IOData(a.u, np.column_stack([a.y[:, 0], b.y[:, 0] + 0.1 * a.u[:, 0]]), 1.0)
    model, traj = fit_recursive(both, _cfg())
    _, single = fit_recursive(a, _cfg())
    np.testing.assert_allclose(traj.theta[:, :4], single.theta)
    assert traj.names[:2] == ["y1.a1", "y1.a2"] and traj.names[4] == "y2.a1"
    assert model.covariance.shape == (8, 8)
    assert "y2.wn_hz" in traj.to_arrays()[1]


def test_progress_reports_samples(monkeypatch):
    monkeypatch.setattr(recursive, "CHUNK", 500)
    calls = []
    fit_recursive(_arx_data(), _cfg(), progress=lambda done, total: calls.append((done, total)))
    assert calls == [(k, ARX_SAMPLES) for k in range(500, ARX_SAMPLES + 1, 500)]


# --- errors ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kw",
    [
        {"na": None},
        {"nc": 1},
        {"nf": 2},
        {"rls_method": "rpem", "na": 2, "nf": 2},
        {"rls_method": "rpem", "na": 0, "nf": None},
        {"nb": [2, 2]},
    ],
)
def test_bad_orders(kw):
    with pytest.raises(ConfigError):
        fit_recursive(_arx_data(n=100), _cfg(**kw))


def test_bad_options():
    data = _arx_data(n=100)
    with pytest.raises(ConfigError):
        fit_recursive(data, _cfg(), theta0=np.zeros(3))
    with pytest.raises(ConfigError):
        fit_recursive(data, _cfg(), p0=0.0)
    with pytest.raises(ConfigError):
        fit_recursive(data, _cfg(rls_method="kalman"), noise_variance=-1.0)
    with pytest.raises(ConfigError):
        fit_recursive(data, _cfg(rls_method="rpem", na=0, nf=2), theta0=[0, 0, -2.5, 1.5])
    with pytest.raises(EstimationError):
        fit_recursive(IOData(np.zeros(100), data.y, 1.0), _cfg())


# --- numba ----------------------------------------------------------------------------------
@pytest.mark.skipif(not numba_available(), reason="numba not installed")
@pytest.mark.parametrize("method", ["rls", "kalman", "prefiltered", "gradient"])
def test_compiled_loop_matches_python(method):
    if method == "gradient":
        # the nozzle's initial transient amplifies rounding differences (summation order of
        # P phi) in the gradient form; a well-damped plant keeps the comparison at rounding
        rng = np.random.default_rng(2)
        u = rng.standard_normal(3000)
        y = signal.lfilter([0.0, *OE_B], OE_F, u) + 0.1 * rng.standard_normal(3000)
        data = IOData(u, y, 1.0)
    else:
        data = _nozzle(0).select(0, 3000)
    if method in ("rls", "kalman"):
        cfg, kw = _cfg(rls_method=method, drift=1e-8, forgetting=0.995), {}
    else:
        cfg, kw = _cfg(rls_method="rpem", na=0, nf=2, forgetting=0.995), {"oe_form": method}
    _, py = fit_recursive(data, cfg, jit=False, **kw)
    _, jit = fit_recursive(data, cfg, jit=True, **kw)
    # relative to each parameter's scale over the record (entries pass through zero)
    scale = np.max(np.abs(py.theta), axis=0)
    worst = float(np.max(np.max(np.abs(jit.theta - py.theta), axis=0) / scale))
    assert worst < JIT_REL_TOL, worst
    # the standard errors and noise variance, converted to physical units by the compiled
    # one-pass loop or by numpy
    for name in ("theta_std", "noise_variance"):
        a, b = getattr(jit, name), getattr(py, name)
        ref = np.max(np.abs(b), axis=0)
        assert float(np.max(np.max(np.abs(a - b), axis=0) / ref)) < JIT_REL_TOL, name


@pytest.mark.slow
@pytest.mark.parametrize("method", ["rls", "kalman", "prefiltered", "gradient"])
def test_throughput_benchmark_runs(method):
    """A benchmark, not a test of speed: only checks that it measures something."""
    assert throughput(method, n_samples=20000, n_params=8, jit=False) > 0.0
