"""Offsets: the estimation data's means removed by default, stored in the model, applied when it
simulates or predicts other records; per-record mean removal as an option; old artifacts."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.signal import lfilter

from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.model_io import read_model, write_model
from sysdiag.data import Channel, IOData
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.diagnose import diagnose
from sysdiag.errors import InputDataError
from sysdiag.identify.config import IdentifyConfig, PreprocessConfig
from sysdiag.identify.preprocess import NO_PREPROCESSING, prepare_record, preprocess_records
from sysdiag.identify.registry import fit
from sysdiag.model.simulate import predict, residuals, simulate
from sysdiag.validation.config import ValidateConfig
from sysdiag.validation.signals import benchmark_metrics, fit_metrics

U_MEAN, Y_MEAN = 3.0, -2.0
#: Plant ``y - y0 = 0.5 q^-1 / (1 - 0.8 q^-1) (u - u0) + e`` about (u0, y0) = (3, -2), white
#: output noise ``e``: an output-error plant.
B, A, NOISE_STD, N = [0.0, 0.5], [1.0, -0.8], 0.02, 2000
#: The stored offsets are the data's means up to the rounding of two mean computations.
MEAN_TOL = 1e-12
#: Simulation fit of another record with the same levels (the brief's bar: > 95 %).
MIN_FIT_PERCENT = 95.0
#: Exact identities of the offset arithmetic (floating point only).
EXACT_TOL = 1e-12
CHANNELS = ([Channel("u", "V")], [Channel("y", "m")])


def _record(seed: int, y_shift: float = 0.0, u_mean: float = U_MEAN) -> IOData:
    rng = np.random.default_rng(seed)
    du = rng.standard_normal(N)
    du -= du.mean()  # the record starts at rest at its mean input: the operating point
    y = Y_MEAN + lfilter(B, A, du) + NOISE_STD * rng.standard_normal(N) + y_shift
    return IOData((u_mean + du)[:, None], y[:, None], 0.1, *CHANNELS)


OE = IdentifyConfig(structure="oe", nb=1, nf=1, nk=1)


def test_stored_offsets_are_the_estimation_means_and_another_record_fits():
    train, other = _record(1), _record(2)
    model = fit(train, OE).model
    assert model.offsets["u"] == pytest.approx([train.u.mean()], abs=MEAN_TOL)
    assert model.offsets["y"] == pytest.approx([train.y.mean()], abs=MEAN_TOL)
    metrics = fit_metrics(model, other, ValidateConfig(initial_state="zero"))
    assert metrics["simulation_percent"][0] > MIN_FIT_PERCENT
    # Without mean removal the same structure has no level to fall back on.
    raw = fit(train, OE.model_copy(update={"preprocess": NO_PREPROCESSING})).model
    assert raw.offsets == {"u": [0.0], "y": [0.0]}
    worse = fit_metrics(raw, other, ValidateConfig(initial_state="zero"))
    assert worse["simulation_percent"][0] < metrics["simulation_percent"][0]


def test_simulate_and_predict_apply_the_offsets_exactly():
    model = fit(_record(3), OE).model
    data = _record(4)
    u0, y0 = model.offset_arrays()
    dev = IOData(data.u - u0, data.y - y0, data.ts, *CHANNELS)
    plain = model.without_offsets()
    for mode in ("zero", "estimate"):
        np.testing.assert_allclose(
            simulate(model, data, initial_state=mode),
            simulate(plain, dev, initial_state=mode) + y0,
            rtol=0,
            atol=EXACT_TOL,
        )
        np.testing.assert_allclose(
            residuals(model, data, mode), residuals(plain, dev, mode), rtol=0, atol=EXACT_TOL
        )
    np.testing.assert_allclose(
        predict(model, data, 3), predict(plain, dev, 3) + y0, rtol=0, atol=EXACT_TOL
    )


def test_several_records_share_their_pooled_means():
    a, b = _record(5), _record(6, y_shift=1.0)
    processed, steps, offsets = preprocess_records([a, b], PreprocessConfig())
    pooled_y = np.concatenate([a.y, b.y]).mean()
    assert offsets["y"] == pytest.approx([pooled_y], abs=MEAN_TOL)
    assert steps[0]["remove_mean"]["y"] == steps[1]["remove_mean"]["y"]
    assert np.mean(np.concatenate([p.y for p in processed])) == pytest.approx(0, abs=MEAN_TOL)
    *_, none = preprocess_records([a], NO_PREPROCESSING)
    assert none == {"u": [0.0], "y": [0.0]}


def test_prepare_record_modes():
    model = fit(_record(7), OE).model
    data = _record(8, y_shift=0.5)
    view, same, info = prepare_record(model, data, PreprocessConfig(), "model")
    assert view is model and info["mode"] == "model" and info["y"] == model.offsets["y"]
    np.testing.assert_array_equal(same.y, data.y)
    view, centred, info = prepare_record(model, data, PreprocessConfig(), "record")
    assert not view.has_offsets and info["y"] == pytest.approx([data.y.mean()])
    assert centred.y.mean() == pytest.approx(0, abs=MEAN_TOL)
    view, raw, info = prepare_record(model, data, PreprocessConfig(), "none")
    assert not view.has_offsets and info["y"] is None
    np.testing.assert_array_equal(raw.y, data.y)


def test_a_band_pass_prefilter_keeps_the_models_levels():
    cfg = PreprocessConfig(prefilter=(0.05, 2.0))
    model = fit(_record(9), OE.model_copy(update={"preprocess": cfg})).model
    _, ready, _ = prepare_record(model, _record(10), cfg, "model")
    # The filtered deviations are about the model's level, not the band-pass's zero.
    assert ready.y.mean() == pytest.approx(model.offsets["y"][0], abs=5 * NOISE_STD)


def test_old_artifact_without_offsets_reads_as_zero_offsets(tmp_path):
    model = fit(_record(11), OE).model
    path = tmp_path / "old.json"
    write_model(path, model, make_envelope("model"))
    payload = json.loads(path.read_text())
    del payload["offsets"]
    path.write_text(json.dumps(payload))
    old, _ = read_model(path)
    assert old.offsets is None and not old.has_offsets
    data = _record(12)
    np.testing.assert_array_equal(simulate(old, data), simulate(old.without_offsets(), data))
    # An old model whose means were removed is validated per record, as it was then.
    view, ready, info = prepare_record(old, data, PreprocessConfig(), "model")
    assert info["mode"] == "record" and "older sysdiag" in info["note"]
    assert ready.y.mean() == pytest.approx(0, abs=MEAN_TOL)


def test_offsets_round_trip_and_malformed_offsets_are_refused(tmp_path):
    model = fit(_record(13), OE).model
    path = tmp_path / "m.json"
    write_model(path, model, make_envelope("model"))
    back, _ = read_model(path)
    for key in ("u", "y"):
        assert back.offsets[key] == pytest.approx(model.offsets[key])
    payload = json.loads(path.read_text())
    payload["offsets"]["y"] = [1.0, 2.0]
    path.write_text(json.dumps(payload))
    with pytest.raises(InputDataError, match=r"field 'offsets.y' must be a list of 1 finite"):
        read_model(path)
    payload["offsets"] = {"u": ["3.0"], "y": [0.0]}
    path.write_text(json.dumps(payload))
    with pytest.raises(InputDataError, match=r"field 'offsets.u'"):
        read_model(path)


def test_benchmark_figure_is_zero_state_after_the_transient():
    model = fit(_record(14), OE).model
    data = _record(15)
    bench = benchmark_metrics(model, data)
    k = bench["discarded_samples"]
    assert 0 < k < N // 2
    y_sim = simulate(model, data, initial_state="zero")
    rms = float(np.sqrt(np.mean((data.y[k:] - y_sim[k:]) ** 2)))
    assert bench["rms_simulation"][0] == pytest.approx(rms, rel=EXACT_TOL)
    assert bench["initial_state"] == "zero" and "transient discarded" in bench["label"]
    metrics = fit_metrics(model, data, ValidateConfig())
    assert metrics["simulation_label"] == "initial state estimated from the output"
    assert metrics["benchmark"] == bench


@pytest.fixture(scope="module")
def baseline():
    return fit(_record(20), OE).model


#: A sensor bias of this many noise standard deviations is seen in a 2000-sample record.
BIAS_STD = 0.5
#: With each record's own means removed, at most this share of the bias is left in the errors.
HIDDEN_SHARE = 0.5


def test_diagnosis_judges_levels_against_the_baselines_offsets(baseline):
    healthy = _record(21)
    biased = _record(22, y_shift=BIAS_STD * NOISE_STD)
    diag = diagnose(baseline, [("healthy", healthy), ("biased", biased)], DiagnoseConfig())
    ok, bad = diag.datasets
    assert ok.verdict == "healthy", ok.alarms()
    assert bad.verdict == "fault" and "sensor_bias" in {f.kind for f in bad.faults}
    (bias,) = [f for f in bad.faults if f.kind == "sensor_bias"]
    assert bias.value_ci95[0] < BIAS_STD * NOISE_STD < bias.value_ci95[1]
    assert bad.info["offsets"]["mode"] == "model"
    assert bad.detectors["mean"].details["mean"][0] == pytest.approx(bias.value, rel=0.01)
    # Removing each record's own means removes the bias with them.
    per_record = diagnose(baseline, [("biased", biased)], DiagnoseConfig(offsets="record"))
    left = per_record.datasets[0].detectors["mean"].details["mean"][0]
    assert abs(left) < HIDDEN_SHARE * BIAS_STD * NOISE_STD
