"""Fused Gram kernels of ARX / IV / the order grid against the regressor-matrix computations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from sysdiag.data import IOData
from sysdiag.errors import InputDataError
from sysdiag.identify import kernels
from sysdiag.identify.arx import (
    GRAM_CONDITION_LIMIT,
    arx_factor,
    arx_qr_grid,
    arx_residuals,
    equation_errors,
    fit_arx,
    fit_arx_block,
)
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.criteria import nrmse_fit
from sysdiag.identify.iv import _iv_products
from sysdiag.identify.regressors import arx_columns, arx_gram, arx_regressor, max_lag

#: Same sums in another order: rounding only.
SUM_RTOL = 1e-12
#: Normal equations against QR on a well-conditioned regressor (issue 19's figure).
ESTIMATE_RTOL = 1e-10
#: Compiled against plain-Python kernels.
JIT_RTOL = 1e-12

needs_numba = pytest.mark.skipif(not kernels.numba_available(), reason="numba not installed")


def rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def arx_records(n: int, nu: int, seed: int, n_records: int = 1, noise: float = 0.1):
    """Records of a stable 2nd-order ARX plant driven by white inputs."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_records):
        u = rng.standard_normal((n, nu))
        x = sum(signal.lfilter([0.0, 1.0, 0.5 * (j + 1)], [1.0], u[:, j]) for j in range(nu))
        y = signal.lfilter([1.0], [1.0, -1.2, 0.5], x + noise * rng.standard_normal(n))
        out.append((y, u))
    return out


ORDERS = [(2, [2], [1]), (3, [2, 4], [1, 0]), (0, [3, 1], [2, 5]), (4, [0, 2], [1, 1]), (2, [], [])]


@pytest.mark.parametrize("jit", [False, pytest.param(True, marks=needs_numba)])
@pytest.mark.parametrize(("na", "nb", "nk"), ORDERS)
def test_gram_equals_regressor_product(na, nb, nk, jit):
    recs = arx_records(3000, len(nb), seed=1, n_records=2)
    if not nb:
        recs = [(y, np.zeros((y.size, 0))) for y, _ in recs]
    n_start = max_lag(na, nb, nk) + 2  # a later first row than the lags need
    aug = arx_regressor(recs, na, nb, nk, n_start=n_start)
    assert rel(arx_gram(recs, na, nb, nk, n_start, jit=jit), aug.T @ aug) < SUM_RTOL


@needs_numba
def test_compiled_kernels_equal_python():
    recs = arx_records(20_000, 2, seed=2)
    na, nb, nk = 5, [3, 4], [1, 2]
    n0 = max_lag(na, nb, nk)
    g_py = arx_gram(recs, na, nb, nk, n0, jit=False)
    g_jit = arx_gram(recs, na, nb, nk, n0, jit=True)
    assert rel(g_jit, g_py) < JIT_RTOL
    theta = np.random.default_rng(3).standard_normal(na + sum(nb))
    e_py, s_py = equation_errors(recs, theta, na, nb, nk, n0, jit=False)
    e_jit, s_jit = equation_errors(recs, theta, na, nb, nk, n0, jit=True)
    assert rel(e_jit, e_py) < JIT_RTOL and abs(s_jit - s_py) / s_py < JIT_RTOL
    y = recs[0][0] + 50.0
    ss_py = kernels.kernel("centered_ss", False)(y, y.size)
    ss_jit = kernels.kernel("centered_ss", True)(y, kernels.JIT_BLOCK)
    assert abs(ss_jit - ss_py) / ss_py < JIT_RTOL


def test_residual_kernel_equals_fir_filters():
    recs = arx_records(5000, 2, seed=4, n_records=2)
    na, nb, nk = 2, [2, 3], [1, 0]
    theta = np.array([-1.1, 0.4, 1.0, 0.3, -0.2, 0.5, 0.1])
    n0 = max_lag(na, nb, nk)
    e, sse = equation_errors(recs, theta, na, nb, nk, n0)
    ref = arx_residuals(recs, [1.0, *theta[:na]], [theta[2:4], theta[4:]], nk, n0)
    assert rel(e, ref) < SUM_RTOL and abs(sse - ref @ ref) / (ref @ ref) < SUM_RTOL


@pytest.mark.parametrize(("na", "nb", "nk", "n_records", "ridge"), [
    (2, [2], [1], 1, 0.0), (4, [3, 2], [1, 0], 2, 0.0), (3, [2], [1], 1, 5.0),
])  # fmt: skip
def test_normal_equations_equal_streamed_qr(na, nb, nk, n_records, ridge):
    recs = arx_records(20_000, len(nb), seed=5, n_records=n_records)
    fast = fit_arx_block(recs, na, nb, nk, ridge=ridge)
    ref = fit_arx_block(recs, na, nb, nk, ridge=ridge, method="qr")
    assert fast.path == "gram" and ref.path == "qr"
    assert rel(fast.theta, ref.theta) < ESTIMATE_RTOL
    assert rel(fast.covariance, ref.covariance) < ESTIMATE_RTOL
    assert abs(fast.sigma2 - ref.sigma2) / ref.sigma2 < ESTIMATE_RTOL
    assert abs(fast.condition - ref.condition) / ref.condition < ESTIMATE_RTOL
    # the SSE from the factor is the residuals' (those of the old code: FIR filters)
    e = arx_residuals(recs, [1.0, *fast.theta[:na]], np.split(fast.theta[na:], np.cumsum(nb)[:-1]),
                      nk, max_lag(na, nb, nk))  # fmt: skip
    assert abs(fast.sse - e @ e) / (e @ e) < ESTIMATE_RTOL
    assert rel(fast.residuals, e) < SUM_RTOL


def test_ill_conditioned_record_takes_the_qr():
    # a narrow-band input makes its lagged columns nearly collinear: cond >> the limit
    rng = np.random.default_rng(6)
    n = 20_000
    u = signal.lfilter([1.0], np.poly([0.999, 0.999]), rng.standard_normal(n))
    y = signal.lfilter([0.0, 1.0, 0.5], [1.0, -1.2, 0.5], u) + 0.01 * rng.standard_normal(n)
    recs = [(y, u[:, None])]
    r_aug, path = arx_factor(recs, 2, [6], [1], 6)
    ref = fit_arx_block(recs, 2, [6], [1], method="qr")
    assert ref.condition > GRAM_CONDITION_LIMIT
    assert path == "qr"
    fit = fit_arx_block(recs, 2, [6], [1])
    assert fit.path == "qr" and np.array_equal(fit.theta, ref.theta)
    with pytest.raises(ValueError, match="ill-conditioned"):
        arx_factor(recs, 2, [6], [1], 6, method="gram")


def test_noise_free_record_takes_the_qr():
    (y, u), = arx_records(2000, 1, seed=7, noise=0.0)  # fmt: skip
    fit = fit_arx_block([(y, u)], 2, [2], [1])
    assert fit.path == "qr"  # the SSE would be a cancellation of sums
    assert rel(fit.theta, [-1.2, 0.5, 1.0, 0.5]) < 1e-9


def test_fit_arx_reports_path_and_fit_percent():
    (y, u), = arx_records(10_000, 1, seed=8)  # fmt: skip
    model = fit_arx(IOData(u, y[:, None] + 3.0, 1.0), IdentifyConfig(na=2, nb=2, nk=1))
    assert model.info["factorization"] == ["normal equations (Cholesky)"]
    blk = model.poly[0]
    e = arx_residuals([(y + 3.0, u)], blk.A, [blk.B[0]], [1], 2)
    target = y[2:] + 3.0
    want = nrmse_fit(target, target - e)[0]
    assert abs(model.fit["fit_percent"][0] - want) < 1e-9
    assert model.info["n_used"] == y.size - 2


def test_non_finite_samples_still_named():
    (y, u), = arx_records(1000, 1, seed=9)  # fmt: skip
    y = y.copy()
    y[500] = np.nan
    with pytest.raises(InputDataError, match="output"):
        fit_arx_block([(y, u)], 2, [2], [1])


def test_grid_from_gram_equals_grid_from_qr():
    recs = arx_records(20_000, 1, seed=10)
    fast = arx_qr_grid(recs, [1, 2, 3, 4], [1, 2, 3], [1])
    ref = arx_qr_grid(recs, [1, 2, 3, 4], [1, 2, 3], [1], method="qr")
    for f, r in zip(fast, ref, strict=True):
        assert (f["na"], f["nb"], f["full_rank"]) == (r["na"], r["nb"], r["full_rank"])
        assert rel(f["theta"], r["theta"]) < ESTIMATE_RTOL
        assert abs(f["sse"] - r["sse"]) / r["sse"] < ESTIMATE_RTOL


def test_iv_products_equal_instrument_matrix_product():
    recs = arx_records(4000, 2, seed=11, n_records=2)
    na, nb, nk = 2, [2, 3], [1, 0]
    rng = np.random.default_rng(12)
    x = [rng.standard_normal(y.size) for y, _ in recs]
    n0 = max_lag(na, nb, nk) + 1
    aug = arx_regressor(recs, na, nb, nk, n_start=n0)
    z = arx_regressor([(xr, u) for xr, (_, u) in zip(x, recs, strict=True)], na, nb, nk,
                      n_start=n0, with_target=False)  # fmt: skip
    assert rel(_iv_products(recs, x, na, nb, nk, n0), z.T @ aug) < SUM_RTOL


def test_arx_columns_layout():
    ch, lag, sign = arx_columns(2, [1, 2], [3, 0])
    assert ch.tolist() == [0, 0, 1, 2, 2, 0]
    assert lag.tolist() == [1, 2, 3, 0, 1, 0]
    assert sign.tolist() == [-1.0, -1.0, 1.0, 1.0, 1.0, 1.0]


def test_short_records_default_to_the_python_kernels():
    # below the threshold the numpy-slice kernels are used: no numba import or compilation
    assert kernels.use_jit(None, kernels.JIT_MIN_SAMPLES - 1) is False
    assert kernels.use_jit(None, kernels.JIT_MIN_SAMPLES) is kernels.numba_available()
    assert kernels.use_jit(False, 10**9) is False
    assert kernels.kernel("lag_products", None, 1000) is kernels.lag_products_kernel
