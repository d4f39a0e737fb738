"""The block reader of long records: blocks, leads, means and slices equal a whole read."""

import numpy as np
import pytest

from sysdiag.artifacts.dataset import write_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.stream import RecordStream, is_long
from sysdiag.data import IOData
from sysdiag.errors import InputDataError

#: Blocks are copies of the file's float64 values: exact.
EXACT = 0.0
LEAD = 5


@pytest.fixture(params=["h5", "csv"])
def record(tmp_path, request):
    rng = np.random.default_rng(0)
    data = IOData(rng.standard_normal((10_000, 1)), rng.standard_normal((10_000, 2)), 0.01)
    path = tmp_path / f"r.{request.param}"
    write_dataset(path, data, make_envelope("dataset"))
    return path, data


def test_blocks_cover_the_record_with_their_leads(record):
    path, data = record
    stream = RecordStream(path, block_samples=3000)
    blocks = list(stream.blocks(lead=LEAD))
    assert [(b.start, b.lead, b.n) for b in blocks] == [
        (0, 0, 3000), (3000, LEAD, 3000), (6000, LEAD, 3000), (9000, LEAD, 1000),
    ]  # fmt: skip
    u = np.concatenate([b.u[b.lead :] for b in blocks])
    np.testing.assert_allclose(u, data.u, rtol=EXACT, atol=EXACT)
    np.testing.assert_allclose(blocks[1].y[:LEAD], data.y[3000 - LEAD : 3000], rtol=EXACT)
    assert stream.n_samples == 10_000 and not is_long(path)


def test_means_and_slices_equal_the_in_memory_record(record):
    path, data = record
    stream = RecordStream(path, block_samples=4096)
    mu, my = stream.means()
    np.testing.assert_allclose(my, data.y.mean(axis=0), rtol=1e-12)
    np.testing.assert_allclose(mu, data.u.mean(axis=0), rtol=1e-12)
    part = stream.read(2500, 7000)
    np.testing.assert_allclose(part.y, data.y[2500:7000], rtol=EXACT)
    assert part.t0 == pytest.approx(25.0, abs=1e-12)


def test_a_non_finite_value_in_a_slice_names_its_row(tmp_path):
    u = np.ones((1000, 1))
    y = np.ones((1000, 1))
    y[700] = np.nan
    path = tmp_path / "bad.h5"
    from sysdiag.artifacts.dataset import DatasetWriter

    with DatasetWriter(path, IOData(u, u, 0.01).inputs, IOData(u, u, 0.01).outputs, 0.01,
                       make_envelope("dataset")) as w:  # fmt: skip
        w.append(0.01 * np.arange(1000), u, y)
    with pytest.raises(InputDataError, match="row 701"):
        RecordStream(path).read(600, 800)
