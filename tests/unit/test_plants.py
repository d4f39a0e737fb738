"""Plant configs, discretisation and noise-free simulation against python-control."""

from __future__ import annotations

import control
import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError

from sysdiag.errors import ConfigError, InputDataError
from sysdiag.model.statespace import simulate_discrete_ss
from sysdiag.plants.config import (
    PlantConfig,
    PolynomialPlant,
    SdofPlant,
    StateSpacePlant,
    TransferFunctionPlant,
)
from sysdiag.plants.simulate import (
    default_output_quantity,
    discretize,
    plant_n_inputs,
    plant_n_outputs,
    simulate,
)

# python-control samples a transfer function through tf -> ss -> zoh -> tf and simulates the
# result in its own canonical form; its round trip alone costs ~5e-11 on the stiff SDOF.
SDOF_REL_TOL = 1e-10
POLY_REL_TOL = 1e-12
MIMO_REL_TOL = 1e-10
# Same model simulated by two exact state-space propagations (block vs. sample-by-sample).
ENGINE_REL_TOL = 1e-12

M, K, C, TS = 2.0, 6000.0, 5.0, 0.002
NUM_Z = [0.0097, -0.0086, 0.006, 0.0284]
DEN_Z = [1.0, -3.0077, 3.5001, -1.8096, 0.3407]
TRMS = {"type": "polynomial", "ts": 0.2, "A": DEN_Z, "B": NUM_Z, "nk": 1}


def rel_err(y, ref) -> float:
    y, ref = np.asarray(y, float), np.asarray(ref, float)
    return float(np.max(np.abs(y - ref)) / np.max(np.abs(ref)))


def pc_response(sys, u: np.ndarray, ts: float) -> np.ndarray:
    """python-control forced response, returned as (N, ny)."""
    resp = control.forced_response(sys, np.arange(u.shape[0]) * ts, u.T, squeeze=False)
    return resp.outputs.T


def pc_tf_grid(num, den, u: np.ndarray, ts: float, continuous: bool) -> np.ndarray:
    """Superpose SISO python-control responses of a [ny][nu] grid of transfer functions."""
    y = np.zeros((u.shape[0], len(num)))
    for i, row in enumerate(num):
        for j, n_ij in enumerate(row):
            sys = control.tf(n_ij, den[i][j]) if continuous else control.tf(n_ij, den[i][j], ts)
            sysd = control.c2d(sys, ts, "zoh") if continuous else sys
            y[:, i] += pc_response(sysd, u[:, [j]], ts)[:, 0]
    return y


@pytest.mark.parametrize(
    ("output", "num"),
    [("displacement", [1.0]), ("velocity", [1.0, 0.0]), ("acceleration", [1.0, 0.0, 0.0])],
)
def test_sdof_matches_python_control(output, num):
    u = np.random.default_rng(1).standard_normal((2000, 1))
    plant = {"type": "sdof", "m": M, "k": K, "c": C, "output": output}
    res = simulate(plant, u, TS)
    ref = pc_response(control.c2d(control.tf(num, [M, C, K]), TS, "zoh"), u, TS)
    assert rel_err(res.y, ref) < SDOF_REL_TOL
    np.testing.assert_array_equal(res.y, res.y_clean)
    np.testing.assert_array_equal(res.u_applied, u)
    assert default_output_quantity(plant) == output


def test_sdof_discretize_is_physical_zoh():
    sys = discretize({"type": "sdof", "m": M, "k": K, "c": C, "output": "acceleration"}, TS)
    a = np.array([[0.0, 1.0], [-K / M, -C / M]])
    phi = control.c2d(control.ss(a, [[0.0], [1 / M]], a[1:], [[1 / M]]), TS, "zoh")
    np.testing.assert_allclose(sys.A, phi.A, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(sys.B, phi.B, rtol=1e-13, atol=1e-18)
    np.testing.assert_allclose(sys.D, [[1 / M]], rtol=0)
    assert sys.to_control().dt == TS


def test_trms_polynomial_matches_python_control():
    u = np.sign(np.random.default_rng(2).standard_normal((300, 1)))
    res = simulate(TRMS, u, 0.2)
    ref = pc_response(control.tf(NUM_Z, DEN_Z, 0.2), u, 0.2)
    assert rel_err(res.y, ref) < POLY_REL_TOL
    # the state-space form of the same model agrees as well
    assert rel_err(pc_response(discretize(TRMS, 0.2).to_control(), u, 0.2), ref) < POLY_REL_TOL
    # the same model as a discrete tf in z
    tf_plant = {"type": "tf", "num": NUM_Z, "den": DEN_Z, "ts": 0.2}
    assert rel_err(simulate(tf_plant, u, 0.2).y, ref) < POLY_REL_TOL


MIMO_NUM = [[[1.0], [0.5, 1.0]], [[2.0, 1.0], [1.0, 0.0, 3.0]]]
MIMO_DEN = [[[1.0, 2.0, 5.0], [1.0, 3.0]], [[1.0, 4.0], [1.0, 1.0, 4.0]]]


def test_mimo_continuous_tf_matches_python_control():
    ts = 0.05
    u = np.random.default_rng(3).standard_normal((400, 2))
    plant = {"type": "tf", "num": MIMO_NUM, "den": MIMO_DEN}
    assert (plant_n_inputs(plant), plant_n_outputs(plant)) == (2, 2)
    ref = pc_tf_grid(MIMO_NUM, MIMO_DEN, u, ts, continuous=True)
    assert rel_err(simulate(plant, u, ts).y, ref) < MIMO_REL_TOL
    assert rel_err(pc_response(discretize(plant, ts).to_control(), u, ts), ref) < MIMO_REL_TOL


def test_mimo_continuous_ss_matches_python_control():
    ts = 0.01
    a = [[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.5], [0.0, 0.0, -3.0]]
    b = [[1.0, 0.0], [0.0, 1.0], [1.0, -1.0]]
    c = [[1.0, 0.0, 1.0], [0.0, 2.0, 0.0]]
    d = [[0.0, 0.1], [0.3, 0.0]]
    u = np.random.default_rng(4).standard_normal((500, 2))
    ref = pc_response(control.c2d(control.ss(a, b, c, d), ts, "zoh"), u, ts)
    res = simulate({"type": "ss", "A": a, "B": b, "C": c, "D": d}, u, ts)
    assert rel_err(res.y, ref) < MIMO_REL_TOL


def test_discrete_ss_and_ts_mismatch():
    a, b, c = [[0.9, 0.1], [0.0, 0.7]], [[0.0], [1.0]], [[1.0, 0.0]]
    u = np.random.default_rng(5).standard_normal((100, 1))
    plant = {"type": "ss", "A": a, "B": b, "C": c, "ts": 0.1}
    ref = pc_response(control.ss(a, b, c, [[0.0]], 0.1), u, 0.1)
    assert rel_err(simulate(plant, u, 0.1).y, ref) < ENGINE_REL_TOL
    with pytest.raises(ConfigError):
        simulate(plant, u, 0.2)
    with pytest.raises(ConfigError):
        discretize(TRMS, 0.1)


def test_mimo_polynomial_layout():
    """Two outputs, two inputs, Box-Jenkins F per input, nk per input."""
    ts = 0.1
    out0 = {"A": [1.0, -0.5], "B": [[1.0, 0.5], [0.2]], "F": [[1.0], [1.0, -0.3]], "nk": [1, 2]}
    out1 = {"B": [[0.0, 0.4], [1.0]], "F": [1.0, 0.2], "nk": 0}
    plant = {"type": "polynomial", "ts": ts, "outputs": [out0, out1]}
    assert (plant_n_inputs(plant), plant_n_outputs(plant)) == (2, 2)
    # the same model written as z-domain transfer functions, by hand:
    # (q^-1 + 0.5 q^-2) / (1 - 0.5 q^-1) = (z + 0.5) / (z^2 - 0.5 z)
    # 0.2 q^-2 / ((1 - 0.5 q^-1)(1 - 0.3 q^-1)) = 0.2 / (z^2 - 0.8 z + 0.15)
    # 0.4 q^-1 / (1 + 0.2 q^-1) = 0.4 / (z + 0.2);  1 / (1 + 0.2 q^-1) = z / (z + 0.2)
    num = [[[1.0, 0.5], [0.2]], [[0.4], [1.0, 0.0]]]
    den = [[[1.0, -0.5, 0.0], [1.0, -0.8, 0.15]], [[1.0, 0.2], [1.0, 0.2]]]
    u = np.random.default_rng(6).standard_normal((300, 2))
    ref = pc_tf_grid(num, den, u, ts, continuous=False)
    assert rel_err(simulate(plant, u, ts).y, ref) < POLY_REL_TOL
    assert rel_err(pc_response(discretize(plant, ts).to_control(), u, ts), ref) < POLY_REL_TOL


def test_tf_delay_shifts_by_whole_samples():
    ts, nd = 0.01, 7
    u = np.random.default_rng(7).standard_normal((500, 1))
    base = {"type": "tf", "num": [2.0, 1.0], "den": [1.0, 3.0, 10.0]}
    y0 = simulate(base, u, ts).y
    y_del = simulate({**base, "delay": nd * ts}, u, ts).y
    np.testing.assert_array_equal(y_del[:nd], 0.0)
    assert rel_err(y_del[nd:], y0[:-nd]) < ENGINE_REL_TOL
    sysd = discretize({**base, "delay": nd * ts}, ts)
    assert sysd.A.shape == (2 + nd, 2 + nd)
    assert rel_err(pc_response(sysd.to_control(), u, ts), y_del) < ENGINE_REL_TOL
    with pytest.raises(ConfigError):
        simulate({**base, "delay": 0.015}, u, ts)


def test_block_engine_matches_plain_recursion():
    rng = np.random.default_rng(8)
    n, nu, ny, N = 4, 2, 3, 1001  # N not a multiple of the block length
    a = rng.standard_normal((n, n))
    a *= 0.95 / np.max(np.abs(np.linalg.eigvals(a)))
    b, c, d = (
        rng.standard_normal((n, nu)),
        rng.standard_normal((ny, n)),
        rng.standard_normal((ny, nu)),
    )
    u, x0 = rng.standard_normal((N, nu)), rng.standard_normal(n)
    y, x_end = simulate_discrete_ss(a, b, c, d, u, x0)
    _, x_mid = simulate_discrete_ss(a, b, c, d, u, x0, state_at=333)
    x, y_ref = x0.copy(), np.empty((N, ny))
    for k in range(N):
        if k == 333:
            assert rel_err(x_mid, x) < ENGINE_REL_TOL
        y_ref[k] = c @ x + d @ u[k]
        x = a @ x + b @ u[k]
    assert rel_err(y, y_ref) < ENGINE_REL_TOL
    assert rel_err(x_end, x) < ENGINE_REL_TOL


def test_plant_union_and_input_checks():
    adapter = TypeAdapter(PlantConfig)
    assert isinstance(adapter.validate_python({"type": "sdof", "m": 1, "k": 1, "c": 0}), SdofPlant)
    assert isinstance(adapter.validate_python(TRMS), PolynomialPlant)
    tf = adapter.validate_python({"type": "tf", "num": [1], "den": [1, 1]})
    assert isinstance(tf, TransferFunctionPlant)
    ss = adapter.validate_python({"type": "ss", "A": [[0]], "B": [[1]], "C": [[1]]})
    assert isinstance(ss, StateSpacePlant)
    assert default_output_quantity(ss) is None
    with pytest.raises(InputDataError):
        simulate(TRMS, np.zeros((10, 2)), 0.2)
    with pytest.raises(InputDataError):
        simulate(TRMS, np.array([0.0, np.nan]), 0.2)
    with pytest.raises(ConfigError):
        simulate({"type": "sdof", "m": 1, "k": 1, "c": 0}, np.zeros(5), 0.0)


@pytest.mark.parametrize(
    "bad",
    [
        {"type": "sdof", "m": -2.0, "k": 6000.0, "c": 5.0},
        {"type": "sdof", "m": 2.0, "k": 0.0, "c": 5.0},
        {"type": "sdof", "m": 2.0, "k": 6000.0, "c": -1.0},
        {"type": "sdof", "m": 2.0, "k": 6000.0, "c": 5.0, "mass": 3.0},
        {"type": "sdof", "m": 2.0, "k": 6000.0, "c": 5.0, "output": "jerk"},
        {"type": "spring", "m": 2.0},
        {"type": "tf", "num": [1.0, 0.0, 0.0], "den": [1.0, 1.0]},
        {"type": "tf", "num": [1.0], "den": [0.0, 1.0]},
        {"type": "tf", "num": [[[1.0], [1.0]]], "den": [[[1.0, 1.0]]]},
        {"type": "tf", "num": [1.0], "den": [1.0, 1.0], "delay": -0.1},
        {"type": "ss", "A": [[1.0, 0.0]], "B": [[1.0]], "C": [[1.0]]},
        {"type": "ss", "A": [[1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0, 0.0]]},
        {"type": "polynomial", "A": [1.0, -0.5], "B": [1.0]},
        {"type": "polynomial", "ts": 0.1, "A": [2.0, -0.5], "B": [1.0]},
        {"type": "polynomial", "ts": 0.1, "A": [1.0]},
        {"type": "polynomial", "ts": 0.1, "B": [1.0], "nk": -1},
        {"type": "polynomial", "ts": 0.1, "B": [[1.0], [1.0]], "nk": [1]},
        {"type": "polynomial", "ts": 0.1, "B": [1.0], "outputs": [{"B": [1.0]}]},
        {"type": "polynomial", "ts": 0.1, "outputs": [{"B": [1.0]}, {"B": [[1.0], [2.0]]}]},
    ],
)
def test_invalid_plants_are_rejected(bad):
    with pytest.raises(ValidationError):
        TypeAdapter(PlantConfig).validate_python(bad)
