"""The frf artifact: round trip, refusal of other kinds, determinism, pandas readability."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from sysdiag.artifacts.dataset import write_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.frf_io import format_frf_csv, read_frf, write_frf
from sysdiag.artifacts.model_io import write_model
from sysdiag.data import Channel, IOData
from sysdiag.errors import InputDataError, OutputPathError
from sysdiag.frequency import model_frequency_response, spectral_estimate
from sysdiag.model.types import Model, PolyBlock

ROUND_TRIP_RTOL = 1e-12  # relative, on every float of the response and its band
TS = 0.01
A = [1.0, -1.6, 0.9]


def _channels(names, role, unit="V"):
    return [Channel(n, unit, "other", role) for n in names]


def _model(ny: int = 1, nu: int = 1) -> Model:
    blocks = [
        PolyBlock(
            A, [[0.0, 1.0 + i, 0.5 * j] for j in range(nu)], [1.0], [1.0], [[1.0]] * nu, [0] * nu
        )
        for i in range(ny)
    ]
    n_par = sum(b.parameter_vector().size for b in blocks)
    rng = np.random.default_rng(1)
    root = 1e-3 * rng.standard_normal((n_par, n_par))
    return Model(
        "arx",
        TS,
        _channels([f"u{j}" for j in range(nu)], "input"),
        _channels([f"y{i}" for i in range(ny)], "output"),
        poly=blocks,
        covariance=root @ root.T,
    )


def _data(ny: int = 1, nu: int = 1, n: int = 4096) -> IOData:
    from scipy import signal

    rng = np.random.default_rng(2)
    u = rng.standard_normal((n, nu))
    y = np.zeros((n, ny))
    for i in range(ny):
        for j in range(nu):
            y[:, i] += signal.lfilter([0.0, 1.0 + i, 0.5 * j], A, u[:, j])
    y += 0.1 * rng.standard_normal(y.shape)
    ins = _channels([f"u{j}" for j in range(nu)], "input")
    outs = _channels([f"y{i}" for i in range(ny)], "output")
    return IOData(u, y, TS, ins, outs)


def _envelope() -> dict:
    return make_envelope("frf", [], {"bode": {"n_points": 64}}, seed=0)


def _assert_same(a, b) -> None:
    np.testing.assert_allclose(b.freq_hz, a.freq_hz, rtol=ROUND_TRIP_RTOL, atol=0)
    scale = np.abs(a.response)
    np.testing.assert_array_less(np.abs(b.response - a.response), ROUND_TRIP_RTOL * scale + 1e-300)
    for name in (
        "std_mag",
        "std_phase",
        "mag_db_low",
        "mag_db_high",
        "phase_deg_low",
        "phase_deg_high",
        "coherence",
        "multiple_coherence",
    ):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_allclose(y, x, rtol=ROUND_TRIP_RTOL, atol=0, err_msg=name)
    if a.band_valid is not None:
        np.testing.assert_array_equal(b.band_valid, a.band_valid)
    assert (b.method, b.inputs, b.outputs) == (a.method, a.inputs, a.outputs)
    assert (b.band_method, b.confidence, b.ts) == (a.band_method, a.confidence, a.ts)


@pytest.mark.parametrize("shape", [(1, 1), (2, 2)])
def test_round_trip_model_response(tmp_path, shape):
    fr = model_frequency_response(_model(*shape), np.geomspace(0.05, 50.0, 64))
    path = write_frf(tmp_path / "frf.csv", fr, _envelope())
    back, env = read_frf(path)
    _assert_same(fr, back)
    assert env == _envelope() and back.info["role"] == "model"
    assert back.info["structure"] == "arx"


@pytest.mark.parametrize("shape", [(1, 1), (2, 2)])
def test_round_trip_data_estimate(tmp_path, shape):
    fr = spectral_estimate(_data(*shape), "h1", nperseg=256)
    path = write_frf(tmp_path / "d.csv", fr, _envelope(), role="data", companion="frf.csv")
    back, _ = read_frf(path)
    _assert_same(fr, back)
    assert back.info["companion"] == "frf.csv" and back.info["nperseg"] == 256


def test_readable_by_pandas_with_units_in_column_names(tmp_path):
    fr = model_frequency_response(_model(), np.geomspace(0.05, 50.0, 16))
    path = write_frf(tmp_path / "frf.csv", fr, _envelope())
    frame = pd.read_csv(path, comment="#")
    assert list(frame.columns[:6]) == [
        "freq_hz",
        "mag_db_y0_V/u0_V",
        "phase_deg_y0_V/u0_V",
        "real_y0_V/u0_V",
        "imag_y0_V/u0_V",
        "coherence_y0_V/u0_V",
    ]
    assert frame["coherence_y0_V/u0_V"].isna().all()
    np.testing.assert_allclose(frame["mag_db_y0_V/u0_V"], fr.magnitude_db()[:, 0, 0], rtol=1e-12)


def test_byte_identical_for_the_same_response(tmp_path):
    fr = spectral_estimate(_data(), "h1", nperseg=256)
    a = write_frf(tmp_path / "a.csv", fr, _envelope()).read_bytes()
    b = write_frf(tmp_path / "b.csv", fr, _envelope()).read_bytes()
    assert a == b
    assert format_frf_csv(fr, _envelope()).encode() == a


def test_refuses_other_artifact_kinds(tmp_path):
    model = _model()
    write_model(tmp_path / "model.json", model, make_envelope("model"))
    data = _data(n=64)
    write_dataset(tmp_path / "data.csv", data, make_envelope("dataset"))
    write_dataset(tmp_path / "data.h5", data, make_envelope("dataset"))
    (tmp_path / "plain.csv").write_text("freq_hz,mag\n1,2\n")
    expected = {
        "model.json": "is a model artifact, expected a frf",
        "data.csv": "is a dataset artifact, expected a frf",
        "data.h5": "is a dataset artifact, expected a frf",
        "plain.csv": "is not a sysdiag frf artifact",
        "missing.csv": "no such file",
    }
    for name, text in expected.items():
        with pytest.raises(InputDataError) as info:
            read_frf(tmp_path / name)
        line = info.value.one_line()
        assert text in line and name in line and "\n" not in line


def test_refuses_frf_header_with_another_kind(tmp_path):
    fr = model_frequency_response(_model(), np.geomspace(0.05, 50.0, 8))
    text = format_frf_csv(fr, _envelope()).replace('"kind":"frf"', '"kind":"params"', 1)
    (tmp_path / "f.csv").write_text(text)
    with pytest.raises(InputDataError, match="is a params artifact, expected a frf"):
        read_frf(tmp_path / "f.csv")


def test_missing_column_is_one_clear_error(tmp_path):
    fr = model_frequency_response(_model(), np.geomspace(0.05, 50.0, 8))
    text = format_frf_csv(fr, _envelope()).replace("imag_y0_V/u0_V", "imaginary", 1)
    (tmp_path / "f.csv").write_text(text)
    with pytest.raises(InputDataError, match="frf columns do not match its header"):
        read_frf(tmp_path / "f.csv")


def test_writer_wants_csv(tmp_path):
    fr = model_frequency_response(_model(), np.geomspace(0.05, 50.0, 8))
    with pytest.raises(OutputPathError, match=r"\.csv"):
        write_frf(tmp_path / "f.json", fr, _envelope())
    assert list(tmp_path.iterdir()) == []
