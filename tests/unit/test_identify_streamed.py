"""Streamed ARX, OE and subspace fits of records read block by block equal the in-memory fits."""

import copy

import numpy as np
import pytest
from scipy.signal import lfilter

from sysdiag.artifacts.dataset import read_dataset, write_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.stream import RecordStream
from sysdiag.config.schema import SysdiagConfig
from sysdiag.data import Channel, IOData
from sysdiag.errors import ConfigError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.registry import fit
from sysdiag.identify.streamed import fit_streamed

#: Streamed sums differ from the in-memory ones by their order of summation only.
STREAMED_RTOL = 1e-10
#: A block size that divides nothing (blocks straddle every lag and filter state).
BLOCK = 7001
#: The bootstrap covariance: replicates refitted from noise rows that differ by rounding.
BOOTSTRAP_RTOL = 1e-8
BOOTSTRAP_REPLICATES = 20
N = 60_000
SEED = 3
B_TRUE, F_TRUE = [0.0, 0.5, 0.3], [1.0, -1.5, 0.7]


def _record(n=N, seed=SEED, noise=0.1, n_out=1):
    """An OE plant driven by white noise, with levels on both channels."""
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n)
    ys = []
    for i in range(n_out):
        x = lfilter(B_TRUE, F_TRUE, u) * (1.0 + 0.5 * i)
        ys.append(1.0 + i + x + noise * rng.standard_normal(n))
    inputs = [Channel("force", "N", "force", "input")]
    outputs = [Channel(f"disp{i}", "m", "displacement", "output") for i in range(n_out)]
    return IOData((2.0 + u)[:, None], np.column_stack(ys), 0.001, inputs, outputs)


def _write(tmp_path, data, name="r.h5"):
    path = tmp_path / name
    write_dataset(path, data, make_envelope("dataset"))
    return path


def _close(a, b, rtol=STREAMED_RTOL):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    if a.size:
        np.testing.assert_allclose(b, a, rtol=rtol, atol=rtol * np.max(np.abs(a)))


def _same_model(ref, got):
    """Every number of the artifact equal, every other field identical."""
    a, b = copy.deepcopy(ref.to_dict()), copy.deepcopy(got.to_dict())
    info_a, info_b = a.pop("info"), b.pop("info")
    assert info_b.pop("streamed")["passes"] >= 1
    for key in set(info_a) | set(info_b):
        _equal(info_a[key], info_b[key], key)
    for key in set(a) | set(b):
        _equal(a[key], b[key], key)


def _equal(x, y, where):
    if isinstance(x, dict):
        assert set(x) == set(y), where
        for k in x:
            _equal(x[k], y[k], f"{where}.{k}")
    elif isinstance(x, list | tuple) and x and isinstance(x[0], dict | str | list):
        assert len(x) == len(y), where
        for k, (p, q) in enumerate(zip(x, y, strict=True)):
            _equal(p, q, f"{where}[{k}]")
    elif isinstance(x, str | bool) or x is None:
        assert x == y, where
    else:
        _close(x, y)


def _in_memory(paths, cfg):
    return fit([read_dataset(p) for p in paths], cfg, threads=1).model


def _streamed(paths, cfg, block=BLOCK):
    return fit_streamed([RecordStream(p, block) for p in paths], cfg, threads=1).model


@pytest.mark.parametrize(
    "orders",
    [dict(na=10, nb=10, nk=1), dict(na=2, nb=3, nk=0, ridge=0.5)],
    ids=["10-10-1", "ridge"],
)
def test_streamed_arx_equals_the_in_memory_fit(tmp_path, orders):
    path = _write(tmp_path, _record(n_out=2))
    cfg = IdentifyConfig(structure="arx", **orders)
    ref, got = _in_memory([path], cfg), _streamed([path], cfg)
    _same_model(ref, got)
    assert got.info["streamed"]["passes"] == 1  # the Gram path: one pass
    assert got.info["data_sha256"] == ref.info["data_sha256"]
    assert got.offsets["u"] == pytest.approx([2.0], abs=0.02)


def test_streamed_arx_takes_the_qr_on_noise_free_data(tmp_path):
    # noise-free: the residual is below the Gram path's floor, both fits take the QR
    path = _write(tmp_path, _record(noise=0.0))
    cfg = IdentifyConfig(structure="arx", na=2, nb=2, nk=1)
    ref, got = _in_memory([path], cfg), _streamed([path], cfg)
    assert got.info["factorization"] == ["streamed QR"] == ref.info["factorization"]
    assert got.info["streamed"]["passes"] == 2
    _close(ref.poly[0].parameter_vector(), got.poly[0].parameter_vector())
    np.testing.assert_allclose(got.poly[0].A, F_TRUE, atol=1e-9)


def test_streamed_arx_pools_several_records_and_keeps_absolute_levels(tmp_path):
    paths = [_write(tmp_path, _record(n=30_000, seed=s), f"r{s}.h5") for s in (1, 2)]
    cfg = IdentifyConfig(structure="arx", na=3, nb=3, nk=1)
    _same_model(_in_memory(paths, cfg), _streamed(paths, cfg))
    plain = cfg.model_copy(update={"preprocess": cfg.preprocess.model_copy(
        update={"remove_mean": False})})  # fmt: skip
    ref, got = _in_memory(paths, plain), _streamed(paths, plain)
    _same_model(ref, got)
    assert got.offsets == {"u": [0.0], "y": [0.0]}


@pytest.mark.parametrize("init", ["auto", "arx"])
def test_streamed_oe_equals_the_in_memory_fit(tmp_path, init):
    path = _write(tmp_path, _record(noise=0.3, n_out=2 if init == "auto" else 1))
    cfg = IdentifyConfig(structure="oe", nb=2, nf=2, nk=1, init=init)
    ref, got = _in_memory([path], cfg), _streamed([path], cfg)
    _same_model(ref, got)
    if init == "arx":  # the search runs from the (biased) ARX start
        assert got.info["iterations"] >= 2
    np.testing.assert_allclose(got.poly[0].F[0], F_TRUE, atol=0.01)


def test_streamed_oe_qr_pass_equals_the_gram_factor(tmp_path):
    """The fallback of a refused Gram factor: the chunked QR of the same Jacobian."""
    from sysdiag.identify.pem.estimator import orders_from_config
    from sysdiag.identify.pem.predictor import combine
    from sysdiag.identify.streamed.oe import _Search
    from sysdiag.identify.streamed.passes import StreamedRecords
    from sysdiag.model.types import PolyBlock

    path = _write(tmp_path, _record(n=20_000))
    records = StreamedRecords([RecordStream(path, BLOCK)])
    records.levels = (np.zeros(1), np.zeros(1))
    orders = orders_from_config(IdentifyConfig(structure="oe", nb=2, nf=2, nk=1), 1)
    search = _Search(records, 0, orders, jit=False, init="smb")
    polys = PolyBlock.from_parameters(np.array([0.4, 0.2, -1.4, 0.6]), orders)
    r_gram, qte_gram = search.evaluate(polys).factor()
    r_qr, qte_qr = combine([search.qr_pass(polys)], search.columns)
    signs = np.sign(np.diag(r_gram)) * np.sign(np.diag(r_qr))  # R is unique up to row signs
    _close(r_gram, r_qr * signs[:, None])
    _close(qte_gram, qte_qr * signs)


# -- the identify runner's dispatch -------------------------------------------------------------


@pytest.fixture
def long_limit(monkeypatch):
    """Records of more than 10_000 samples count as long."""
    import sysdiag.artifacts.stream as stream

    monkeypatch.setattr(stream, "LONG_RECORD_SAMPLES", 10_000)
    return monkeypatch


def _run(tmp_path, path, **identify):
    from sysdiag.pipeline.identify import run_identify

    cfg = SysdiagConfig.model_validate({"identify": identify})
    return run_identify(cfg, [path], tmp_path / "model.json")["model"]


def test_identify_streams_a_long_record(tmp_path, long_limit):
    path = _write(tmp_path, _record(n=20_000))
    model = _run(tmp_path, path, structure="arx", na=2, nb=2, nk=1)
    assert model.info["streamed"]["passes"] == 1
    assert (tmp_path / "model.json").is_file()


def test_identify_reads_a_structure_without_streamed_path_into_memory_or_refuses(
    tmp_path, long_limit
):
    import sysdiag.identify.streamed as streamed

    path = _write(tmp_path, _record(n=20_000))
    model = _run(tmp_path, path, structure="armax", na=2, nb=2, nc=1, nk=1)
    assert "streamed" not in model.info
    long_limit.setattr(streamed, "IN_MEMORY_MAX_SAMPLES", 15_000)
    with pytest.raises(ConfigError, match="structure 'armax' has no streamed path") as err:
        _run(tmp_path, path, structure="armax", na=2, nb=2, nc=1, nk=1)
    assert err.value.exit_code == 2


@pytest.mark.parametrize("method", ["n4sid", "moesp"])
def test_streamed_subspace_equals_the_in_memory_fit(tmp_path, method):
    path = _write(tmp_path, _record(n=30_000, noise=0.3))
    cfg = IdentifyConfig(structure=method, order=2, bootstrap=BOOTSTRAP_REPLICATES)
    ref, got = _in_memory([path], cfg), _streamed([path], cfg)
    cov_ref, cov_got = ref.covariance, got.covariance
    ref.covariance = got.covariance = None  # the bootstrap's spread: compared on its own
    _same_model(ref, got)
    assert got.info["streamed"]["passes"] == 4
    _close(cov_ref, cov_got, rtol=BOOTSTRAP_RTOL)


#: Traced peak of a streamed fit may grow by this factor (plus a constant) when the record
#: grows fourfold: the blocks, not the record, set it.
FLAT_MEMORY_FACTOR = 1.2
FLAT_MEMORY_SLACK = 256 * 1024


@pytest.mark.parametrize("structure", ["arx", "oe"])
def test_streamed_fit_memory_does_not_grow_with_the_record(tmp_path, structure):
    import tracemalloc

    orders = dict(na=4, nb=4, nk=1) if structure == "arx" else dict(nb=2, nf=2, nk=1)
    cfg = IdentifyConfig(structure=structure, **orders)
    # both on the same kernels (sysdiag.identify.streamed.passes.STREAM_JIT_MIN_SAMPLES)
    paths = [_write(tmp_path, _record(n=n), f"r{n}.h5") for n in (200_000, 800_000)]
    _streamed(paths[:1], cfg, block=16_384)  # warm: imports and compiled kernels
    peaks = []
    for path in paths:
        tracemalloc.start()
        _streamed([path], cfg, block=16_384)
        peaks.append(tracemalloc.get_traced_memory()[1])
        tracemalloc.stop()
    assert peaks[1] < FLAT_MEMORY_FACTOR * peaks[0] + FLAT_MEMORY_SLACK
    assert peaks[1] < 800_000 * 16 / 4  # a quarter of the record's u and y
