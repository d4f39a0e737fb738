"""Prediction-error method (ARMAX, OE, BJ, general polynomial) against known plants."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.pem import estimator as pem
from sysdiag.identify.pem.estimator import fit_pem
from sysdiag.identify.pem.predictor import (
    combine,
    dense_jacobian,
    gradient_signals,
    stabilize_poly,
    triangularize,
)
from sysdiag.identify.pem.start import arx
from sysdiag.model.predictor import one_step_errors
from sysdiag.model.types import PolyBlock, PolyOrders
from sysdiag.plants.simulate import simulate
from sysdiag.signals.generate import generate

# --- case 1: the nozzle (SDOF, 500 Hz, 20 s, white force, 30 dB white output noise) ---------
M_TRUE, K_TRUE, C_TRUE, TS_NOZZLE = 2.0, 6000.0, 5.0, 0.002
NOZZLE = {"type": "sdof", "m": M_TRUE, "k": K_TRUE, "c": C_TRUE, "output": "displacement"}
NOZZLE_SAMPLES = 10_000
NOZZLE_SNR_DB = 30.0
NOZZLE_SEEDS = range(20)
#: OE(2,2,1) is the true structure: m, k and c each within 0.5 % for every seed.
PHYS_REL_TOL = 0.005
#: Plain ARX(2,2,1) must be off by more than this for some parameter (it is biased here).
ARX_BIAS_MIN = 0.10

# --- case 2: twin rotor (eq. 11), ARMAX noise C = 1 + 0.5 q^-1 at 20 dB, N = 300 -----------
TRMS_A = [1.0, -3.0077, 3.5001, -1.8096, 0.3407]
TRMS_B = [0.0097, -0.0086, 0.006, 0.0284]
TRMS_C = [1.0, 0.5]
TS_TRMS = 0.2
TRMS = {"type": "polynomial", "ts": TS_TRMS, "A": TRMS_A, "B": TRMS_B, "C": TRMS_C, "nk": 1}
TRMS_SAMPLES = 300
TRMS_SEEDS = range(20)
POLE_ABS_TOL = 0.005
MODE_FREQ_REL_TOL = 0.01
C_ABS_TOL = 0.15
#: Cramer-Rao (reported) spreads at N = 300, from the model covariance averaged over seeds:
#: |dz| of the pole ~0.0013, mode frequency ~0.21 %, c ~0.051 (= sqrt((1 - c^2)/N)). The C
#: bound is ~2.9 sigma: about 1.5 % of arbitrary seeds miss it (3 of 200 checked).
C_SIGMA_MAX = 0.06

# --- case 4: Box-Jenkins plant ----------------------------------------------------------------
BJ_PLANT = {
    "type": "polynomial",
    "ts": 1.0,
    "B": [0.5, 0.3],
    "F": [1.0, -1.2, 0.5],
    "C": [1.0, 0.6],
    "D": [1.0, -0.8],
    "nk": 1,
}
BJ_TRUE = np.array([0.5, 0.3, 0.6, -0.8, -1.2, 0.5])  # b0 b1 c1 d1 f1 f2
BJ_SAMPLES = 5000
BJ_SEEDS = range(5)
#: Estimates within this many reported standard errors (calibrated in test_pem_calibration).
N_SIGMA = 4.5
#: Exact gradient against central finite differences.
GRAD_REL_TOL = 1e-6
FD_STEP = 1e-6
#: R^T R of the chunked QR against J^T J of the dense Jacobian.
QR_REL_TOL = 1e-10
#: Initialiser least squares (structured moments) against dense numpy least squares.
INIT_LS_REL_TOL = 1e-8


def nozzle_data(seed: int, n: int = NOZZLE_SAMPLES) -> IOData:
    """White Gaussian force, displacement with white output noise at 30 dB SNR."""
    u = np.random.default_rng(seed).standard_normal(n)
    sim = simulate(NOZZLE, u, TS_NOZZLE, noise={"snr_db": NOZZLE_SNR_DB}, seed=seed + 1000)
    return IOData(u, sim.y, TS_NOZZLE)


def physical(b: np.ndarray, f: np.ndarray) -> np.ndarray:
    """(m, k, c) from a discrete B/F: continuous poles s = log(z)/ts, DC gain 1/k."""
    z = np.roots(f).astype(complex)
    s = np.log(z) / TS_NOZZLE
    s = s[np.argmax(s.imag)]
    wn, zeta = abs(s), -s.real / abs(s)
    k = np.sum(f) / np.sum(b)
    m = k / wn**2
    return np.array([m, k, 2.0 * zeta * np.sqrt(k * m)])


def arx_221(d: IOData) -> tuple[np.ndarray, np.ndarray]:
    """Plain least-squares ARX(2,2,1) (independent of the package's ARX estimator)."""
    y, u = d.y[:, 0], d.u[:, 0]
    phi = np.column_stack([-y[1:-1], -y[:-2], u[1:-1], u[:-2]])
    th = np.linalg.lstsq(phi, y[2:], rcond=None)[0]
    return th[2:], np.concatenate([[1.0], th[:2]])


def trms_data(seed: int) -> IOData:
    u = generate({"type": "prbs", "amplitude": 1.0}, TS_TRMS, TRMS_SAMPLES * TS_TRMS, seed=seed)
    sim = simulate(TRMS, u, TS_TRMS, noise={"snr_db": 20, "use_model": True}, seed=seed + 100)
    return IOData(u, sim.y, TS_TRMS)


def test_nozzle_oe_recovers_mass_stiffness_damping():
    truth = np.array([M_TRUE, K_TRUE, C_TRUE])
    cfg = IdentifyConfig(structure="oe", nb=2, nf=2, nk=1)
    pem_err, arx_err = [], []
    for seed in NOZZLE_SEEDS:
        d = nozzle_data(seed)
        model = fit_pem(d, cfg)
        blk = model.poly[0]
        assert model.info["converged"], model.info
        pem_err.append(np.abs(physical(blk.B[0], blk.F[0]) / truth - 1.0))
        arx_err.append(np.abs(physical(*arx_221(d)) / truth - 1.0))
    pem_worst, arx_worst = np.max(pem_err, axis=0), np.max(arx_err, axis=0)
    report = f"worst |rel err| (m, k, c): OE {pem_worst}, ARX(2,2,1) {arx_worst}"
    assert np.all(pem_worst < PHYS_REL_TOL), report
    assert np.max(arx_worst) > ARX_BIAS_MIN, report


def test_nozzle_model_contents():
    d = nozzle_data(0)
    model = fit_pem(d, IdentifyConfig(structure="oe", nb=2, nf=2, nk=1))
    blk = model.poly[0]
    assert model.structure == "oe"
    assert np.array_equal(blk.A, [1.0]) and np.array_equal(blk.C, [1.0])
    assert np.array_equal(blk.D, [1.0]) and blk.nk == [1]
    assert model.parameter_names() == ["b1_0", "b1_1", "f1_1", "f1_2"]
    assert model.covariance.shape == (4, 4)
    info = model.info
    assert info["method"] == "pem" and info["init"] == "smb"
    assert len(info["loss_history"]) == info["iterations"] + 1
    fit = model.fit
    assert fit["fit_percent_basis"] == "simulation"
    assert fit["fit_percent"] == fit["fit_percent_simulation"]
    # OE: the one-step predictor is the simulation
    assert fit["fit_percent_prediction"][0] == pytest.approx(fit["fit_percent_simulation"][0])
    # 30 dB SNR: NRMSE fit about 100 (1 - 10^(-30/20)) = 96.8 %
    assert fit["fit_percent"][0] == pytest.approx(100 * (1 - 10 ** (-NOZZLE_SNR_DB / 20)), abs=0.5)
    noise_std = np.std(d.y) / 10 ** (NOZZLE_SNR_DB / 20)
    assert np.sqrt(model.noise_variance[0]) == pytest.approx(noise_std, rel=0.05)


def test_twin_rotor_armax_pole_pair_and_noise():
    roots = np.roots(TRMS_A)
    p_true = roots[np.argmax(roots.imag)]
    f_true = abs(np.log(p_true)) / (2 * np.pi * TS_TRMS)
    cfg = IdentifyConfig(structure="armax", na=4, nb=4, nc=1, nk=1)
    pole_err, freq_err, c_err, c_sigma = [], [], [], []
    for seed in TRMS_SEEDS:
        model = fit_pem(trms_data(seed), cfg)
        blk = model.poly[0]
        z = np.roots(blk.A)
        p = z[np.argmin(np.abs(z - p_true))]
        pole_err.append(abs(p - p_true))
        freq_err.append(abs(abs(np.log(p)) / (2 * np.pi * TS_TRMS) / f_true - 1.0))
        c_err.append(abs(blk.C[1] - TRMS_C[1]))
        c_sigma.append(model.standard_errors()[-1])
        assert model.info["init"] == "hannan_rissanen"
    report = (
        f"worst: pole {max(pole_err):.4f}, mode frequency {max(freq_err):.4%}, "
        f"c {max(c_err):.3f} (mean reported std of c {np.mean(c_sigma):.3f})"
    )
    assert max(pole_err) < POLE_ABS_TOL, report
    assert max(freq_err) < MODE_FREQ_REL_TOL, report
    assert max(c_err) < C_ABS_TOL, report
    assert np.mean(c_sigma) < C_SIGMA_MAX, report


def bj_data(seed: int) -> IOData:
    u = np.random.default_rng(seed).standard_normal(BJ_SAMPLES)
    sim = simulate(BJ_PLANT, u, 1.0, noise={"snr_db": 10, "use_model": True}, seed=seed + 50)
    return IOData(u, sim.y, 1.0)


def test_bj_recovers_transfer_and_noise_model():
    cfg = IdentifyConfig(structure="bj", nb=2, nc=1, nd=1, nf=2, nk=1)
    for seed in BJ_SEEDS:
        model = fit_pem(bj_data(seed), cfg)
        dev = np.abs(model.parameter_vector() - BJ_TRUE) / model.standard_errors()
        assert np.all(dev < N_SIGMA), (seed, model.parameter_vector(), dev)
        assert model.info["converged"] and model.info["init"] == "sriv"
        assert model.fit["fit_percent_basis"] == "prediction"


GRADIENT_CASES = [
    PolyOrders(0, (2,), 1, 1, (2,), (1,)),  # BJ
    PolyOrders(4, (4,), 1, 0, (0,), (1,)),  # ARMAX (start-up correction through 1/C)
    PolyOrders(0, (2,), 0, 0, (2,), (0,)),  # OE, direct feed-through
    PolyOrders(2, (2, 3), 2, 2, (2, 1), (1, 3)),  # general, two inputs
]


@pytest.mark.parametrize("orders", GRADIENT_CASES)
def test_exact_gradient_matches_finite_differences(orders):
    rng = np.random.default_rng(7)
    n = 500
    u = rng.standard_normal((orders.n_inputs, n))
    y = rng.standard_normal(n)
    theta = 0.3 * rng.standard_normal(orders.n_params)
    p = PolyBlock.from_parameters(theta, orders)
    for poly in (p.C, p.D, *p.F):  # keep the random point inside the stability region
        assert stabilize_poly(poly)[1] is False
    e, ws, v = one_step_errors(p, u, y)
    jac = dense_jacobian(gradient_signals(p, u, y, e, ws, v), n)
    n0 = orders.n_start

    def err(th):
        return one_step_errors(PolyBlock.from_parameters(th, orders), u, y)[0][n0:]

    step = np.eye(theta.size) * FD_STEP
    fd = np.column_stack([(err(theta + h) - err(theta - h)) / (2 * FD_STEP) for h in step])
    rel = np.max(np.abs(jac - fd)) / np.max(np.abs(fd))
    assert rel < GRAD_REL_TOL


def test_chunked_qr_matches_dense_normal_matrix():
    orders = GRADIENT_CASES[3]
    rng = np.random.default_rng(8)
    n = 3000
    u, y = rng.standard_normal((2, n)), rng.standard_normal(n)
    p = PolyBlock.from_parameters(0.3 * rng.standard_normal(orders.n_params), orders)
    e, ws, v = one_step_errors(p, u, y)
    parts = gradient_signals(p, u, y, e, ws, v)
    jac = dense_jacobian(parts, n)
    r, qte = combine(triangularize(parts, e, chunk=700), parts.columns)
    scale = np.max(np.abs(jac.T @ jac))
    assert np.max(np.abs(r.T @ r - jac.T @ jac)) < QR_REL_TOL * scale
    assert np.max(np.abs(r.T @ qte - jac.T @ e[orders.n_start :])) < QR_REL_TOL * scale


def test_initialiser_least_squares_matches_dense():
    rng = np.random.default_rng(12)
    na, nb, nk = 3, (2, 4), (1, 3)
    records, rows, targets = [], [], []
    for n in (400, 700):
        u, y = rng.standard_normal((2, n)), rng.standard_normal(n)
        records.append((u, y))
        start = max(na, max(k + m - 1 for m, k in zip(nb, nk, strict=True)))
        t = np.arange(start, n)
        cols = [-y[t - k] for k in range(1, na + 1)]
        cols += [u[j][t - k] for j in range(2) for k in range(nk[j], nk[j] + nb[j])]
        rows.append(np.column_stack(cols))
        targets.append(y[start:])
    dense = np.linalg.lstsq(np.vstack(rows), np.concatenate(targets), rcond=None)[0]
    a, bs = arx(records, na, nb, nk)
    ours = np.concatenate([a[1:], *bs])
    assert np.max(np.abs(ours - dense)) < INIT_LS_REL_TOL * np.max(np.abs(dense))


def test_miso_multi_experiment_armax():
    plant = {
        "type": "polynomial",
        "ts": 1.0,
        "A": [1.0, -1.5, 0.7],
        "B": [[1.0, 0.5], [0.3]],
        "C": [1.0, -0.3, 0.2],
        "nk": [1, 2],
    }
    truth = np.array([-1.5, 0.7, 1.0, 0.5, 0.3, -0.3, 0.2])
    recs = []
    for seed in range(3):
        u = np.random.default_rng(seed).standard_normal((1000, 2))
        sim = simulate(plant, u, 1.0, noise={"snr_db": 5, "use_model": True}, seed=seed + 9)
        recs.append(IOData(u, sim.y, 1.0))
    for init in ("auto", "smb", "iv", "arx"):
        cfg = IdentifyConfig(structure="armax", na=2, nb=[2, 1], nc=2, nk=[1, 2], init=init)
        model = fit_pem(recs, cfg)
        dev = np.abs(model.parameter_vector() - truth) / model.standard_errors()
        assert np.all(dev < N_SIGMA), (init, model.parameter_vector())
        assert model.info["n_records"] == 3 and model.fit["n_samples"] == 3 * (1000 - 2)


def test_miso_oe_and_general_model():
    rng = np.random.default_rng(11)
    u = rng.standard_normal((5000, 2))
    plant = {
        "type": "polynomial",
        "ts": 1.0,
        "B": [[0.5, 0.3], [1.0]],
        "F": [[1.0, -1.2, 0.5], [1.0, -0.7]],
        "nk": [1, 2],
    }
    sim = simulate(plant, u, 1.0, noise={"snr_db": 20}, seed=3)
    cfg = IdentifyConfig(structure="oe", nb=[2, 1], nf=[2, 1], nk=[1, 2])
    model = fit_pem(IOData(u, sim.y, 1.0), cfg)
    truth = np.array([0.5, 0.3, 1.0, -1.2, 0.5, -0.7])
    assert np.all(np.abs(model.parameter_vector() - truth) < N_SIGMA * model.standard_errors())

    general = {
        "type": "polynomial",
        "ts": 1.0,
        "A": [1.0, -0.5],
        "B": [1.0, 0.5],
        "F": [1.0, -0.8],
        "C": [1.0, 0.4],
        "D": [1.0, -0.6],
        "nk": 1,
    }
    u = rng.standard_normal(20000)
    sim = simulate(general, u, 1.0, noise={"snr_db": 10, "use_model": True}, seed=9)
    cfg = IdentifyConfig(structure="poly", na=1, nb=2, nc=1, nd=1, nf=1, nk=1)
    model = fit_pem(IOData(u, sim.y, 1.0), cfg)
    truth = np.array([-0.5, 1.0, 0.5, 0.4, -0.6, -0.8])  # a1 b0 b1 c1 d1 f1
    assert model.info["init"] == "sriv_split"
    assert np.all(np.abs(model.parameter_vector() - truth) < N_SIGMA * model.standard_errors())


def test_two_outputs_estimated_separately():
    plant = {
        "type": "polynomial",
        "ts": 1.0,
        "outputs": [
            {"A": [1.0, -0.7], "B": [1.0], "C": [1.0, 0.5]},
            {"A": [1.0, -0.2], "B": [0.5], "C": [1.0, -0.5]},
        ],
    }
    u = np.random.default_rng(4).standard_normal(3000)
    sim = simulate(plant, u, 1.0, noise={"snr_db": 10, "use_model": True}, seed=9)
    calls = []
    cfg = IdentifyConfig(structure="armax", na=1, nb=1, nc=1, nk=1)
    model = fit_pem(IOData(u, sim.y, 1.0), cfg, progress=lambda i, n: calls.append((i, n)))
    truth = np.array([-0.7, 1.0, 0.5, -0.2, 0.5, -0.5])
    assert model.parameter_names()[:2] == ["y1.a1", "y1.b1_0"]
    assert np.all(np.abs(model.parameter_vector() - truth) < N_SIGMA * model.standard_errors())
    assert model.covariance.shape == (6, 6) and np.all(model.covariance[:3, 3:] == 0)
    assert len(model.noise_variance) == 2 and len(model.info["per_output"]) == 2
    per = model.info["per_output"]
    assert len(calls) == sum(p["iterations"] for p in per)
    assert all(n == cfg.max_iter for _, n in calls)


def test_slow_convergence_is_reported_not_raised():
    cfg = IdentifyConfig(structure="oe", nb=2, nf=2, nk=1, init="arx", max_iter=2)
    model = fit_pem(nozzle_data(3), cfg)
    info = model.info
    assert info["converged"] is False and info["iterations"] == 2
    assert "max_iter" in info["warnings"][0]
    assert info["loss_history"][-1] < info["loss_history"][0]


def test_nan_data_raises_estimation_error():
    d = nozzle_data(0, n=2000)
    d.y[100, 0] = np.nan
    with pytest.raises(EstimationError, match="NaN"):
        fit_pem(d, IdentifyConfig(structure="oe", nb=2, nf=2, nk=1))


def test_unexcited_input_is_singular():
    y = np.random.default_rng(0).standard_normal(2000)
    with pytest.raises(EstimationError, match="singular") as exc:
        fit_pem(IOData(np.zeros(2000), y, 1.0), IdentifyConfig(structure="oe", nb=2, nf=2))
    assert exc.value.exit_code == 3 and "b1_0" in exc.value.message


def test_no_decrease_from_start_raises(monkeypatch):
    real = pem._damped_step
    monkeypatch.setattr(pem, "_damped_step", lambda *a: -real(*a))  # always uphill
    with pytest.raises(EstimationError, match="no decrease"):
        fit_pem(bj_data(0), IdentifyConfig(structure="bj", nb=2, nc=1, nd=1, nf=2, init="arx"))


def test_stall_after_progress_is_a_warning(monkeypatch):
    real, calls = pem._damped_step, []

    def first_then_uphill(*a):
        calls.append(1)
        return real(*a) if len(calls) == 1 else -real(*a)

    monkeypatch.setattr(pem, "_damped_step", first_then_uphill)
    cfg = IdentifyConfig(structure="bj", nb=2, nc=1, nd=1, nf=2, init="arx")
    model = fit_pem(bj_data(0), cfg)
    assert model.info["converged"] is False and model.info["iterations"] == 1
    assert "stalled" in model.info["warnings"][0]


def test_too_few_samples():
    with pytest.raises(EstimationError, match="usable samples"):
        fit_pem(nozzle_data(0, n=8), IdentifyConfig(structure="armax", na=4, nb=4, nc=1))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"structure": "armax", "na": 2, "nb": 2}, "needs the orders nc"),
        ({"structure": "oe", "nb": 2, "nf": 2, "na": 1}, "has no na"),
        ({"structure": "bj", "nb": [2, 2], "nc": 1, "nd": 1, "nf": 2}, "entries"),
        ({"structure": "arx", "na": 2, "nb": 2}, "not a PEM structure"),
        ({"structure": "oe", "nb": 0, "nf": 2}, "nb = 0"),
    ],
)
def test_config_errors(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        fit_pem(nozzle_data(0, n=500), IdentifyConfig(**kwargs))


def test_core_is_silent_and_free_of_cli_libraries(capsys):
    fit_pem(trms_data(0), IdentifyConfig(structure="armax", na=4, nb=4, nc=1))
    assert capsys.readouterr() == ("", "")
    code = (
        "import sys, sysdiag.identify.pem.estimator; "
        "print(sorted({'click', 'rich'} & set(sys.modules)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
