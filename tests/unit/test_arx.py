"""ARX least squares: agreement with lstsq, MIMO frequency responses, calibrated uncertainty and
the error messages."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError, InputDataError
from sysdiag.identify.arx import arx_triangle, fit_arx, fit_arx_block
from sysdiag.identify.config import STRUCTURES, IdentifyConfig
from sysdiag.identify.criteria import information_criteria, nrmse_fit
from sysdiag.identify.registry import ESTIMATORS, FitResult, fit
from sysdiag.identify.regressors import arx_regressor, max_lag, per_input
from sysdiag.plants.simulate import simulate

COEF_RTOL = 1e-10  # QR estimate against numpy.linalg.lstsq
COV_RTOL = 1e-8  # covariance against sigma^2 inv(Phi^T Phi)
FRF_TOL_DB = 0.5  # MIMO channel frequency responses against the truth
SE_RATIO_MIN, SE_RATIO_MAX = 0.8, 1.25  # mean reported std error / spread of the estimates

A2 = [1.0, -1.5, 0.7]
B2 = [1.0, 0.5]


def loop_regressor(records, na, nb, nk):
    """The ARX regressor written out sample by sample (independent of the package)."""
    rows, target = [], []
    n0 = max([na, *[k + b - 1 for b, k in zip(nb, nk, strict=True) if b > 0]])
    for y, u in records:
        for t in range(n0, len(y)):
            row = [-y[t - i] for i in range(1, na + 1)]
            for j in range(len(nb)):
                row += [u[t - k, j] for k in range(nk[j], nk[j] + nb[j])]
            rows.append(row)
            target.append(y[t])
    return np.array(rows), np.array(target)


def random_record(n, nu, seed):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((n, nu))
    y = signal.lfilter([0.0, 1.0, 0.3], [1.0, -0.9, 0.2], u.sum(axis=1))
    return y + 0.1 * rng.standard_normal(n), u


def rel_err(a, b):
    return np.max(np.abs(np.asarray(a) - b)) / np.max(np.abs(b))


@pytest.mark.parametrize(
    ("na", "nb", "nk", "n_records"),
    [(2, [2], [1], 1), (3, [1], [0], 1), (2, [2, 3], [1, 2], 1), (4, [1, 2], [3, 0], 3)],
)
def test_coefficients_equal_lstsq(na, nb, nk, n_records):
    recs = [random_record(400 + 37 * k, len(nb), seed=k) for k in range(n_records)]
    phi, y = loop_regressor(recs, na, nb, nk)
    expected = np.linalg.lstsq(phi, y, rcond=None)[0]
    datas = [IOData(u, yy, 0.1) for yy, u in recs]
    model = fit_arx(datas if n_records > 1 else datas[0], IdentifyConfig(na=na, nb=nb, nk=nk))
    assert rel_err(model.parameter_vector(), expected) < COEF_RTOL
    # covariance sigma^2 (Phi^T Phi)^-1 with sigma^2 = SSE / (N - d)
    res = y - phi @ expected
    sigma2 = res @ res / (len(y) - phi.shape[1])
    cov = sigma2 * np.linalg.inv(phi.T @ phi)
    assert rel_err(model.covariance, cov) < COV_RTOL
    assert model.noise_variance[0] == pytest.approx(sigma2, rel=COV_RTOL)
    crit = information_criteria(res, phi.shape[1])
    for key in ("loss", "aic", "aicc", "bic", "fpe", "n_samples"):
        assert model.fit[key] == pytest.approx(crit[key], rel=COV_RTOL)
    assert model.fit["fit_percent"][0] == pytest.approx(nrmse_fit(y, y - res)[0], rel=COV_RTOL)
    assert model.info["n_used"] == len(y)


def test_regressor_matches_loop_and_stacks_records():
    recs = [random_record(n, 2, seed=n) for n in (50, 8, 3, 61)]  # two records shorter than lag
    na, nb, nk = 3, [2, 4], [1, 2]
    phi, y = loop_regressor(recs, na, nb, nk)
    aug = arx_regressor(recs, na, nb, nk)
    assert max_lag(na, nb, nk) == 5
    assert aug.flags.f_contiguous
    np.testing.assert_array_equal(aug[:, :-1], phi)
    np.testing.assert_array_equal(aug[:, -1], y)


def test_streamed_triangle_small_blocks_equals_lstsq():
    recs = [random_record(3000, 2, seed=5), random_record(1234, 2, seed=6)]
    na, nb, nk = 2, [3, 2], [1, 1]
    phi, y = loop_regressor(recs, na, nb, nk)
    r_aug = arx_triangle(recs, na, nb, nk, max_lag(na, nb, nk), block_bytes=4096)
    theta = np.linalg.solve(r_aug[:-1, :-1], r_aug[:-1, -1])
    expected = np.linalg.lstsq(phi, y, rcond=None)[0]
    assert rel_err(theta, expected) < COEF_RTOL
    res = y - phi @ expected
    assert r_aug[-1, -1] ** 2 == pytest.approx(res @ res, rel=COV_RTOL)


def test_ridge_equals_augmented_lstsq():
    recs = [random_record(500, 1, seed=9)]
    ridge = 25.0
    phi, y = loop_regressor(recs, 2, [2], [1])
    d = phi.shape[1]
    big = np.vstack([phi, np.sqrt(ridge) * np.eye(d)])
    expected = np.linalg.lstsq(big, np.r_[y, np.zeros(d)], rcond=None)[0]
    fit = fit_arx_block(recs, 2, [2], [1], ridge=ridge)
    assert rel_err(fit.theta, expected) < COEF_RTOL
    unscaled = np.linalg.inv(phi.T @ phi + ridge * np.eye(d))
    assert rel_err(fit.unscaled_cov, unscaled) < COV_RTOL


def test_mimo_frequency_responses_match_truth():
    a = [[1.0, -1.2, 0.5], [1.0, -0.6, 0.2]]
    b = [[[1.0, 0.4], [0.5, -0.3]], [[0.3, 0.6], [1.0, 0.2]]]
    plant = {
        "type": "polynomial",
        "ts": 1.0,
        "outputs": [{"A": a[i], "B": b[i], "nk": [1, 1]} for i in range(2)],
    }
    u = np.random.default_rng(0).standard_normal((5000, 2))
    sim = simulate(plant, u, 1.0, noise={"snr_db": 30, "use_model": True}, seed=1)
    model = fit_arx(IOData(u, sim.y, 1.0), IdentifyConfig(na=2, nb=2, nk=1))
    w = np.linspace(0.01, 0.99, 200) * np.pi  # white inputs excite the whole band
    for i in range(2):
        for j in range(2):
            _, h_true = signal.freqz(np.r_[0.0, b[i][j]], a[i], worN=w)
            _, h_model = signal.freqz(*model.poly[i].transfer(j), worN=w)
            err_db = np.max(np.abs(20 * np.log10(np.abs(h_model) / np.abs(h_true))))
            assert err_db < FRF_TOL_DB, f"y{i + 1}/u{j + 1}: {err_db:.3f} dB"
    assert model.covariance.shape == (2 * 6, 2 * 6)
    assert len(model.parameter_names()) == 12


def test_standard_errors_are_calibrated():
    plant = {"type": "polynomial", "ts": 1.0, "A": A2, "B": B2, "nk": 1}
    cfg = IdentifyConfig(na=2, nb=2, nk=1)
    est, se = [], []
    for seed in range(100):
        u = np.random.default_rng(seed).standard_normal(1000)
        sim = simulate(plant, u, 1.0, noise={"std": 0.5, "use_model": True}, seed=10_000 + seed)
        model = fit_arx(IOData(u, sim.y, 1.0), cfg)
        est.append(model.parameter_vector())
        se.append(model.standard_errors())
    ratio = np.mean(se, axis=0) / np.std(est, axis=0, ddof=1)
    assert np.all((ratio > SE_RATIO_MIN) & (ratio < SE_RATIO_MAX)), ratio


def test_defaults_and_model_layout():
    y, u = random_record(300, 1, seed=2)
    model = fit_arx(IOData(u, y, 0.5), IdentifyConfig())
    blk = model.poly[0]
    assert blk.orders == {"na": 2, "nb": [2], "nc": 0, "nd": 0, "nf": [0], "nk": [1]}
    assert model.structure == "arx" and model.ts == 0.5
    assert model.info["first_sample"] == 2


def test_too_few_samples():
    y, u = random_record(10, 1, seed=3)
    with pytest.raises(EstimationError) as exc:
        fit_arx(IOData(u, y, 1.0), IdentifyConfig(na=4, nb=4, nk=1))
    msg = exc.value.message
    assert "8 parameters" in msg and "9 usable samples" in msg and "13 samples" in msg
    assert "6 usable" in msg
    assert exc.value.exit_code == 3


def test_constant_input_not_persistently_exciting():
    n = 500
    u = np.full(n, 2.0)
    y = signal.lfilter([0, 1.0], [1.0, -0.5], u) + 0.1 * np.random.default_rng(0).standard_normal(n)
    with pytest.raises(EstimationError) as exc:
        fit_arx(IOData(u, y, 1.0), IdentifyConfig(na=2, nb=3, nk=1))
    msg = exc.value.message
    assert "not persistently exciting of order 3" in msg
    assert "persistently exciting of order 1" in msg


def test_sinusoid_is_exciting_of_order_two_only():
    n, skip = 400, 200  # the transient from rest (0.5^t) is gone after `skip` samples
    u = np.sin(0.3 * np.arange(n + skip))
    y = signal.lfilter([0, 1.0], [1.0, -0.5], u)[skip:]  # noise free, steady state
    u = u[skip:]
    with pytest.raises(EstimationError) as exc:
        fit_arx(IOData(u, y, 1.0), IdentifyConfig(na=1, nb=2, nk=1))
    assert "order 2 only" in exc.value.message and "na + nb = 3" in exc.value.message


def test_missing_channels_and_bad_orders():
    n = 100
    with pytest.raises(InputDataError, match="no output channel"):
        fit_arx(IOData(np.ones((n, 1)), np.zeros((n, 0)), 1.0), IdentifyConfig())
    with pytest.raises(InputDataError, match="no input channel"):
        fit_arx(IOData(np.zeros((n, 0)), np.ones((n, 1)), 1.0), IdentifyConfig())
    y, u = random_record(n, 2, seed=4)
    with pytest.raises(ConfigError, match="3 entries but the data have 2 inputs"):
        fit_arx(IOData(u, y, 1.0), IdentifyConfig(nb=[1, 2, 3]))
    y[10] = np.nan
    with pytest.raises(InputDataError, match="NaN"):
        fit_arx(IOData(u, y, 1.0), IdentifyConfig())
    assert per_input(None, 2, 7, "nb") == [7, 7]


def test_records_that_differ_are_refused_by_number():
    y, u = random_record(200, 2, seed=5)
    first = IOData(u, y, 1.0)
    with pytest.raises(InputDataError, match=r"record 2: has 1 input\(s\) and 1 output\(s\)"):
        fit_arx([first, IOData(u[:, :1], y, 1.0)], IdentifyConfig())
    with pytest.raises(InputDataError, match="dataset 2: sample time 1.001 s differs from"):
        fit([first, IOData(u, y, 1.001)], IdentifyConfig())


def test_every_structure_has_an_estimator():
    assert set(ESTIMATORS) == set(STRUCTURES)
    y, u = random_record(300, 1, seed=6)
    result = fit(IOData(u, y, 1.0), IdentifyConfig(na=1, nb=1))
    assert isinstance(result, FitResult) and result.grid is None and result.trajectory is None
    assert result.model.info["data_sha256"]
    assert set(result.model.preprocessing["steps"]) == {"remove_mean"}  # the default
