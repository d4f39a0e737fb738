"""Welch spectra of long records accumulated block by block equal the in-memory ones and scipy."""

import numpy as np
import pytest
from scipy import signal

from sysdiag.artifacts.dataset import write_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.stream import RecordStream
from sysdiag.data import IOData
from sysdiag.errors import ConfigError
from sysdiag.frequency.spectra import welch_spectra
from sysdiag.frequency.spectral import spectral_estimate
from sysdiag.frequency.streamed import (
    STREAM_SEGMENT_BASIS,
    WelchAccumulator,
    default_stream_segment,
    streamed_spectral_estimate,
    streamed_welch_spectra,
)

#: Same segments, same kernels, another grouping of the FFT calls: rounding only.
STREAM_RTOL = 1e-12
#: scipy sums the segments in another order (and divides before summing): rounding too.
SCIPY_RTOL = 1e-12
N = 20_000
TS = 0.01


def _close(actual, desired, rtol=STREAM_RTOL):
    """Equal to ``rtol`` relative to the largest value (a near-zero bin has no digits to keep)."""
    desired = np.asarray(desired)
    atol = rtol * float(np.nanmax(np.abs(desired[np.isfinite(desired)])))
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=atol)


def _record(n=N, seed=0, ny=2) -> IOData:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((n, 1)) + 0.3
    b, a = signal.butter(2, 0.2)
    y = np.column_stack([signal.lfilter(b, a, u[:, 0]) + 0.1 * rng.standard_normal(n)
                         for _ in range(ny)])  # fmt: skip
    return IOData(u, y + 1.0, TS)


@pytest.fixture
def files(tmp_path):
    out = []
    for k in range(2):
        data = _record(N - 3000 * k, seed=k)
        path = tmp_path / f"r{k}.h5"
        write_dataset(path, data, make_envelope("dataset"))
        out.append((path, data))
    return out


@pytest.mark.parametrize(
    ("block", "nperseg", "noverlap", "detrend", "jit"),
    [
        (3000, 1024, 512, "constant", False),
        (700, 1024, 700, "constant", False),  # blocks shorter than a segment
        (4096, 1000, 0, "linear", False),
        (2500, 512, 384, False, None),  # compiled when numba is there
    ],
)
def test_streamed_welch_equals_in_memory(files, block, nperseg, noverlap, detrend, jit):
    path, data = files[0]
    streams = [RecordStream(path, block_samples=block)]
    sp = streamed_welch_spectra(streams, "hann", nperseg, noverlap, detrend, jit=jit)
    ref = welch_spectra(data, "hann", nperseg, noverlap, detrend)
    assert sp.info == ref.info
    for name in ("suu", "syu", "syy"):
        _close(getattr(sp, name), getattr(ref, name))
    np.testing.assert_allclose(sp.n_d, ref.n_d, rtol=STREAM_RTOL)


def test_streamed_spectra_equal_scipy_csd_welch_coherence(files):
    path, data = files[0]
    u, y = data.u[:, 0], data.y[:, 1]
    kw = dict(fs=1 / TS, nperseg=2048, noverlap=1024)
    fr = streamed_spectral_estimate([RecordStream(path, 1500)], "h1", nperseg=2048, noverlap=1024)
    _, pyu = signal.csd(u, y, **kw)
    _, puu = signal.welch(u, **kw)
    _, coh = signal.coherence(u, y, **kw)
    _close(fr.response[:, 1, 0], (pyu / puu)[1:], SCIPY_RTOL)
    _close(fr.coherence[:, 1, 0], coh[1:], SCIPY_RTOL)
    assert fr.info["streamed"] and fr.info["setting_from"] == "given"


@pytest.mark.parametrize("method", ["h1", "hv"])
def test_streamed_estimate_of_two_records_equals_in_memory(files, method):
    datas = [d for _, d in files]
    if method == "hv":  # one input, one output
        datas = [IOData(d.u, d.y[:, :1], d.ts) for d in datas]
        paths = []
        for k, d in enumerate(datas):
            p = files[k][0].with_name(f"siso{k}.h5")
            write_dataset(p, d, make_envelope("dataset"))
            paths.append(p)
    else:
        paths = [p for p, _ in files]
    streams = [RecordStream(p, block_samples=1234) for p in paths]
    fr = streamed_spectral_estimate(streams, method, nperseg=1500, noverlap=1125)
    ref = spectral_estimate(datas, method, nperseg=1500, noverlap=1125)
    _close(fr.response, ref.response)
    _close(fr.coherence, ref.coherence)
    _close(fr.mag_db_low, ref.mag_db_low)
    assert fr.info["n_segments"] == ref.info["n_segments"]


def test_default_segment_of_a_long_record_is_that_of_the_basis_length(files):
    path, _ = files[0]
    stream = RecordStream(path)
    stream._n = 10 * STREAM_SEGMENT_BASIS  # as a long record's header says
    nperseg, noverlap, basis = default_stream_segment([stream])
    assert (nperseg, noverlap, basis) == (int(STREAM_SEGMENT_BASIS // 4.5), nperseg // 2, "record")


def test_accumulator_keeps_one_segment_less_its_step():
    acc = WelchAccumulator(2, "hann", 100, 60, jit=False)
    acc.update(np.ones((2, 250)))
    # segments start at 0, 40, 80, 120 (ends 220); the next starts at 160: 90 samples kept
    assert acc.n_segments == 4 and acc._tail.shape == (2, 90)


def test_a_method_that_does_not_stream_is_refused(files):
    with pytest.raises(ConfigError, match="whole record"):
        streamed_spectral_estimate([RecordStream(files[0][0])], "spa")


def test_run_bode_streams_a_long_record(tmp_path, monkeypatch):
    import sysdiag.artifacts.stream as stream
    from sysdiag.artifacts.frf_io import read_frf
    from sysdiag.artifacts.model_io import write_model
    from sysdiag.config.schema import SysdiagConfig
    from sysdiag.model.types import Model, PolyBlock
    from sysdiag.pipeline.bode import run_bode

    data = _record(ny=1)
    path = tmp_path / "r.h5"
    write_dataset(path, data, make_envelope("dataset"))
    b, a = signal.butter(2, 0.2)
    model = Model(
        "oe", TS, data.inputs, data.outputs, poly=[PolyBlock([1.0], [b], [1.0], [1.0], [a], [0])]
    )
    model_path = tmp_path / "m.json"
    write_model(model_path, model, make_envelope("model"))
    ref = run_bode(SysdiagConfig(), model_path, tmp_path / "ref.csv", [path])["data_fr"]
    monkeypatch.setattr(stream, "LONG_RECORD_SAMPLES", N // 2)
    got = run_bode(SysdiagConfig(), model_path, tmp_path / "got.csv", [path])["data_fr"]
    assert got.info["streamed"] and got.info["nperseg"] == ref.info["nperseg"]
    back, _ = read_frf(tmp_path / "got_data.csv")
    _close(got.response, ref.response)
    _close(got.coherence, ref.coherence)
    _close(back.response, ref.response, 1e-12)  # the file: 14 significant digits


def test_the_segment_basis_is_the_longest_record_read_into_memory():
    from sysdiag.artifacts.stream import LONG_RECORD_SAMPLES

    assert STREAM_SEGMENT_BASIS == LONG_RECORD_SAMPLES
