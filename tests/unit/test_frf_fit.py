"""Models fitted to frequency responses (issue 20): SK iterations and weighted NLS."""

from __future__ import annotations

import numpy as np
import pytest

from sysdiag.data import Channel
from sysdiag.frequency.response import FrequencyResponse
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.frf_fit import fit_frf
from sysdiag.model.continuous import ContinuousModel

M, K, C = 2.0, 6000.0, 5.0
TS = 0.002
#: Noise-free FRF: the fitted model's coefficients equal the truth's to this (relative).
EXACT_RTOL = 1e-8
Z95 = 1.959963984540054
#: 100 seeds: 95 % intervals of m, k, c cover between 88 and 99 times.
COVER_RANGE = (88, 99)
#: Relative noise of the FRF with known variance.
REL_NOISE = 0.02
INPUTS = [Channel("force", "N", "force", "input")]
OUTPUTS = [Channel("accel", "m/s^2", "acceleration", "output")]


def _truth() -> ContinuousModel:
    return ContinuousModel(
        kind="tf",
        hold="zoh",
        names=["a1", "a2", "b0", "b1", "b2"],
        values=[C / M, K / M, 1 / M, 0.0, 0.0],
        n_poles=2,
        n_zeros=2,
    )


def _frf(freq, h, std=None, ts=None):
    return FrequencyResponse(
        freq_hz=freq,
        response=h[:, None, None],
        method="table",
        inputs=["force_N"],
        outputs=["accel_m_s2"],
        std_mag=None if std is None else std[:, None, None],
        ts=ts,
    )


def _cfg(**kw):
    return IdentifyConfig(structure="tf", np=2, nz=2, **kw)


def _mkc(cm: ContinuousModel):
    """m, k, c and their covariance from a1, a2, b0 (s^2 / (m s^2 + c s + k))."""
    a1, a2, b0 = cm.values[:3]
    m = 1 / b0
    vals = np.array([m, a2 * m, a1 * m])
    jac = np.array([[0, 0, -(m**2)], [0, m, -a2 * m**2], [m, 0, -a1 * m**2]])
    return vals, jac @ cm.covariance[:3, :3] @ jac.T


def test_continuous_frf_gives_m_k_c_exactly():
    freq = np.linspace(0.5, 40, 300)
    h = _truth().response(freq)[:, 0, 0]
    model = fit_frf(_frf(freq, h), _cfg(), INPUTS, OUTPUTS, ts=TS)
    vals, _ = _mkc(model.continuous)
    assert np.allclose(vals, [M, K, C], rtol=EXACT_RTOL)
    assert model.info["domain"] == "continuous"


def test_discrete_oe_frf_fit_recovers_the_discrete_model():
    block = _truth().discretize(TS)[0]
    num, den = block.transfer(0)
    freq = np.linspace(0.5, 200, 400)
    zinv = np.exp(-2j * np.pi * freq * TS)
    h = np.polyval(num[::-1], zinv) / np.polyval(den[::-1], zinv)
    model = fit_frf(
        _frf(freq, h, ts=TS), IdentifyConfig(structure="oe", nb=3, nf=2, nk=0), INPUTS, OUTPUTS
    )
    assert np.allclose(model.parameter_vector(), block.parameter_vector(), rtol=EXACT_RTOL)


def _coverage(seeds):
    freq = np.linspace(2, 30, 120)
    h0 = _truth().response(freq)[:, 0, 0]
    std = REL_NOISE * np.abs(h0)
    hits = np.zeros(3, dtype=int)
    for seed in seeds:
        rng = np.random.default_rng(seed)
        h = h0 + std * (rng.standard_normal(freq.size) + 1j * rng.standard_normal(freq.size))
        model = fit_frf(_frf(freq, h, std), _cfg(), INPUTS, OUTPUTS, ts=TS)
        assert model.info["weighting"] == "variance"
        vals, cov = _mkc(model.continuous)
        hits += np.abs(vals - [M, K, C]) <= Z95 * np.sqrt(np.diag(cov))
    return hits


#: 20 seeds (fast version): binomial(20, 0.95) is below 16 with probability 0.3 %.
COVER_MIN_20 = 16


def test_known_variance_intervals_cover_fast():
    assert np.all(_coverage(range(500, 520)) >= COVER_MIN_20)


@pytest.mark.slow
def test_known_variance_intervals_cover_100_seeds():
    lo, hi = COVER_RANGE
    hits = _coverage(range(100))
    assert np.all((hits >= lo) & (hits <= hi)), hits


def test_band_and_weighting_options():
    freq = np.linspace(0.5, 40, 300)
    h = _truth().response(freq)[:, 0, 0]
    fr = _frf(freq, h)
    cfg = _cfg(frf={"fmin": 5.0, "fmax": 15.0, "weighting": "uniform"})
    model = fit_frf(fr, cfg, INPUTS, OUTPUTS, ts=TS)
    assert model.info["band_hz"][0] >= 5.0 and model.info["band_hz"][1] <= 15.0
    assert model.info["weighting"] == "uniform"
    with pytest.raises(Exception, match="variance"):
        fit_frf(fr, _cfg(frf={"weighting": "variance"}), INPUTS, OUTPUTS, ts=TS)
