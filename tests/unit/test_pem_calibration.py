"""Calibration of the PEM standard errors: reported vs Monte-Carlo spread on the nozzle (OE)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from sysdiag.data import IOData
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.pem.estimator import fit_pem
from sysdiag.plants.simulate import simulate

#: The nozzle of test_pem.py: SDOF m = 2 kg, k = 6000 N/m, c = 5 N s/m at 500 Hz for 20 s,
#: white Gaussian force, white output noise at 30 dB SNR (same seeds).
NOZZLE = {"type": "sdof", "m": 2.0, "k": 6000.0, "c": 5.0, "output": "displacement"}
TS = 0.002
SAMPLES = 10_000
SNR_DB = 30.0
CFG = IdentifyConfig(structure="oe", nb=2, nf=2, nk=1)
#: Full study: 100 seeds, mean reported std / empirical std within [0.8, 1.25] per parameter.
FULL_SEEDS = range(100)
FULL_BAND = (0.8, 1.25)
#: Default-run study on 30 seeds. The sample std s of n estimates with true spread sigma obeys
#: (n - 1) s^2 / sigma^2 ~ chi^2(n - 1), so a calibrated ratio sigma / s falls outside
#: [sqrt((n-1) / chi2_hi), sqrt((n-1) / chi2_lo)] with probability FAST_ALPHA per parameter
#: (quantiles at FAST_ALPHA / 2 and 1 - FAST_ALPHA / 2): about [0.69, 1.68] for n = 30.
FAST_SEEDS = range(30)
FAST_ALPHA = 1e-3


def nozzle_data(seed: int) -> IOData:
    u = np.random.default_rng(seed).standard_normal(SAMPLES)
    sim = simulate(NOZZLE, u, TS, noise={"snr_db": SNR_DB}, seed=seed + 1000)
    return IOData(u, sim.y, TS)


def ratios(seeds) -> np.ndarray:
    """Mean reported standard error over the empirical std, per parameter (b0, b1, f1, f2)."""
    est, se = [], []
    for seed in seeds:
        model = fit_pem(nozzle_data(seed), CFG)
        est.append(model.parameter_vector())
        se.append(model.standard_errors())
    return np.mean(se, axis=0) / np.std(est, axis=0, ddof=1)


def chi_band(n: int, alpha: float) -> tuple[float, float]:
    lo_q, hi_q = stats.chi2.ppf([alpha / 2, 1 - alpha / 2], n - 1)
    return float(np.sqrt((n - 1) / hi_q)), float(np.sqrt((n - 1) / lo_q))


def test_standard_errors_calibrated_fast():
    lo, hi = chi_band(len(FAST_SEEDS), FAST_ALPHA)
    r = ratios(FAST_SEEDS)
    assert np.all((r > lo) & (r < hi)), (r, (lo, hi))


@pytest.mark.slow
def test_standard_errors_calibrated_100_seeds():
    r = ratios(FULL_SEEDS)
    assert np.all((r > FULL_BAND[0]) & (r < FULL_BAND[1])), r
