"""Order selection on the shared QR factor, and delay estimation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError
from sysdiag.identify.arx import arx_qr_grid, fit_arx_block
from sysdiag.identify.config import GridConfig, IdentifyConfig
from sysdiag.identify.criteria import information_criteria
from sysdiag.identify.order import criteria_from_sse, estimate_delay, select_order
from sysdiag.identify.regressors import output_records
from sysdiag.plants.simulate import simulate

LOSS_RTOL = 1e-10  # grid (shared factor) against individually fitted models
COEF_RTOL = 1e-9
CRIT_RTOL = 1e-12

A3 = np.real(np.poly([0.9, 0.6 + 0.3j, 0.6 - 0.3j])).tolist()
B3 = [1.0, 0.5]
GRID = {"na": (1, 6), "nb": (1, 6), "nk": (1, 3)}


def arx_data(n=5000, nk=2, seed=3, snr_db=20.0, b=B3, noise_model=True):
    plant = {"type": "polynomial", "ts": 1.0, "A": A3, "B": b, "nk": nk}
    u = np.random.default_rng(seed).standard_normal(n)
    noise = {"snr_db": snr_db, "use_model": noise_model}
    return IOData(u, simulate(plant, u, 1.0, noise=noise, seed=seed + 1).y, 1.0)


@pytest.fixture(scope="module")
def data():
    return arx_data()


def test_bic_picks_the_true_orders(data):
    cfg = IdentifyConfig(grid=GridConfig(**GRID, criterion="bic"))
    model, rows = select_order(data, cfg)
    assert model.info["order_selection"]["chosen"] == {"na": 3, "nb": 2, "nk": 2}
    assert model.poly[0].orders["na"] == 3 and model.poly[0].orders["nb"] == [2]
    assert model.poly[0].nk == [2]
    assert len(rows) == 6 * 6 * 3
    assert sum(r["selected"] for r in rows) == 1
    best = min(rows, key=lambda r: r["bic"])
    assert best["selected"] and (best["na"], best["nb"], best["nk"]) == (3, 2, 2)
    assert {"na", "nb", "nk", "n_params", "loss", "aic", "aicc", "bic", "fpe", "val_fit"} <= set(
        rows[0]
    )
    np.testing.assert_allclose(model.poly[0].A, A3, atol=0.02)


def test_grid_equals_individual_fits(data):
    recs = output_records([data], 0)
    n_start = 9  # above the grid's maximal lag (nb_max + nk_max - 1 = 8): a common range
    for nk, every in ((1, 1), (3, 5)):  # all 36 candidates of nk = 1, every 5th of nk = 3
        grid = arx_qr_grid(recs, range(1, 7), range(1, 7), [nk], n_start=n_start)
        assert len(grid) == 36
        for cand in grid[::every]:
            fit = fit_arx_block(recs, cand["na"], [cand["nb"]], [nk], n_start=n_start)
            sse = fit.residuals @ fit.residuals
            assert cand["sse"] == pytest.approx(sse, rel=LOSS_RTOL)
            scale = np.max(np.abs(fit.theta))
            assert np.max(np.abs(cand["theta"] - fit.theta)) < COEF_RTOL * scale
            assert cand["n_rows"] == fit.residuals.shape[0] == data.n_samples - n_start


def test_table_criteria_equal_individual_models(data):
    cfg = IdentifyConfig(grid=GridConfig(na=(1, 4), nb=(1, 3), nk=(1, 2), criterion="aic"))
    _, rows = select_order(data, cfg)
    recs = output_records([data], 0)
    n_start = 4  # max(na_max, nb_max + nk_max - 1)
    for row in rows:
        fit = fit_arx_block(recs, row["na"], [row["nb"]], [row["nk"]], n_start=n_start)
        crit = information_criteria(fit.residuals, row["n_params"])
        for key in ("loss", "aic", "aicc", "bic", "fpe"):
            assert row[key] == pytest.approx(crit[key], rel=LOSS_RTOL), key


def test_criteria_from_sse_match_information_criteria():
    e = np.random.default_rng(0).standard_normal((321, 2))
    ref = information_criteria(e, 7)
    got = criteria_from_sse(np.sum(e * e, axis=0), 321, 7)
    for key, value in got.items():
        assert value == pytest.approx(ref[key], rel=CRIT_RTOL)


def test_validation_criterion_and_mimo():
    plant = {
        "type": "polynomial",
        "ts": 1.0,
        "outputs": [
            {"A": [1.0, -0.7], "B": [[1.0], [0.5]], "nk": [1, 1]},
            {"A": [1.0, -1.2, 0.5], "B": [[0.3, 0.2], [1.0, 0.4]], "nk": [1, 1]},
        ],
    }
    u = np.random.default_rng(7).standard_normal((3000, 2))
    sim = simulate(plant, u, 1.0, noise={"snr_db": 25, "use_model": True}, seed=8)
    grid = GridConfig(na=(1, 3), nb=(1, 3), criterion="validation", validation_fraction=0.25)
    model, rows = select_order(IOData(u, sim.y, 1.0), IdentifyConfig(nk=1, grid=grid))
    assert len(rows) == 9 and all(r["val_fit"] is not None for r in rows)
    chosen = next(r for r in rows if r["selected"])
    assert chosen["val_fit"] == max(r["val_fit"] for r in rows)
    assert chosen["na"] >= 2 and chosen["nb"] >= 2  # the second output needs both
    assert chosen["n_params"] == 2 * (chosen["na"] + 2 * chosen["nb"])
    assert model.n_outputs == 2 and model.info["n_used"] == 3000 - max(chosen["na"], chosen["nb"])


def test_iv_structure_refits_with_iv(data):
    cfg = IdentifyConfig(structure="iv", grid=GridConfig(na=(2, 3), nb=(1, 2), nk=(2, 2)))
    model, _ = select_order(data, cfg)
    assert model.structure == "iv"


def test_bad_grids():
    data = arx_data(n=300)
    with pytest.raises(ConfigError, match="empty"):
        select_order(data, IdentifyConfig(grid=GridConfig(na=(3, 1))))
    with pytest.raises(ConfigError, match="structures arx, iv, oe, armax, bj and poly"):
        select_order(data, IdentifyConfig(structure="moesp", grid=GridConfig()))
    with pytest.raises(EstimationError, match="usable samples"):
        select_order(data.select(0, 12), IdentifyConfig(grid=GridConfig()))


@pytest.mark.parametrize(("noise_model", "seed"), [(True, 11), (False, 12)])
def test_estimate_delay_three(noise_model, seed):
    data = arx_data(n=3000, nk=3, seed=seed, b=[0.4, 0.8], noise_model=noise_model)
    assert estimate_delay(data, max_delay=10) == 3


@pytest.mark.parametrize("nk", [0, 1, 5])
def test_estimate_delay_other_delays(nk):
    assert estimate_delay(arx_data(n=3000, nk=nk, seed=20 + nk)) == nk


def test_estimate_delay_nothing_significant():
    rng = np.random.default_rng(0)
    data = IOData(rng.standard_normal(2000), rng.standard_normal(2000), 1.0)
    with pytest.raises(EstimationError, match="significant"):
        estimate_delay(data, max_delay=5)


def test_grid_is_na_major():
    recs = output_records([arx_data(n=500)], 0)
    grid = arx_qr_grid(recs, [1, 2], [0, 1], [1])
    assert [(c["na"], c["nb"]) for c in grid] == list(itertools.product([1, 2], [0, 1]))


def test_grid_with_ridge_equals_individual_ridge_fits(data):
    recs = output_records([data], 0)
    ridge = 50.0
    for cand in arx_qr_grid(recs, [1, 3], [1, 2], [2], ridge=ridge):
        fit = fit_arx_block(recs, cand["na"], [cand["nb"]], [2], ridge=ridge, n_start=3)
        assert cand["sse"] == pytest.approx(fit.residuals @ fit.residuals, rel=1e3 * LOSS_RTOL)
        np.testing.assert_allclose(cand["theta"], fit.theta, rtol=COEF_RTOL)


def test_rank_deficient_candidates_are_skipped():
    n = 2000
    u = np.sin(0.4 * np.arange(n))  # persistently exciting of order 2 only
    y = np.convolve(u, [0.0, 1.0, 0.5])[:n] + 0.1 * np.random.default_rng(1).standard_normal(n)
    cfg = IdentifyConfig(grid=GridConfig(na=(1, 2), nb=(1, 3), nk=(1, 1), criterion="bic"))
    model, rows = select_order(IOData(u, y, 1.0), cfg)
    assert [r["bic"] is None for r in rows] == [False, False, True] * 2
    assert model.poly[0].orders["nb"][0] <= 2
