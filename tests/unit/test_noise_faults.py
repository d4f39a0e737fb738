"""Noise generation (spectrum, level, SNR) and fault injection against independent truths."""

from __future__ import annotations

import control
import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError
from scipy import signal

from sysdiag.errors import ConfigError, InputDataError
from sysdiag.plants.faults import FaultsConfig, fault_start_sample, parameter_schedule
from sysdiag.plants.noise import NoiseConfig, filter_h2_norm, generate_noise
from sysdiag.plants.simulate import simulate

N_PSD = 2**16
NPERSEG = 256
# Mean |log10(Welch / theory)| over the band; ~0.015 is expected from Welch's variance.
PSD_LOG_TOL = 0.03
STD_REL_TOL = 0.02  # realised vs requested std of 2^16 samples of coloured noise
SNR_DB_TOL = 1e-9
H2_REL_TOL = 1e-12
SWITCH_REL_TOL = 1e-10

M, K, C, TS = 2.0, 6000.0, 5.0, 0.002
SDOF = {"type": "sdof", "m": M, "k": K, "c": C}


def rel_err(y, ref) -> float:
    return float(np.max(np.abs(np.asarray(y) - ref)) / np.max(np.abs(ref)))


def welch_vs_theory(v: np.ndarray, num, den, innovation_var: float) -> float:
    f, p = signal.welch(v, fs=1.0, nperseg=NPERSEG)
    _, h = signal.freqz(num, den, worN=2 * np.pi * f)
    theory = 2.0 * innovation_var * np.abs(h) ** 2  # one-sided density, fs = 1
    return float(np.mean(np.abs(np.log10(p[1:-1] / theory[1:-1]))))


def impulse_h2(num, den, n: int = 20_000) -> float:
    imp = np.zeros(n)
    imp[0] = 1.0
    return float(np.sqrt(np.sum(signal.lfilter(num, den, imp) ** 2)))


@pytest.mark.parametrize(
    ("num", "den"), [([1.0, 0.5], [1.0]), ([1.0], [1.0, -0.8]), ([1.0, 0.3], [1.0, -0.5])]
)
def test_colored_noise_spectrum_and_std(num, den):
    std = 1.5
    cfg = NoiseConfig(std=std, color={"num": num, "den": den}, seed=11)
    v, info = generate_noise(cfg, np.zeros((N_PSD, 1)))
    sigma_e = std / impulse_h2(num, den)
    assert info["innovation_std"][0] == pytest.approx(sigma_e, rel=H2_REL_TOL)
    assert welch_vs_theory(v[:, 0], num, den, sigma_e**2) < PSD_LOG_TOL
    assert abs(np.std(v) / std - 1.0) < STD_REL_TOL
    assert filter_h2_norm(num, den) == pytest.approx(impulse_h2(num, den), rel=H2_REL_TOL)


def test_white_noise_is_seeded_and_independent_per_channel():
    y0 = np.zeros((1000, 2))
    a, _ = generate_noise(NoiseConfig(std=0.1), y0, seed=5)
    b, _ = generate_noise(NoiseConfig(std=0.1), y0, seed=5)
    c, _ = generate_noise(NoiseConfig(std=0.1, seed=6), y0, seed=5)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, 0.1 * np.random.default_rng(5).standard_normal((1000, 2)))
    assert not np.array_equal(a, c)
    assert generate_noise(None, y0)[0].shape == (1000, 2)
    np.testing.assert_array_equal(generate_noise(NoiseConfig(), y0)[0], 0.0)


@pytest.mark.parametrize("color", [None, {"num": [1.0, 0.5]}, {"den": [1.0, -0.9]}])
def test_snr_is_exact(color):
    u = np.random.default_rng(1).standard_normal((5000, 2))
    plant = {"type": "tf", "num": [[[1.0], [0.5]], [[2.0, 1.0], [1.0]]], "den": [1.0, 2.0, 5.0]}
    res = simulate(plant, u, 0.05, noise={"snr_db": 17.0, "color": color}, seed=3)
    realised = 10 * np.log10(np.var(res.y_clean, axis=0) / np.var(res.noise, axis=0))
    np.testing.assert_allclose(realised, 17.0, rtol=0, atol=SNR_DB_TOL)
    np.testing.assert_allclose(res.info["noise"]["snr_db"], 17.0, rtol=0, atol=SNR_DB_TOL)
    np.testing.assert_array_equal(res.y, res.y_clean + res.noise)


def test_model_noise_of_armax_plant():
    """use_model: v = C/(A D) e with std(e) = std; spectrum and the output decomposition."""
    a, b, c, d = [1.0, -0.5], [0.0, 1.0], [1.0, 0.3], [1.0, 0.2]
    plant = {"type": "polynomial", "ts": 1.0, "A": a, "B": b, "C": c, "D": d, "nk": 0}
    u = np.random.default_rng(2).standard_normal((N_PSD, 1))
    res = simulate(plant, u, 1.0, noise={"std": 0.5, "use_model": True}, seed=4)
    assert res.info["noise"]["innovation_std"] == [0.5]
    assert welch_vs_theory(res.noise[:, 0], c, np.convolve(a, d), 0.25) < PSD_LOG_TOL
    np.testing.assert_allclose(res.y_clean[:, 0], signal.lfilter([0.0, 1.0], a, u[:, 0]))
    with pytest.raises(ConfigError):
        simulate(SDOF, u[:10], TS, noise={"std": 0.1, "use_model": True})


def test_snr_needs_a_moving_output():
    with pytest.raises(InputDataError):
        simulate(SDOF, np.zeros((100, 1)), TS, noise={"snr_db": 20.0})


def _physical(m, c, k, output):
    a = np.array([[0.0, 1.0], [-k / m, -c / m]])
    cm = {"displacement": [[1.0, 0.0]], "acceleration": a[1:]}[output]
    d = [[1.0 / m if output == "acceleration" else 0.0]]
    return control.c2d(control.ss(a, [[0.0], [1.0 / m]], cm, d), TS, "zoh")


@pytest.mark.parametrize("output", ["displacement", "acceleration"])
def test_stiffness_step_keeps_physical_state(output):
    n, change = 2000, -0.2
    u = np.random.default_rng(7).standard_normal((n, 1))
    plant = {**SDOF, "output": output}
    fault = {"kind": "stiffness", "change": change, "at": 1.0}
    res = simulate(plant, u, TS, faults=[fault])
    healthy = simulate(plant, u, TS).y
    k0 = fault_start_sample(1.0, TS)
    assert k0 == 500
    np.testing.assert_array_equal(res.y[:k0], healthy[:k0])
    # independent truth (python-control): the healthy plant up to k0 gives the state there,
    # from which the softened plant continues
    t = np.arange(k0 + 1) * TS
    first = control.forced_response(_physical(M, C, K, output), t, u[: k0 + 1, 0], return_x=True)
    x_switch = first.states[:, k0]
    rest = control.forced_response(
        _physical(M, C, K * (1 + change), output), np.arange(n - k0) * TS, u[k0:, 0], X0=x_switch
    )
    assert rel_err(res.y[k0:, 0], rest.outputs) < SWITCH_REL_TOL
    assert res.info["faults"] == [
        {"kind": "stiffness", "channels": [], "start_sample": 500, "active_samples": 1500}
    ]


def test_parameter_schedule_compounds_and_sorts():
    faults = TypeAdapter(FaultsConfig).validate_python(
        [
            {"kind": "mass", "change": 0.1, "at": 2.0},
            {"kind": "damping", "change": -0.5, "at": 0.0},
            {"kind": "mass", "change": 0.1, "at": 1.0},
            {"kind": "stiffness", "change": 0.1, "at": 99.0},
        ]
    )
    sched = parameter_schedule(faults, 0.5, 10)
    assert [k for k, _ in sched] == [0, 2, 4]
    assert sched[0][1] == {"mass": 1.0, "stiffness": 1.0, "damping": 0.5}
    assert sched[2][1]["mass"] == pytest.approx(1.21, rel=1e-15)
    with pytest.raises(ConfigError):
        simulate({"type": "tf", "num": [1.0], "den": [1.0, 1.0]}, np.ones(5), 0.1, faults=faults)


def test_actuator_faults_transform_the_input():
    u = 3.0 * np.random.default_rng(8).standard_normal((1000, 2))
    a, b = [[-1.0, 0.0], [0.0, -2.0]], [[1.0, 0.0], [0.0, 1.0]]
    plant = {"type": "ss", "A": a, "B": b, "C": [[1.0, 1.0]]}
    faults = [
        {"kind": "actuator_gain", "change": -0.05, "at": 0.5, "channel": 0},
        {"kind": "actuator_saturation", "limit": 2.0},
    ]
    res = simulate(plant, u, 0.01, faults=faults)
    expected = u.copy()
    expected[50:, 0] *= 0.95
    expected = np.clip(expected, -2.0, 2.0)
    np.testing.assert_array_equal(res.u_applied, expected)
    np.testing.assert_array_equal(res.y_clean, simulate(plant, expected, 0.01).y_clean)
    recs = res.info["faults"]
    assert [(r["channels"], r["start_sample"], r["active_samples"]) for r in recs] == [
        ([0], 50, 950),
        ([0, 1], 0, 1000),
    ]


def test_sensor_faults_transform_the_reading():
    ts, n = 0.01, 1000
    u = np.random.default_rng(9).standard_normal((n, 1))
    plant = {"type": "tf", "num": [[[1.0]], [[2.0]]], "den": [1.0, 1.0]}  # 1 in, 2 out
    noise = {"std": 0.01, "seed": 1}
    base = simulate(plant, u, ts, noise=noise)
    reading = base.y_clean + base.noise
    t = np.arange(n) * ts
    rms1 = np.sqrt(np.mean(base.y_clean[:, 1] ** 2))
    cases = [
        ({"kind": "sensor_bias", "value": 0.3, "at": 2.0}, lambda r: r + (t >= 2.0)[:, None] * 0.3),
        (
            {"kind": "sensor_bias", "value_rms_fraction": 0.1, "channel": 1},
            lambda r: r + np.array([0.0, 0.1 * rms1]),
        ),
        (
            {"kind": "sensor_gain", "change": 0.2, "at": 5.0, "channel": 0},
            lambda r: np.column_stack([np.where(t >= 5.0, 1.2 * r[:, 0], r[:, 0]), r[:, 1]]),
        ),
        (
            {"kind": "sensor_drift", "rate": 0.05, "at": 3.0},
            lambda r: r + np.where(t >= 3.0, 0.05 * (t - 3.0), 0.0)[:, None],
        ),
        (
            {"kind": "sensor_stuck", "at": 4.0, "channel": 1},
            lambda r: np.column_stack([r[:, 0], np.where(t >= 4.0, r[400, 1], r[:, 1])]),
        ),
    ]
    for fault, transform in cases:
        res = simulate(plant, u, ts, noise=noise, faults=[fault])
        np.testing.assert_array_equal(res.y_clean, base.y_clean)
        np.testing.assert_array_equal(res.noise, base.noise)
        np.testing.assert_allclose(res.y, transform(reading), rtol=1e-15, atol=1e-15)
    with pytest.raises(ConfigError):
        simulate(plant, u, ts, faults=[{"kind": "sensor_gain", "change": 0.1, "channel": 2}])


def test_fault_start_sample_rounding():
    assert fault_start_sample(1.0, 0.002) == 500
    assert fault_start_sample(0.3, 0.1) == 3
    assert fault_start_sample(0.0011, 0.001) == 2
    assert fault_start_sample(0.0, 0.1) == 0


@pytest.mark.parametrize(
    "bad",
    [
        {"snr_db": 20.0, "std": 0.1},
        {"std": -1.0},
        {"std": 0.1, "colour": {"num": [1.0]}},
        {"std": 0.1, "color": {"num": [1.0], "den": [1.0, -1.0]}},
        {"std": 0.1, "color": {"num": [0.0]}},
        {"std": 0.1, "color": {"num": [1.0], "extra": 1}},
        {"std": 0.1, "color": {"num": [1.0]}, "use_model": True},
    ],
)
def test_invalid_noise_is_rejected(bad):
    with pytest.raises(ValidationError):
        NoiseConfig.model_validate(bad)


@pytest.mark.parametrize(
    "bad",
    [
        {"kind": "stiffness", "change": -1.0, "at": 1.0},
        {"kind": "stiffness", "change": 0.1, "at": -1.0},
        {"kind": "mass", "change": 0.1, "channel": 0},
        {"kind": "sensor_bias", "value": 1.0, "value_rms_fraction": 0.1},
        {"kind": "sensor_bias"},
        {"kind": "actuator_saturation", "limit": 0.0},
        {"kind": "sensor_drift", "rate": 1.0, "channel": -1},
        {"kind": "sensor_noise", "value": 1.0},
        {"kind": "sensor_gain", "change": 0.1, "when": 2.0},
    ],
)
def test_invalid_faults_are_rejected(bad):
    with pytest.raises(ValidationError):
        TypeAdapter(FaultsConfig).validate_python([bad])
