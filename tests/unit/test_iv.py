"""IV4: unbiased A, B under output and coloured noise where ARX is biased, the array initialiser,
and the covariance."""

from __future__ import annotations

import numpy as np
import pytest

from sysdiag.data import IOData
from sysdiag.errors import EstimationError
from sysdiag.identify.arx import fit_arx
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.iv import fit_iv, iv4_poly, stabilize
from sysdiag.plants.simulate import simulate

POLE_TOL = 0.01  # IV4 pole error at 20 dB, N = 5000
ARX_MIN_BIAS = 0.05  # ARX pole error on the same data (the bias IV removes)
COEF_TOL = 0.03  # IV4 coefficient error (MISO, coloured noise)
EXACT_TOL = 1e-8  # noise-free data
SE_RATIO_MIN, SE_RATIO_MAX = 0.75, 1.33  # IV4 covariance: mean std error / spread

POLES = np.array([0.8 + 0.3j, 0.8 - 0.3j])
A_TRUE = np.real(np.poly(POLES))
B_TRUE = [1.0, 0.5]
CFG = IdentifyConfig(na=2, nb=2, nk=1)


def oe_data(n=5000, seed=0, snr_db=20.0):
    """Output-error plant y = B/A u + white noise."""
    plant = {"type": "polynomial", "ts": 1.0, "A": A_TRUE.tolist(), "B": B_TRUE, "nk": 1}
    u = np.random.default_rng(seed).standard_normal(n)
    sim = simulate(plant, u, 1.0, noise={"snr_db": snr_db}, seed=seed + 100)
    return IOData(u, sim.y, 1.0)


def pole_error(model) -> float:
    poles = np.roots(model.poly[0].A)
    return float(np.max(np.abs(np.sort_complex(poles) - np.sort_complex(POLES))))


def test_iv4_removes_the_arx_bias_on_an_output_error_plant():
    data = oe_data()
    arx_err = pole_error(fit_arx(data, CFG))
    model = fit_iv(data, CFG)
    iv_err = pole_error(model)
    # the reported numbers: ARX pole bias about 0.1, IV4 error about 1e-3
    assert arx_err > ARX_MIN_BIAS, f"ARX pole error {arx_err:.4f}"
    assert iv_err < POLE_TOL, f"IV4 pole error {iv_err:.4f} (ARX {arx_err:.4f})"
    assert iv_err < arx_err
    assert model.structure == "iv"
    np.testing.assert_allclose(model.poly[0].B[0], B_TRUE, atol=5 * POLE_TOL)
    assert len(model.info["prefilter"][0]) == 1 + 4  # AR order na + nb
    assert model.covariance.shape == (4, 4)


def test_iv4_miso_with_coloured_noise_and_two_records():
    b = [[1.0, 0.5], [0.0, -0.7]]
    plant = {
        "type": "polynomial",
        "ts": 1.0,
        "A": A_TRUE.tolist(),
        "B": b,
        "nk": [1, 2],
        "C": [1.0, 0.5],
        "D": [1.0, -0.9],
    }
    datas = []
    for seed in (1, 2):
        u = np.random.default_rng(seed).standard_normal((4000, 2))
        noise = {"snr_db": 15, "use_model": True}
        datas.append(IOData(u, simulate(plant, u, 1.0, noise=noise, seed=seed).y, 1.0))
    cfg = IdentifyConfig(na=2, nb=2, nk=[1, 2])
    model = fit_iv(datas, cfg)
    blk = model.poly[0]
    np.testing.assert_allclose(blk.A, A_TRUE, atol=COEF_TOL)
    np.testing.assert_allclose(np.concatenate(blk.B), np.concatenate(b), atol=COEF_TOL)
    assert model.info["n_records"] == 2
    arx_blk = fit_arx(datas, cfg).poly[0]
    assert np.max(np.abs(arx_blk.A - A_TRUE)) > np.max(np.abs(blk.A - A_TRUE))


def test_iv4_poly_matches_fit_iv_and_is_exact_without_noise():
    data = oe_data(n=3000, seed=3)
    a, bs = iv4_poly(data.u[:, 0], data.y[:, 0], 2, 2, 1)
    model = fit_iv(data, CFG)
    np.testing.assert_allclose(a, model.poly[0].A, rtol=1e-12)
    np.testing.assert_allclose(bs[0], model.poly[0].B[0], rtol=1e-12)
    clean = oe_data(n=500, seed=4, snr_db=300.0)  # practically noise free
    a, bs = iv4_poly(clean.u, clean.y, 2, [2], [1])
    np.testing.assert_allclose(a, A_TRUE, atol=EXACT_TOL)
    np.testing.assert_allclose(bs[0], B_TRUE, atol=EXACT_TOL)


def test_iv4_standard_errors_are_calibrated():
    est, se = [], []
    for seed in range(60):
        model = fit_iv(oe_data(n=1000, seed=1000 + seed), CFG)
        est.append(model.parameter_vector())
        se.append(model.standard_errors())
    ratio = np.mean(se, axis=0) / np.std(est, axis=0, ddof=1)
    assert np.all((ratio > SE_RATIO_MIN) & (ratio < SE_RATIO_MAX)), ratio


def test_stabilize_reflects_unstable_roots():
    a = np.real(np.poly([1.25, 0.5]))
    roots = np.sort(np.roots(stabilize(a)))
    np.testing.assert_allclose(roots, [0.5, 0.8])


def test_iv_too_few_samples():
    data = oe_data(n=8)
    with pytest.raises(EstimationError, match="needs at least"):
        fit_iv(data, IdentifyConfig(na=3, nb=3, nk=1))
