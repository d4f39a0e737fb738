"""Subspace identification (MOESP, N4SID) against known truths: SLICOT on the DaISy dryer, a
simulated MIMO plant, a direct QR of the full Hankel matrix, and the documented errors."""

from __future__ import annotations

import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from scipy import linalg
from threadpoolctl import threadpool_limits

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError, InputDataError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.subspace.estimators import fit_subspace
from sysdiag.identify.subspace.hankel import hankel_matrix, r_factor
from sysdiag.model.statespace import simulate_discrete_ss

DRYER = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "daisy_dryer"
SLICOT = DRYER / "slicot_reference"
DRYER_TS = 0.08

# SLICOT prints 4 decimals: half a unit of the last digit plus a margin for the QR-vs-Cholesky
# compression (SLICOT's example uses ALG = 'C').
SLICOT_SV_ABS_TOL = 6e-5
# The brief's tolerance on eig(A) against IB01BD; MOESP agrees to ~1e-4, N4SID to ~4e-3.
SLICOT_EIG_TOL = 0.02
# |G| and |H| of our model against the full IB01BD model (B, D by its N4SID step), over the band.
SLICOT_FRF_DB_TOL = 1.0
DRYER_FIT_PERCENT_MIN = 90.0

MIMO_N = 5000
MIMO_SEED = 5  # plant seed: no channel has a transmission zero close to the unit circle
MIMO_NOISE_SEED = 7
MIMO_PROCESS_STD = 0.1
MIMO_MEASUREMENT_STD = 0.1
MIMO_POLES = (0.9 * np.exp(0.4j), 0.7 * np.exp(1.3j))
MIMO_EIG_TOL = 0.02
MIMO_BLOCK_ROWS = 18  # the default for 5000 samples: ceil(2 ln 5000)
MIMO_FRF_DB_TOL = 1.0
INNOVATION_REL_TOL = 0.05
N_FREQ = 256
SINE_NOISE_STD = 0.01
SINE_POLE_TOL = 0.01

CHUNK_REL_TOL = 1e-10
MEMORY_N = 200_000
R_FACTOR_PEAK_MB = 10.0
FIT_PEAK_MB = 50.0
NOISE_FREE_EIG_TOL = 1e-8
BIG_N = 1_000_000
BIG_PEAK_MB = 300.0
BIG_SECONDS = 60.0


# --- helpers -------------------------------------------------------------------------------


def _read_res_block(path: Path, title: str) -> list[list[float]]:
    """The rows of numbers printed under `title` in a SLICOT .res file."""
    lines = path.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if title in line) + 1
    rows = []
    for line in lines[start:]:
        if not line.strip():
            break
        try:
            rows.append([float(v) for v in line.split()])
        except ValueError:
            break
    return rows


def _res_matrix(path: Path, title: str) -> np.ndarray:
    return np.array(_read_res_block(path, title))


def _dryer() -> tuple[IOData, dict]:
    if not (DRYER / "dryer.dat").exists() or not SLICOT.exists():
        pytest.skip(f"dryer data not found under {DRYER}")
    raw = np.loadtxt(DRYER / "dryer.dat")
    fields = (SLICOT / "IB01AD.dat").read_text().splitlines()[1].split()
    settings = {"nobr": int(fields[0]), "meth": fields[7], "tol": float(fields[6])}
    return IOData(raw[:, :1], raw[:, 1:2], DRYER_TS), settings


def _frf(a, b, c, d, n_freq: int = N_FREQ) -> np.ndarray:
    """``C (zI - A)^-1 B + D`` on ``z = exp(j w)``, ``w`` in [0, pi]: shape (n_freq, ny, nu)."""
    w = np.linspace(0.0, np.pi, n_freq)
    eye = np.eye(a.shape[0])
    return np.array([c @ np.linalg.solve(np.exp(1j * x) * eye - a, b) + d for x in w])


def _db_error(g, g_ref) -> float:
    return float(np.max(np.abs(20 * np.log10(np.abs(g) / np.abs(g_ref)))))


def _max_eig_distance(found, truth) -> float:
    """Largest distance from a true eigenvalue to the nearest estimated one (sizes equal)."""
    found, truth = np.asarray(found), np.asarray(truth)
    assert found.size == truth.size
    return float(max(np.min(np.abs(found - t)) for t in truth))


def _mimo_plant():
    rng = np.random.default_rng(MIMO_SEED)
    a_modal = np.zeros((4, 4))
    for k, p in enumerate(MIMO_POLES):
        a_modal[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = [[p.real, p.imag], [-p.imag, p.real]]
    t = rng.normal(size=(4, 4)) + 2 * np.eye(4)
    a = t @ a_modal @ np.linalg.inv(t)
    return a, rng.normal(size=(4, 2)), rng.normal(size=(2, 4)), np.zeros((2, 2))


def _mimo_data(n: int = MIMO_N):
    """Process noise on every state, white measurement noise, white Gaussian inputs."""
    a, b, c, d = _mimo_plant()
    rng = np.random.default_rng(MIMO_NOISE_SEED)
    u = rng.normal(size=(n, 2))
    w = MIMO_PROCESS_STD * rng.normal(size=(n, 4))
    v = MIMO_MEASUREMENT_STD * rng.normal(size=(n, 2))
    bw = np.hstack([b, np.eye(4)])
    dw = np.hstack([d, np.zeros((2, 4))])
    y = simulate_discrete_ss(a, bw, c, dw, np.hstack([u, w]))[0] + v
    return u, y, (a, b, c, d)


def _siso_data(n: int, noise_std: float = 0.1, seed: int = 0):
    """A 4th-order SISO plant (poles 0.943 e^{+-j0.32}, 0.775 e^{+-j0.87})."""
    a = np.array([[1.6, -0.89, 0, 0], [1, 0, 0, 0], [0, 0, 0.5, -0.6], [0, 0, 1, 0]])
    b, c = np.array([[1.0], [0], [1], [0]]), np.array([[0.5, 0.3, 0.2, 0.4]])
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n, 1))
    y = simulate_discrete_ss(a, b, c, np.zeros((1, 1)), u)[0]
    return u, y + noise_std * rng.normal(size=(n, 1)), a


# --- 1. the DaISy dryer against SLICOT IB01AD / IB01BD ------------------------------------


def test_dryer_moesp_matches_slicot_order_singular_values_and_poles():
    data, settings = _dryer()
    assert settings["meth"] == "M" and settings["tol"] < 0  # MOESP, largest-gap order rule
    model = fit_subspace(
        data, IdentifyConfig(bootstrap=0, structure="moesp", block_rows=settings["nobr"])
    )
    sv_ref = np.concatenate(_read_res_block(SLICOT / "IB01AD.res", "singular values"))
    a_ref = _res_matrix(SLICOT / "IB01BD.res", "state matrix A")
    assert model.structure == "ss" and model.info["method"] == "moesp"
    assert model.info["order"] == 4 and model.ss.A.shape == (4, 4)
    assert model.info["block_rows"] == 15
    sv = np.array(model.info["singular_values"])
    assert sv.shape == sv_ref.shape == (15,)
    np.testing.assert_allclose(sv, sv_ref, rtol=0, atol=SLICOT_SV_ABS_TOL)
    eig = np.linalg.eigvals(model.ss.A)
    assert _max_eig_distance(eig, np.linalg.eigvals(a_ref)) < SLICOT_EIG_TOL
    published = [0.4758 + 0.2001j, 0.4758 - 0.2001j, 0.7455, 0.9611]
    assert _max_eig_distance(eig, published) < SLICOT_EIG_TOL


def test_dryer_n4sid_order_and_poles():
    data, settings = _dryer()
    model = fit_subspace(
        data, IdentifyConfig(bootstrap=0, structure="n4sid", block_rows=settings["nobr"])
    )
    a_ref = _res_matrix(SLICOT / "IB01BD.res", "state matrix A")
    assert model.info["method"] == "n4sid" and model.info["order"] == 4
    assert _max_eig_distance(np.linalg.eigvals(model.ss.A), np.linalg.eigvals(a_ref)) < (
        SLICOT_EIG_TOL
    )


@pytest.mark.parametrize("method", ["moesp", "n4sid"])
def test_dryer_input_and_noise_response_match_slicot_model(method):
    data, settings = _dryer()
    model = fit_subspace(
        data, IdentifyConfig(bootstrap=0, structure=method, block_rows=settings["nobr"])
    )
    res = SLICOT / "IB01BD.res"
    a, c = _res_matrix(res, "state matrix A"), _res_matrix(res, "output matrix C")
    b, d = _res_matrix(res, "input matrix B"), _res_matrix(res, "input-output matrix D")
    k = _res_matrix(res, "Kalman gain matrix K")
    ss = model.ss
    assert _db_error(_frf(ss.A, ss.B, ss.C, ss.D), _frf(a, b, c, d)) < SLICOT_FRF_DB_TOL
    eye = np.eye(1)
    noise_ours, noise_ref = _frf(ss.A, ss.K, ss.C, eye), _frf(a, k, c, eye)
    assert _db_error(noise_ours, noise_ref) < SLICOT_FRF_DB_TOL
    assert model.info["kalman_gain"] == "riccati" and model.info["warnings"] == []
    assert model.fit["fit_percent_prediction"][0] > DRYER_FIT_PERCENT_MIN
    assert model.fit["fit_percent"] == model.fit["fit_percent_prediction"]


# --- 2. a known 4th-order 2x2 plant with process and measurement noise --------------------


@pytest.mark.parametrize("method", ["moesp", "n4sid"])
def test_mimo_plant_poles_frf_order_and_innovations(method):
    u, y, (a, b, c, d) = _mimo_data()
    model = fit_subspace(IOData(u, y, 1.0), IdentifyConfig(structure=method))
    assert model.info["order"] == 4 and model.info["block_rows"] == MIMO_BLOCK_ROWS
    truth = np.linalg.eigvals(a)
    assert _max_eig_distance(np.linalg.eigvals(model.ss.A), truth) < MIMO_EIG_TOL
    ss = model.ss
    assert _db_error(_frf(ss.A, ss.B, ss.C, ss.D), _frf(a, b, c, d)) < MIMO_FRF_DB_TOL
    # the innovation covariance of the true steady-state Kalman filter
    q, r = MIMO_PROCESS_STD**2 * np.eye(4), MIMO_MEASUREMENT_STD**2 * np.eye(2)
    p = linalg.solve_discrete_are(a.T, c.T, q, r)
    innovation = c @ p @ c.T + r
    np.testing.assert_allclose(model.noise_variance, innovation, rtol=INNOVATION_REL_TOL)
    assert model.fit["n_params"] == 4 * (2 * 2 + 2) + 2 * 2
    assert model.covariance.shape == (44, 44)  # the bootstrap covariance (issue 14, item 6)
    assert len(model.info["singular_values"]) == 2 * MIMO_BLOCK_ROWS


def test_mimo_two_experiments_recover_the_plant():
    u, y, (a, _, _, _) = _mimo_data()
    half = MIMO_N // 2
    records = [IOData(u[:half], y[:half], 1.0), IOData(u[half:], y[half:], 1.0)]
    model = fit_subspace(records, IdentifyConfig(bootstrap=0, structure="n4sid"))
    assert model.info["order"] == 4 and model.info["n_records"] == 2
    assert model.info["n_hankel_columns"] == 2 * (half - 2 * MIMO_BLOCK_ROWS + 1)
    assert _max_eig_distance(np.linalg.eigvals(model.ss.A), np.linalg.eigvals(a)) < MIMO_EIG_TOL


def test_noise_free_data_give_the_exact_poles_and_k_zero_with_a_warning():
    u, y, a = _siso_data(2000, noise_std=0.0)
    model = fit_subspace(
        IOData(u, y, 1.0), IdentifyConfig(bootstrap=0, structure="moesp", block_rows=8)
    )
    assert model.info["order"] == 4
    eig = np.linalg.eigvals(model.ss.A)
    assert _max_eig_distance(eig, np.linalg.eigvals(a)) < NOISE_FREE_EIG_TOL
    assert model.info["kalman_gain"] != "riccati"
    assert np.all(model.ss.K == 0) and model.info["warnings"]


def test_poorly_exciting_input_is_reported():
    n, pole = 2000, 0.9
    u = np.sin(0.3 * np.arange(n))[:, None]  # persistently exciting of order 2 only
    y = simulate_discrete_ss(np.array([[pole]]), np.ones((1, 1)), np.ones((1, 1)), 0 * u[:1], u)[0]
    y += SINE_NOISE_STD * np.random.default_rng(0).normal(size=(n, 1))
    model = fit_subspace(
        IOData(u, y, 1.0), IdentifyConfig(bootstrap=0, structure="moesp", block_rows=10)
    )
    assert any("not persistently exciting" in w for w in model.info["warnings"])
    assert model.info["order"] == 1
    assert abs(model.ss.A[0, 0] - pole) < SINE_POLE_TOL


# --- 3. compression: chunks vs. one QR, memory ----------------------------------------------


def test_chunked_r_factor_equals_direct_qr():
    rng = np.random.default_rng(3)
    records = [(rng.normal(size=(n, 2)), rng.normal(size=(n, 2))) for n in (400, 157)]
    s = 4
    h = hankel_matrix(records, s)
    r_direct = np.linalg.qr(h, mode="r")
    r_direct *= np.sign(np.diag(r_direct))[:, None]
    scale = np.abs(r_direct).max()
    for chunk in (1, 37, 10_000):
        r, n_columns = r_factor(records, s, chunk_columns=chunk)
        assert n_columns == h.shape[0] == (400 - 7) + (157 - 7)
        assert np.max(np.abs(r - r_direct)) <= CHUNK_REL_TOL * scale
        sv = np.linalg.svd(r, compute_uv=False)
        sv_direct = np.linalg.svd(h, compute_uv=False)
        np.testing.assert_allclose(sv, sv_direct, rtol=CHUNK_REL_TOL)


def test_hankel_layout_is_uf_up_yp_yf():
    u = np.arange(10.0)[:, None]
    y = 100 + np.arange(10.0)[:, None]
    h = hankel_matrix([(u, y)], 2)  # columns: u(t+2) u(t+3) | u(t) u(t+1) | y(t) y(t+1) | ...
    np.testing.assert_array_equal(h[0], [2, 3, 0, 1, 100, 101, 102, 103])
    np.testing.assert_array_equal(h[-1], [8, 9, 6, 7, 106, 107, 108, 109])


def test_progress_reports_hankel_columns():
    u, y, _ = _siso_data(5000)
    calls = []
    fit_subspace(
        IOData(u, y, 1.0),
        IdentifyConfig(bootstrap=0, structure="moesp", block_rows=15, order=4),
        progress=lambda done, total: calls.append((done, total)),
    )
    assert calls and calls[-1] == (5000 - 29, 5000 - 29)
    assert all(a <= b for (a, _), (b, _) in zip(calls, calls[1:], strict=False))


def test_memory_does_not_grow_with_n_squared():
    u, y, _ = _siso_data(MEMORY_N)
    tracemalloc.start()
    try:
        with threadpool_limits(limits=1):  # a shared runner: no BLAS oversubscription
            r_factor([(u, y)], 15)
            r_peak = tracemalloc.get_traced_memory()[1] / 1e6
            tracemalloc.reset_peak()
            cfg = IdentifyConfig(bootstrap=0, structure="moesp", block_rows=15)
            model = fit_subspace(IOData(u, y, 1.0), cfg)
            fit_peak = tracemalloc.get_traced_memory()[1] / 1e6
    finally:
        tracemalloc.stop()
    assert model.info["order"] == 4
    assert r_peak < R_FACTOR_PEAK_MB  # the full Hankel matrix alone would be 96 MB
    assert fit_peak < FIT_PEAK_MB


@pytest.mark.slow
def test_one_million_samples_time_and_memory():
    u, y, a = _siso_data(BIG_N)
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        with threadpool_limits(limits=1):
            cfg = IdentifyConfig(bootstrap=0, structure="moesp", block_rows=15)
            model = fit_subspace(IOData(u, y, 1.0), cfg)
        peak = tracemalloc.get_traced_memory()[1] / 1e6
    finally:
        tracemalloc.stop()
    assert time.perf_counter() - t0 < BIG_SECONDS
    assert peak < BIG_PEAK_MB
    assert model.info["order"] == 4
    assert _max_eig_distance(np.linalg.eigvals(model.ss.A), np.linalg.eigvals(a)) < MIMO_EIG_TOL


# --- 4. errors --------------------------------------------------------------------------------


def test_too_few_samples_for_the_block_rows():
    u, y, _ = _siso_data(50)
    with pytest.raises(EstimationError) as err:
        fit_subspace(
            IOData(u, y, 1.0), IdentifyConfig(bootstrap=0, structure="moesp", block_rows=15)
        )
    msg = err.value.message
    assert "15 block rows" in msg and "N = 50" in msg and "21 Hankel columns" in msg
    assert "60 = 2 s (nu + ny)" in msg and "= 89" in msg
    assert err.value.exit_code == 3 and "at most 8 block rows" in err.value.hint


def test_order_larger_than_the_block_rows_allow():
    u, y, _ = _siso_data(2000)
    with pytest.raises(EstimationError) as err:
        fit_subspace(
            IOData(u, y, 1.0),
            IdentifyConfig(bootstrap=0, structure="n4sid", order=12, block_rows=10),
        )
    assert "order 12" in err.value.message and "ny (s - 1) = 9" in err.value.message
    assert "at least 13 block rows" in err.value.hint


def test_default_block_rows_follow_order_and_data_length():
    u, y, _ = _siso_data(2000)
    model = fit_subspace(
        IOData(u, y, 1.0), IdentifyConfig(bootstrap=0, structure="moesp", order=12)
    )
    assert model.info["block_rows"] == 16 and model.ss.A.shape == (12, 12)  # ceil(2 ln 2000)
    u, y, _ = _siso_data(40)  # at most floor(41 / 6) = 6 block rows
    model = fit_subspace(IOData(u, y, 1.0), IdentifyConfig(bootstrap=0, structure="moesp"))
    assert model.info["block_rows"] == 6


def test_bad_inputs():
    u, y, _ = _siso_data(500)
    with pytest.raises(ConfigError):
        fit_subspace(IOData(u, y, 1.0), IdentifyConfig(bootstrap=0, structure="arx"))
    y_nan = y.copy()
    y_nan[10] = np.nan
    with pytest.raises(InputDataError):
        fit_subspace(IOData(u, y_nan, 1.0), IdentifyConfig(bootstrap=0, structure="moesp"))
    with pytest.raises(EstimationError, match="singular values are zero"):
        fit_subspace(
            IOData(u, np.zeros_like(y), 1.0), IdentifyConfig(bootstrap=0, structure="moesp")
        )
