"""The innovations-form realisation of any model and the MATLAB export read back (issue 12, 5).

A MIMO polynomial model used to reach python-control's tf -> ss, which needs Slycot; the
realisation is now sysdiag's own (:mod:`sysdiag.model.realize`) and the ``.mat`` carries the
model JSON, so ``read_model`` reads it back exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.io

from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.model_io import MAT_MODEL_VAR, export_mat, read_model, read_model_mat
from sysdiag.data import Channel
from sysdiag.errors import InputDataError
from sysdiag.frequency.model import model_frequency_response, state_space_response
from sysdiag.model.realize import noise_transfer, observer_block, realize
from sysdiag.model.types import Model, PolyBlock, StateSpaceBlock

#: The realisation reproduces G and H to rounding (observed ~5e-15 at these orders).
RESPONSE_RTOL = 1e-10
#: Read-back parameters equal the exported model's (rounded to 12 digits in the JSON).
PARAM_RTOL = 1e-10
TS = 0.1


def _stable(rng, n: int, radius: float) -> np.ndarray:
    """A monic polynomial in q^-1 of degree n with roots of modulus `radius` (complex pairs)."""
    angles = rng.uniform(0.2, 2.8, n // 2)
    roots = np.concatenate([radius * np.exp(1j * angles), radius * np.exp(-1j * angles)])
    if n % 2:
        roots = np.append(roots, radius / 2)
    return np.real(np.poly(roots)) if n else np.ones(1)


def _block(rng, na, nb, nc, nd, nf, nk) -> PolyBlock:
    return PolyBlock(
        _stable(rng, na, 0.95),
        [rng.standard_normal(m) for m in nb],
        _stable(rng, nc, 0.5),
        _stable(rng, nd, 0.7),
        [_stable(rng, m, 0.8) for m in nf],
        nk,
    )


def _channels(n: int, role: str) -> list[Channel]:
    unit = "N" if role == "input" else "°C"  # a non-ASCII unit must survive the export
    return [Channel(f"{role[0]}{k + 1}", unit, "other", role) for k in range(n)]


#: (structure, per-output block orders (na, nb, nc, nd, nf, nk)) over two inputs.
CASES = {
    "arx": [(4, [4, 3], 0, 0, [0, 0], [1, 2]), (3, [2, 2], 0, 0, [0, 0], [0, 1])],
    "armax": [(4, [4, 3], 2, 0, [0, 0], [1, 2]), (2, [2, 2], 5, 0, [0, 0], [0, 1])],
    "oe": [(0, [3, 3], 0, 0, [2, 2], [1, 1]), (0, [2, 2], 0, 0, [2, 3], [1, 0])],
    "bj": [(0, [3, 3], 2, 2, [2, 2], [1, 1]), (0, [2, 2], 1, 3, [2, 3], [3, 0])],
    "poly": [(2, [3, 3], 2, 2, [2, 2], [1, 1]), (1, [2, 1], 1, 3, [2, 0], [3, 0])],
}


def _model(structure: str, seed: int = 0, ny: int = 2) -> Model:
    rng = np.random.default_rng(seed)
    blocks = [_block(rng, *orders) for orders in CASES[structure][:ny]]
    n = sum(b.parameter_vector().size for b in blocks)
    m = rng.standard_normal((n, n))
    return Model(
        structure,
        TS,
        _channels(2, "input"),
        _channels(ny, "output"),
        poly=blocks,
        noise_variance=rng.uniform(0.1, 1.0, ny),
        covariance=1e-4 * (m @ m.T),
        fit={"fit_percent": [90.0] * ny},
        info={"method": "test"},
    )


def _ss_model(seed: int = 0, with_k: bool = True) -> Model:
    rng = np.random.default_rng(seed)
    a = np.diag([0.9, 0.5, -0.3, 0.7]) + 0.05 * rng.standard_normal((4, 4))
    k = 0.1 * rng.standard_normal((4, 2)) if with_k else None
    ss = StateSpaceBlock(
        a, rng.standard_normal((4, 2)), rng.standard_normal((2, 4)), np.zeros((2, 2)), k
    )
    return Model(
        "ss",
        TS,
        _channels(2, "input"),
        _channels(2, "output"),
        ss=ss,
        noise_variance=np.array([[0.5, 0.1], [0.1, 0.3]]),
    )


def _z(model: Model) -> tuple[np.ndarray, np.ndarray]:
    freq = np.linspace(0.0, 0.5 / model.ts, 301)
    return freq, np.exp(2j * np.pi * freq * model.ts)


def _noise_response(model: Model, z: np.ndarray) -> np.ndarray:
    """``diag(C_i / (A_i D_i))`` straight from the polynomials."""
    zinv, ny = 1.0 / z, model.n_outputs
    pv = np.polynomial.polynomial.polyval
    h = np.zeros((z.size, ny, ny), dtype=complex)
    for i, b in enumerate(model.poly):
        h[:, i, i] = pv(zinv, b.C) / (pv(zinv, b.A) * pv(zinv, b.D))
    return h


def _rel(got: np.ndarray, want: np.ndarray) -> float:
    mask = np.abs(want) > 0
    assert np.all(got[~mask] == 0)
    return float(np.max(np.abs(got[mask] - want[mask]) / np.abs(want[mask])))


@pytest.mark.parametrize("structure", sorted(CASES))
@pytest.mark.parametrize("ny", [1, 2])
def test_realization_reproduces_the_transfer_and_noise_models(structure, ny):
    model = _model(structure, seed=3, ny=ny)
    freq, z = _z(model)
    ss = realize(model)
    g = state_space_response(ss.A, ss.B, ss.C, ss.D, z)
    want = model_frequency_response(model, freq, band=None).response
    assert _rel(g, want) < RESPONSE_RTOL
    h = state_space_response(ss.A, ss.K, ss.C, np.eye(ny), z)
    assert _rel(h, _noise_response(model, z)) < RESPONSE_RTOL


def test_arx_and_armax_rows_share_their_denominator():
    """One observer block per row: n_i = max(na, nk + nb - 1, nc), the minimal row order."""
    for structure in ("arx", "armax"):
        model = _model(structure)
        expect = 0
        for b in model.poly:
            o = b.poly_orders
            expect += max(o.na, o.nc, *(k + n - 1 for k, n in zip(o.nk, o.nb, strict=True)))
        assert realize(model).A.shape == (expect, expect)


def test_oe_without_noise_dynamics_has_no_noise_states():
    model = _model("oe")
    ss = realize(model)
    assert np.all(ss.K == 0)
    orders = [b.poly_orders for b in model.poly]
    expect = sum(
        max(nf, nk + nb - 1) for o in orders for nb, nf, nk in zip(o.nb, o.nf, o.nk, strict=True)
    )
    assert ss.A.shape[0] == expect


def test_an_input_left_out_adds_no_state_and_no_response():
    """``nb_j = 0`` (input j excluded from the output) is a zero pair, not a block of states."""
    rng = np.random.default_rng(1)
    blocks = [_block(rng, 2, [2, 0], 1, 0, [0, 0], [1, 4])]
    model = Model("armax", TS, _channels(2, "input"), _channels(1, "output"), poly=blocks)
    ss = realize(model)
    assert ss.A.shape == (2, 2) and np.all(ss.B[:, 1] == 0) and ss.D[0, 1] == 0
    _, z = _z(model)
    g = state_space_response(ss.A, ss.B, ss.C, ss.D, z)[:, 0, 0]
    pv, zinv = np.polynomial.polynomial.polyval, 1.0 / z
    b = blocks[0]
    want = zinv * pv(zinv, b.B[0]) / pv(zinv, b.A)
    assert np.max(np.abs(g - want) / np.abs(want)) < RESPONSE_RTOL


def test_observer_block_is_a_static_gain_without_dynamics():
    a, b, c, d = observer_block(np.ones(1), [np.array([2.5]), np.array([-1.0])])
    assert a.shape == (0, 0) and b.shape == (0, 2) and c.shape == (1, 0)
    np.testing.assert_array_equal(d, [[2.5, -1.0]])


def test_noise_transfer_of_polynomial_and_state_space_models():
    model = _model("bj")
    _, z = _z(model)
    grid = noise_transfer(model)
    h = np.stack([[np.polyval(n, z) / np.polyval(d, z) for n, d in row] for row in grid]).transpose(
        2, 0, 1
    )
    assert _rel(h, _noise_response(model, z)) < RESPONSE_RTOL
    ssm = _ss_model()
    ss = ssm.ss
    want = state_space_response(ss.A, ss.K, ss.C, np.eye(2), z)
    h = np.stack(
        [[np.polyval(n, z) / np.polyval(d, z) for n, d in row] for row in noise_transfer(ssm)]
    ).transpose(2, 0, 1)
    assert np.max(np.abs(h - want)) < RESPONSE_RTOL * np.max(np.abs(want))


def test_state_space_model_is_its_own_realization():
    model = _ss_model(with_k=False)
    ss = realize(model)
    for name in "ABCD":
        np.testing.assert_array_equal(getattr(ss, name), getattr(model.ss, name))
    np.testing.assert_array_equal(ss.K, np.zeros((4, 2)))


@pytest.mark.parametrize("structure", ["arx", "bj", "ss"])
def test_mat_export_reads_back_exactly(tmp_path, structure):
    model = _ss_model() if structure == "ss" else _model(structure)
    envelope = make_envelope("model", config={"identify": {"structure": structure}})
    path = export_mat(tmp_path / "m.mat", model, envelope)
    back, env = read_model_mat(path)
    assert env == envelope
    assert back.structure == model.structure and back.ts == model.ts
    assert [c.to_dict() for c in back.inputs] == [c.to_dict() for c in model.inputs]
    assert [c.to_dict() for c in back.outputs] == [c.to_dict() for c in model.outputs]
    np.testing.assert_allclose(back.parameter_vector(), model.parameter_vector(), rtol=PARAM_RTOL)
    np.testing.assert_allclose(back.noise_variance, model.noise_variance, rtol=PARAM_RTOL)
    if model.covariance is not None:
        np.testing.assert_allclose(back.covariance, model.covariance, rtol=PARAM_RTOL)
    else:
        np.testing.assert_allclose(back.ss.A, model.ss.A, rtol=PARAM_RTOL)
    again, env2 = read_model(path)  # the readers every command uses take the .mat too
    np.testing.assert_array_equal(again.parameter_vector(), back.parameter_vector())
    assert env2 == envelope


def test_mat_variables_for_matlab(tmp_path):
    model = _model("bj")
    content = scipy.io.loadmat(export_mat(tmp_path / "m.mat", model))
    assert content["num"].shape == (2, 2) and content["noise_num"].shape == (2, 2)
    assert [c[0].item() for c in content["OutputUnit"]] == ["°C", "°C"]
    assert [c[0].item() for c in content["InputName"]] == ["i1", "i2"]
    np.testing.assert_allclose(np.diag(content["NoiseVariance"]), model.noise_variance)
    nb = content["orders"]["nb"][0, 0]
    np.testing.assert_array_equal(nb, [[3, 3], [2, 2]])
    assert content["ParameterValues"].shape == (model.parameter_vector().size, 1)
    # the noise model cells are C_i / (A_i D_i)
    _, z = _z(model)
    n, d = content["noise_num"][1, 1].ravel(), content["noise_den"][1, 1].ravel()
    h = _noise_response(model, z)[:, 1, 1]
    assert np.max(np.abs(np.polyval(n, z) / np.polyval(d, z) - h) / np.abs(h)) < RESPONSE_RTOL


def test_mat_export_is_byte_identical(tmp_path):
    model = _model("armax")
    a = export_mat(tmp_path / "a.mat", model, make_envelope("model"))
    b = export_mat(tmp_path / "b.mat", model, make_envelope("model"))
    assert a.read_bytes() == b.read_bytes()


def test_foreign_mat_is_refused_in_one_line(tmp_path):
    path = tmp_path / "other.mat"
    scipy.io.savemat(path, {"A": np.eye(2), "Ts": 0.1})
    with pytest.raises(InputDataError, match="needs the model JSON written by sysdiag identify"):
        read_model(path)
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"not a mat file at all" * 10)
    with pytest.raises(InputDataError, match="not a readable MAT-file") as info:
        read_model(junk)
    assert "\n" not in str(info.value)


def test_mat_whose_json_is_broken_or_of_another_kind_is_refused(tmp_path):
    path = tmp_path / "m.mat"
    scipy.io.savemat(path, {MAT_MODEL_VAR: "{not json"})
    with pytest.raises(InputDataError, match="is not JSON"):
        read_model_mat(path)
    content = scipy.io.loadmat(export_mat(path, _model("arx")))
    text = str(content[MAT_MODEL_VAR].item()).replace('"kind":"model"', '"kind":"frf"')
    scipy.io.savemat(
        path, {**{k: v for k, v in content.items() if not k.startswith("__")}, MAT_MODEL_VAR: text}
    )
    with pytest.raises(InputDataError, match="expected a model"):
        read_model_mat(path)


def test_mat_whose_matrices_were_edited_is_refused(tmp_path):
    path = export_mat(tmp_path / "m.mat", _model("arx"))
    content = {k: v for k, v in scipy.io.loadmat(path).items() if not k.startswith("__")}
    content["A"] = content["A"] * 1.01
    scipy.io.savemat(path, content)
    with pytest.raises(InputDataError, match="variable 'A' does not match the model JSON"):
        read_model_mat(path)
