"""``validate`` of a long record in one pass over its blocks equals the in-memory validation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from sysdiag.artifacts.dataset import write_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.stream import RecordStream
from sysdiag.data import Channel, IOData
from sysdiag.model.simulate import STREAM_FIRST_BLOCK_MIN
from sysdiag.model.types import Model, PolyBlock
from sysdiag.stats.whiteness import autocorrelation
from sysdiag.validation.config import ValidateConfig
from sysdiag.validation.residuals import crosscorrelation
from sysdiag.validation.streamed import LagProducts, StreamedRecord, _SegmentView, streamed_note
from sysdiag.validation.validate import validate

#: Sums accumulated block by block against two-pass in-memory sums: rounding only.
STREAM_TOL = 1e-9
TS = 0.01
N = 3 * STREAM_FIRST_BLOCK_MIN + 4321
BLOCK = STREAM_FIRST_BLOCK_MIN + 7
A2 = [1.0, -1.6, 0.8]
B2 = [0.5, 0.2]


def _model(structure="armax") -> Model:
    block = PolyBlock(A2, [B2], [1.0, 0.3] if structure == "armax" else [1.0], [1.0], [[1.0]], [1])
    ch_u = [Channel("force", "N", "force", "input")]
    ch_y = [Channel("disp", "mm", "displacement", "output")]
    return Model(structure, TS, ch_u, ch_y, poly=[block], offsets={"u": [0.3], "y": [2.0]})


def _data(seed: int, wrong: float = 0.0) -> IOData:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(N) + 0.3
    e = 0.05 * rng.standard_normal(N)
    y = lfilter([0.0, *B2], A2, u - 0.3) * (1 + wrong) + lfilter([1.0, 0.3], A2, e) + 2.0
    m = _model()
    return IOData(u[:, None], y[:, None], TS, m.inputs, m.outputs)


def _compare(a, b, path="report"):
    if isinstance(a, dict):
        assert set(a) == set(b), path
        for k in a:
            _compare(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list | tuple) and not (a and isinstance(a[0], float | int)):
        assert len(a) == len(b), path
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _compare(x, y, f"{path}[{k}]")
    elif isinstance(a, bool | str) or a is None:
        assert a == b, path
    else:
        x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        scale = max(float(np.nanmax(np.abs(y))) if y.size else 0.0, 1e-300)
        np.testing.assert_allclose(x, y, rtol=STREAM_TOL, atol=STREAM_TOL * scale, err_msg=path)


def _streamed(tmp_path, data: IOData, name: str) -> StreamedRecord:
    path = tmp_path / f"{name}.h5"
    write_dataset(path, data, make_envelope("dataset"))
    return StreamedRecord(RecordStream(path, block_samples=BLOCK))


@pytest.mark.parametrize("initial_state", ["estimate", "zero"])
@pytest.mark.parametrize("horizon", [1, 4])
def test_streamed_validation_equals_in_memory(tmp_path, initial_state, horizon):
    model = _model()
    est, val = _data(1), _data(2, wrong=0.02)
    cfg = ValidateConfig(initial_state=initial_state, horizon=horizon, max_lag=20)
    ref = validate(model, [val], cfg, est, ["val"], "est")
    got = validate(model, [_streamed(tmp_path, val, "val")], cfg,
                   _streamed(tmp_path, est, "est"), ["val"], "est")  # fmt: skip
    got_d, ref_d = got.to_dict(), ref.to_dict()
    notes = got_d.pop("notes")
    assert notes == ref_d.pop("notes") + [streamed_note("val"), streamed_note("est")]
    _compare(got_d, ref_d)
    assert got.verdict == ref.verdict
    _compare(got.sampling, ref.sampling)
    for r in got.datasets:  # the plots get a bounded slice
        assert (
            r.series["y"].shape[0] <= 20_000 and r.series["time"].shape == r.series["y"][:, 0].shape
        )


def test_lag_products_equal_two_pass_correlations():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((5000, 2)) + [5.0, -2.0]
    x[:, 1] += 0.5 * np.roll(x[:, 0], 2)
    lp = LagProducts(2, 7)
    for k in range(0, 5000, 333):
        lp.update(x[k : k + 333])
    seg = _SegmentView(lp, 0, 1)
    np.testing.assert_allclose(seg.acf(7), autocorrelation(x[:, 0], 7), rtol=STREAM_TOL, atol=1e-12)
    np.testing.assert_allclose(
        seg.ccf(0, 7), crosscorrelation(x[:, 0], x[:, 1], 7), rtol=STREAM_TOL, atol=1e-12
    )
    np.testing.assert_allclose(
        seg.input_acf(0, 7), autocorrelation(x[:, 1], 7), rtol=STREAM_TOL, atol=1e-12
    )


def test_run_validate_streams_a_long_record(tmp_path, monkeypatch):
    import sysdiag.artifacts.stream as stream
    from sysdiag.artifacts.model_io import write_model
    from sysdiag.config.schema import SysdiagConfig
    from sysdiag.pipeline.validate import run_validate

    model = _model()
    path = tmp_path / "model.json"
    write_model(path, model, make_envelope("model"))
    data_path = tmp_path / "val.h5"
    write_dataset(data_path, _data(2), make_envelope("dataset"))
    cfg = SysdiagConfig()
    ref = run_validate(cfg, path, [data_path], tmp_path / "ref.json")["payload"]
    monkeypatch.setattr(stream, "LONG_RECORD_SAMPLES", N // 2)
    out = run_validate(cfg, path, [data_path], tmp_path / "got.json")
    assert out["report"].datasets[0].series["y"].shape[0] == 20_000 < N  # streamed
    got = out["payload"]
    for key in ("verdict", "tests", "datasets", "sampling", "offsets"):
        _compare(got[key], ref[key], key)
