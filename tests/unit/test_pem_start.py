"""Multi-input output-error starts: joint common denominator or back-fitting, by the data.

Issue 11, item 7: back-fitted Steiglitz-McBride treated the other inputs' (coloured) responses
as noise, so on a plant with one set of modes the search started far away and stopped at
max_iter (a MIMO OE at 66-88 % fit instead of the noise-limited 96.8 %).
"""

from __future__ import annotations

import numpy as np
import pytest

from sysdiag.data import IOData
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.pem.estimator import fit_pem, orders_from_config
from sysdiag.identify.pem.start import transfer_start
from sysdiag.plants.simulate import simulate

#: Parameters within this many standard errors of the truth.
N_SIGMA = 4.0
#: A start this close (relative, in the parameters) to the truth needs only a few iterations.
FEW_ITERATIONS = 15
N = 5000


def _data(plant: dict, seed: int) -> IOData:
    u = np.random.default_rng(seed).standard_normal((N, 2))
    sim = simulate(plant, u, 1.0, noise={"snr_db": 20}, seed=seed + 100)
    return IOData(u, sim.y, 1.0)


def _records(data: IOData):
    return [(np.ascontiguousarray(data.u.T), np.ascontiguousarray(data.y[:, 0]))]


#: Two unit masses in a chain (k = 100 N/m, c = 0.5 N s/m each), a force at each mass, the
#: first displacement measured, at ts = 0.02 s: both inputs see the same two modes.
CHAIN_K = np.array([[200.0, -100.0], [-100.0, 100.0]])
CHAIN_C = np.array([[1.0, -0.5], [-0.5, 0.5]])
CHAIN_TS, CHAIN_SNR_DB = 0.02, 30.0
#: The output-error fit at the right orders is noise limited: 100 (1 - 10^(-SNR/20)) = 96.84 %
#: at 30 dB; the estimate may fall this many points below it (back-fitted starts: 73-88 %).
FIT_MARGIN = 0.5


def _chain(seed: int) -> IOData:
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-CHAIN_K, -CHAIN_C]])
    plant = {
        "type": "ss",
        "A": a.tolist(),
        "B": np.vstack([np.zeros((2, 2)), np.eye(2)]).tolist(),
        "C": [[1.0, 0.0, 0.0, 0.0]],
    }
    u = np.random.default_rng(seed).standard_normal((N, 2))
    sim = simulate(plant, u, CHAIN_TS, noise={"snr_db": CHAIN_SNR_DB}, seed=seed + 100)
    return IOData(u, sim.y, CHAIN_TS)


@pytest.mark.parametrize(("init", "seed"), [("auto", 0), ("auto", 4), ("iv", 4)])
def test_common_denominator_plant_starts_jointly_and_converges(init, seed):
    data = _chain(seed)
    cfg = IdentifyConfig(structure="oe", nb=[4, 4], nf=[4, 4], nk=[1, 1], init=init)
    _, fs = transfer_start(_records(data), orders_from_config(cfg, 2), init == "iv")
    np.testing.assert_array_equal(fs[0], fs[1])  # the joint candidate won
    model = fit_pem(data, cfg)
    assert model.info["converged"] and model.info["iterations"] <= FEW_ITERATIONS
    limit = 100 * (1 - 10 ** (-CHAIN_SNR_DB / 20))
    assert model.fit["fit_percent"][0] >= limit - FIT_MARGIN


def test_different_denominators_keep_back_fitting():
    plant = {
        "type": "polynomial",
        "ts": 1.0,
        "B": [[0.5, 0.3], [1.0, 0.2]],
        "F": [[1.0, -1.2, 0.5], [1.0, -0.4, 0.2]],
        "nk": [1, 1],
    }
    data = _data(plant, seed=7)
    cfg = IdentifyConfig(structure="oe", nb=[2, 2], nf=[2, 2], nk=[1, 1])
    _, fs = transfer_start(_records(data), orders_from_config(cfg, 2), False)
    assert not np.allclose(fs[0], fs[1])
    model = fit_pem(data, cfg)
    assert model.info["converged"]
    truth = np.array([0.5, 0.3, 1.0, 0.2, -1.2, 0.5, -0.4, 0.2])
    assert np.all(np.abs(model.parameter_vector() - truth) < N_SIGMA * model.standard_errors())
