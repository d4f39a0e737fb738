"""Model frequency responses and their bands, grids, the container and its CSV columns.

Every response is checked against an independent truth: python-control's
``frequency_response`` of ``model.to_control()``, finite differences of the response for the
delta-method Jacobian, and the true plant for band coverage over many seeds.
"""

from __future__ import annotations

import json

import control
import numpy as np
import pytest

from sysdiag.artifacts.jsonio import dumps
from sysdiag.data import Channel, IOData
from sysdiag.errors import ConfigError, EstimationError, InputDataError
from sysdiag.frequency import (
    PAIR_QUANTITIES,
    FrequencyResponse,
    coherent_band,
    frequency_grid,
    frf_column_name,
    frf_columns,
    model_frequency_response,
)
from sysdiag.frequency.model import _pair_jacobian
from sysdiag.identify.arx import fit_arx
from sysdiag.identify.config import IdentifyConfig
from sysdiag.model.types import Model, PolyBlock, StateSpaceBlock
from sysdiag.plants.simulate import discretize, simulate

EXACT = 1e-10  # model response vs python-control, relative to the largest magnitude
FD_STEP = 1e-7  # central finite-difference step on the parameters
FD_TOL = 1e-6  # Jacobian vs finite differences, relative to the largest column entry
COVERAGE_RANGE = (0.90, 0.99)  # band coverage of the true |G| over seeds and frequencies
MC_WIDTH_TOL = 0.10  # Monte Carlo vs delta band width at high SNR
N_SEEDS = 200
PHASE_ROUNDOFF_DEG = 1e-6  # a phase variance that is zero in exact arithmetic
ARX_PLANT = {"type": "polynomial", "ts": 1.0, "A": [1, -1.5, 0.7], "B": [1.0, 0.5], "nk": 1}
ARX_CFG = IdentifyConfig(structure="arx", na=2, nb=2, nk=1)


def _channels(n: int, role: str) -> list[Channel]:
    prefix = "u" if role == "input" else "y"
    return [Channel(f"{prefix}{k + 1}", "V", role=role) for k in range(n)]


def _poly_model(blocks: list[PolyBlock], ts: float = 0.1, cov=None) -> Model:
    nu, ny = len(blocks[0].B), len(blocks)
    return Model(
        "poly", ts, _channels(nu, "input"), _channels(ny, "output"), poly=blocks, covariance=cov
    )


def _control_response(model: Model, freq_hz: np.ndarray) -> np.ndarray:
    resp = control.frequency_response(model.to_control(), 2 * np.pi * freq_hz, squeeze=False)
    return np.asarray(resp.complex).transpose(2, 0, 1)


def _assert_matches_control(model: Model, freq_hz: np.ndarray) -> None:
    fr = model_frequency_response(model, freq_hz, band=None)
    ref = _control_response(model, freq_hz)
    assert fr.response.shape == ref.shape
    err = np.max(np.abs(fr.response - ref)) / np.max(np.abs(ref))
    assert err < EXACT


SISO = PolyBlock([1, -1.5, 0.7], [[1.0, 0.5]], [1], [1], [[1]], [1])
OE_BLOCK = PolyBlock([1, -0.5], [[0.5, 0.2, -0.1]], [1, 0.3], [1, -0.2], [[1, -0.3, 0.1]], [2])
MISO = PolyBlock(
    [1, -0.9, 0.2], [[1.0, 0.4], [0.3, -0.2, 0.1]], [1, 0.5], [1], [[1, -0.6], [1]], [1, 3]
)
BIPROPER = PolyBlock([1, -1.2, 0.5], [[0.8, -0.4, 0.1]], [1], [1], [[1]], [0])


# -- model response vs python-control ---------------------------------------------------------


@pytest.mark.parametrize("block", [SISO, OE_BLOCK, BIPROPER], ids=["arx", "oe-bj", "nk0"])
def test_siso_polynomial_equals_control(block):
    model = _poly_model([block])
    _assert_matches_control(model, frequency_grid(model.ts, 300))


def test_miso_and_mimo_polynomial_equal_control():
    miso = _poly_model([MISO])
    _assert_matches_control(miso, frequency_grid(miso.ts, 200, scale="linear"))
    mimo = _poly_model([MISO, MIMO_OTHER])
    _assert_matches_control(mimo, frequency_grid(mimo.ts, 200))


def test_state_space_equals_control():
    rng = np.random.default_rng(3)
    a = rng.standard_normal((4, 4))
    a *= 0.9 / np.max(np.abs(np.linalg.eigvals(a)))
    ss = StateSpaceBlock(
        a, rng.standard_normal((4, 2)), rng.standard_normal((3, 4)), rng.standard_normal((3, 2))
    )
    model = Model("ss", 0.01, _channels(2, "input"), _channels(3, "output"), ss=ss)
    _assert_matches_control(model, frequency_grid(model.ts, 300))
    assert model_frequency_response(model).band_method is None  # "auto": no covariance


def test_identified_model_equals_control_and_names_channels():
    data = _arx_data(seed=0, n=1000)
    model = fit_arx(data, ARX_CFG)
    _assert_matches_control(model, frequency_grid(1.0, 100))
    fr = model_frequency_response(model, frequency_grid(1.0, 100))
    assert fr.inputs == ["force_N"] and fr.outputs == ["accel_m_s2"]
    assert fr.band_method == "delta" and fr.confidence == 0.95


# -- delta method -------------------------------------------------------------------------------


def _with_parameters(model: Model, theta: np.ndarray) -> Model:
    """The model with its parameter vector replaced (polynomial layout of sysdiag.model.types)."""
    values = iter(theta)

    def take(n: int) -> np.ndarray:
        return np.array([next(values) for _ in range(n)])

    blocks = []
    for b in model.poly:
        o = b.orders
        a = np.r_[1.0, take(o["na"])]
        bs = [take(n) for n in o["nb"]]
        c = np.r_[1.0, take(o["nc"])]
        d = np.r_[1.0, take(o["nd"])]
        fs = [np.r_[1.0, take(n)] for n in o["nf"]]
        blocks.append(PolyBlock(a, bs, c, d, fs, b.nk))
    return _poly_model(blocks, model.ts)


@pytest.mark.parametrize("block", [OE_BLOCK, MISO], ids=["siso", "miso"])
def test_delta_jacobian_equals_finite_differences(block):
    model = _poly_model([block])
    f = frequency_grid(model.ts, 40)
    zinv = np.exp(-2j * np.pi * f * model.ts)
    theta = model.parameter_vector()
    g0 = model_frequency_response(model, f, band=None).response
    for j in range(model.n_inputs):
        jac, idx = _pair_jacobian(block, j, zinv, g0[:, 0, j])
        full = np.zeros((f.size, theta.size), complex)
        full[:, idx] = jac
        for k in range(theta.size):
            step = np.zeros_like(theta)
            step[k] = FD_STEP
            gp = model_frequency_response(_with_parameters(model, theta + step), f, band=None)
            gm = model_frequency_response(_with_parameters(model, theta - step), f, band=None)
            fd = (gp.response[:, 0, j] - gm.response[:, 0, j]) / (2 * FD_STEP)
            scale = max(np.max(np.abs(full[:, k])), 1.0)
            assert np.max(np.abs(full[:, k] - fd)) < FD_TOL * scale, (j, k)


def test_delta_band_of_known_covariance_matches_linear_theory():
    """With a covariance on b0 only, G = b0 B'/A: std|G| = |G| sigma / |b0|, phase std 0."""
    block = PolyBlock([1, -0.5], [[2.0]], [1], [1], [[1]], [1])
    sigma = 0.01
    cov = np.diag([0.0, sigma**2])
    fr = model_frequency_response(_poly_model([block], cov=cov), frequency_grid(0.1, 50))
    np.testing.assert_allclose(fr.std_mag[:, 0, 0], np.abs(fr.response[:, 0, 0]) * sigma / 2.0)
    assert np.max(fr.std_phase) < PHASE_ROUNDOFF_DEG
    z = 1.959963984540054
    np.testing.assert_allclose(
        fr.mag_db_high[:, 0, 0], 20 * np.log10(np.abs(fr.response[:, 0, 0]) * (1 + z * sigma / 2))
    )
    assert np.all(fr.band_valid)


def _arx_data(seed: int, n: int, std: float = 1.0) -> IOData:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n)
    sim = simulate(ARX_PLANT, u, 1.0, noise={"std": std, "use_model": True}, seed=10_000 + seed)
    return IOData(
        u,
        sim.y,
        1.0,
        [Channel("force", "N", "force", "input")],
        [Channel("accel", "m/s^2", "acceleration", "output")],
    )


def _true_mag_db(freq_hz: np.ndarray) -> np.ndarray:
    sys = discretize(ARX_PLANT, 1.0).to_control()
    g = control.frequency_response(sys, 2 * np.pi * freq_hz, squeeze=False).complex[0, 0]
    return 20 * np.log10(np.abs(g))


def test_delta_band_coverage_over_seeds():
    """Over 200 ARX fits (N = 500, true ARX noise) the 95 % band holds the true |G| at a
    rate in [0.90, 0.99] (measured 0.954; 0.935 - 0.975 per frequency)."""
    f = frequency_grid(1.0, 50)
    truth = _true_mag_db(f)
    hits = []
    for seed in range(N_SEEDS):
        fr = model_frequency_response(fit_arx(_arx_data(seed, 500), ARX_CFG), f, band="delta")
        hits.append((fr.mag_db_low[:, 0, 0] <= truth) & (truth <= fr.mag_db_high[:, 0, 0]))
    rate = float(np.mean(hits))
    assert COVERAGE_RANGE[0] <= rate <= COVERAGE_RANGE[1], rate


def test_montecarlo_band_agrees_with_delta_at_high_snr():
    model = fit_arx(_arx_data(seed=1, n=5000, std=0.05), ARX_CFG)
    f = frequency_grid(1.0, 60, f_max=0.49)  # at Nyquist G is real: no phase spread at all
    delta = model_frequency_response(model, f, band="delta")
    mc = model_frequency_response(model, f, band="montecarlo", n_mc=4000, seed=3)
    w_delta = delta.mag_db_high - delta.mag_db_low
    w_mc = mc.mag_db_high - mc.mag_db_low
    assert np.max(np.abs(w_mc / w_delta - 1)) < MC_WIDTH_TOL
    p_delta = delta.phase_deg_high - delta.phase_deg_low
    p_mc = mc.phase_deg_high - mc.phase_deg_low
    assert np.max(np.abs(p_mc / p_delta - 1)) < MC_WIDTH_TOL
    np.testing.assert_allclose(mc.std_mag, delta.std_mag, rtol=MC_WIDTH_TOL)
    assert mc.band_method == "montecarlo" and mc.info["n_mc"] == 4000
    again = model_frequency_response(model, f, band="montecarlo", n_mc=4000, seed=3)
    np.testing.assert_array_equal(again.mag_db_low, mc.mag_db_low)  # seeded


MIMO_OTHER = PolyBlock([1, 0.3], [[0.2], [1.0, 0.6]], [1], [1], [[1, -0.4], [1, 0.5]], [0, 1])


@pytest.mark.parametrize(
    "blocks", [[OE_BLOCK], [MISO, MIMO_OTHER]], ids=["oe-with-c-d-f", "mimo-offsets"]
)
def test_delta_and_montecarlo_agree_for_f_c_d_and_several_outputs(blocks):
    """A small covariance on every parameter (c and d included, which do not enter G): the
    parameter layout of both bands is the same and they agree in the linear regime."""
    d = sum(b.parameter_vector().size for b in blocks)
    rng = np.random.default_rng(4)
    root = 1e-3 * rng.standard_normal((d, d))
    model = _poly_model(blocks, cov=root @ root.T + 1e-7 * np.eye(d))
    f = frequency_grid(model.ts, 40, f_max=4.9)
    delta = model_frequency_response(model, f, band="delta")
    mc = model_frequency_response(model, f, band="montecarlo", n_mc=4000, seed=1)
    np.testing.assert_allclose(mc.std_mag, delta.std_mag, rtol=MC_WIDTH_TOL)
    np.testing.assert_allclose(mc.std_phase, delta.std_phase, rtol=MC_WIDTH_TOL)
    assert np.all(mc.band_valid) and np.all(delta.band_valid)


@pytest.mark.slow
def test_montecarlo_band_coverage_over_seeds():
    """60 seeds, 300 draws each: measured coverage 0.927."""
    f = frequency_grid(1.0, 30)
    truth = _true_mag_db(f)
    hits = []
    for seed in range(60):
        model = fit_arx(_arx_data(seed, 500), ARX_CFG)
        fr = model_frequency_response(model, f, band="montecarlo", n_mc=300, seed=seed)
        hits.append((fr.mag_db_low[:, 0, 0] <= truth) & (truth <= fr.mag_db_high[:, 0, 0]))
    assert COVERAGE_RANGE[0] <= float(np.mean(hits)) <= COVERAGE_RANGE[1]


def test_band_errors():
    ss = Model(
        "ss",
        1.0,
        _channels(1, "input"),
        _channels(1, "output"),
        ss=StateSpaceBlock([[0.5]], [[1.0]], [[1.0]], [[0.0]]),
    )
    with pytest.raises(EstimationError, match="no parameter covariance"):
        model_frequency_response(ss, band="delta")
    with pytest.raises(EstimationError):
        model_frequency_response(_poly_model([SISO]), band="montecarlo")
    with pytest.raises(InputDataError, match="covariance has shape"):
        model_frequency_response(_poly_model([SISO], cov=np.eye(2)), band="delta")
    with pytest.raises(ConfigError, match="unknown band"):
        model_frequency_response(_poly_model([SISO]), band="bootstrap")
    with pytest.raises(ConfigError, match="Nyquist"):
        model_frequency_response(_poly_model([SISO], ts=0.1), [1.0, 6.0])
    with pytest.raises(ConfigError, match="confidence"):
        model_frequency_response(_poly_model([SISO]), confidence=1.5)


# -- grid ---------------------------------------------------------------------------------------


def test_frequency_grid():
    f = frequency_grid(0.002, 500)
    assert f.size == 500 and f[-1] == pytest.approx(250.0) and f[0] == pytest.approx(0.25)
    assert np.allclose(np.diff(np.log(f)), np.log(f[1] / f[0]))
    lin = frequency_grid(0.01, 50, scale="linear")
    assert lin[0] == pytest.approx(1.0) and lin[-1] == pytest.approx(50.0)
    assert np.allclose(np.diff(lin), 1.0)
    sub = frequency_grid(0.01, 11, scale="linear", f_min=0.0, f_max=10.0)
    np.testing.assert_allclose(sub, np.arange(11.0))
    for kwargs in ({"f_max": 60.0}, {"f_min": 0.0}, {"scale": "mel"}, {"n": 1}):
        with pytest.raises(ConfigError):
            frequency_grid(0.01, **{"n": 10, **kwargs})
    with pytest.raises(ConfigError, match="sample time"):
        frequency_grid(0.0)


# -- container, columns, coherent band ---------------------------------------------------------


def _toy_response(coherence: np.ndarray | None = None) -> FrequencyResponse:
    f = np.linspace(1.0, 10.0, 10)
    h = np.exp(-1j * np.linspace(0, 4 * np.pi, 10))[:, None, None] * np.ones((1, 2, 1))
    multiple = None if coherence is None else coherence[:, :, 0]
    return FrequencyResponse(
        f,
        h,
        "h1",
        ["force_N"],
        ["a_m_s2", "b_m_s2"],
        coherence=coherence,
        multiple_coherence=multiple,
    )


def test_phase_is_unwrapped_and_columns_complete():
    fr = _toy_response()
    phase = fr.phase_deg()[:, 0, 0]
    np.testing.assert_allclose(phase, -np.degrees(np.linspace(0, 4 * np.pi, 10)), atol=1e-9)
    cols = frf_columns(fr)
    pairs = ["a_m_s2/force_N", "b_m_s2/force_N"]
    assert fr.pair_names() == pairs
    assert list(cols) == ["freq_hz"] + [
        frf_column_name(q, p) for p in pairs for q in PAIR_QUANTITIES
    ]
    assert "mag_db_a_m_s2/force_N" in cols
    assert np.all(np.isnan(cols["coherence_a_m_s2/force_N"]))  # no coherence, no band: NaN
    assert np.all(np.isnan(cols["mag_db_low_b_m_s2/force_N"]))
    np.testing.assert_allclose(cols["mag_db_b_m_s2/force_N"], 0.0, atol=1e-12)
    assert all(col.shape == (10,) for col in cols.values())


def test_to_dict_round_trip_through_json():
    data = _arx_data(seed=2, n=800)
    fr = model_frequency_response(fit_arx(data, ARX_CFG), frequency_grid(1.0, 20))
    back = FrequencyResponse.from_dict(json.loads(dumps(fr.to_dict())))
    np.testing.assert_allclose(back.response, fr.response, rtol=1e-10)
    np.testing.assert_allclose(back.mag_db_high, fr.mag_db_high, rtol=1e-10)
    assert back.band_method == "delta" and back.inputs == fr.inputs
    for a, b in zip(frf_columns(back).values(), frf_columns(fr).values(), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-9)


def test_coherent_band_ranges_and_errors():
    coh = np.array([0.2, 0.95, 0.97, 0.5, 0.91, 0.92, 0.99, 0.3, 0.95, 0.1])
    fr = _toy_response(np.stack([coh, np.full(10, 0.99)], axis=1)[:, :, None])
    assert coherent_band(fr, 0.9) == [(2.0, 3.0), (5.0, 7.0), (9.0, 9.0)]
    assert coherent_band(fr, 0.9, min_points=2) == [(2.0, 3.0), (5.0, 7.0)]
    assert coherent_band(fr, 0.9, output=1) == [(1.0, 10.0)]
    with pytest.raises(EstimationError, match=r"largest coherence is 0\.990 at 7 Hz"):
        coherent_band(fr, 0.995)
    with pytest.raises(EstimationError, match="no coherence"):
        coherent_band(_toy_response())
    with pytest.raises(ConfigError):
        coherent_band(fr, 1.5)
