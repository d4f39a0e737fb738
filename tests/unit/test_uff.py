"""UFF58: sysdiag -> UFF58 -> sysdiag round trips, and files written the way other tools do."""

from __future__ import annotations

import numpy as np
import pytest

from sysdiag.acquire.importers import ImportConfig, open_source
from sysdiag.artifacts.uff_io import frf_datasets, read_frf_uff, time_datasets, write_uff
from sysdiag.errors import InputDataError
from sysdiag.frequency.response import FrequencyResponse

pyuff = pytest.importorskip("pyuff")

#: Relative round-trip tolerance of the issue (the binary records are exact).
ROUND_TRIP_RTOL = 1e-6
G = 9.80665


def _frf(seed=3):
    rng = np.random.default_rng(seed)
    f = np.linspace(0.0, 250.0, 777) / 3.0  # a step UFF's six-digit even abscissa would round
    s = 2j * np.pi * f
    h = (s**2 / (s**2 + 2 * 0.02 * 60 * s + 60.0**2))[:, None, None] * np.array([[1.0, -0.5]])
    coh = rng.uniform(0.5, 1.0, (f.size, 1, 2))
    mult = rng.uniform(0.5, 1.0, (f.size, 1))
    return FrequencyResponse(
        f, h, "h1", ["force_N", "shaker_N"], ["accel_m_s2"], coherence=coh,
        multiple_coherence=mult, ts=1 / 500, n_averages=7.0,
    )  # fmt: skip


def test_frf_round_trip_is_lossless(tmp_path):
    fr = _frf()
    path = write_uff(tmp_path / "frf.uff", frf_datasets(fr, {"force_N": np.abs(fr.freq_hz)}))
    back, extras = read_frf_uff(path)
    assert back.inputs == fr.inputs and back.outputs == fr.outputs
    np.testing.assert_allclose(back.freq_hz, fr.freq_hz, rtol=ROUND_TRIP_RTOL)
    np.testing.assert_allclose(back.response, fr.response, rtol=ROUND_TRIP_RTOL)
    np.testing.assert_allclose(back.coherence, fr.coherence, rtol=ROUND_TRIP_RTOL)
    np.testing.assert_allclose(back.multiple_coherence, fr.multiple_coherence, rtol=1e-6)
    assert back.method == "h1" and back.ts == pytest.approx(fr.ts) and back.n_averages == 7.0
    assert back.info["form"] == "accelerance"
    np.testing.assert_allclose(extras["auto_spectra"]["force_N"][1], np.abs(fr.freq_hz))


@pytest.mark.parametrize("ts", [1e-3, 1 / 2048])
def test_time_data_round_trip_through_acquire(tmp_path, ts):
    rng = np.random.default_rng(1)
    t = np.arange(3000) * ts
    data = rng.standard_normal((3000, 2)) * [10.0, 0.01]
    path = write_uff(tmp_path / "t.uff", time_datasets(t, ["force_N", "accel_m_s2"], data))
    src = open_source(ImportConfig(path=str(path), inputs=["force_N"], outputs=["accel_m_s2"]))
    chunk = next(src.iter_chunks(10_000))
    assert src.ts == pytest.approx(ts, rel=ROUND_TRIP_RTOL)
    assert (src.inputs[0].unit, src.outputs[0].unit) == ("N", "m/s^2")
    assert src.outputs[0].quantity == "acceleration"
    np.testing.assert_allclose(chunk.u[:, 0], data[:, 0], rtol=ROUND_TRIP_RTOL)
    np.testing.assert_allclose(chunk.y[:, 0], data[:, 1], rtol=ROUND_TRIP_RTOL)
    np.testing.assert_allclose(chunk.t, t, rtol=ROUND_TRIP_RTOL, atol=1e-12)


def test_pyuff_file_with_another_tools_conventions(tmp_path):
    """ASCII records, even abscissa, accelerance in g per N, node 3 -Z against node 1 +Z."""
    f = np.arange(1.0, 201.0)
    h = (1.0 + 0.5j) * np.ones(f.size)
    path = tmp_path / "other.uff"
    sets = [
        pyuff.prepare_58(
            binary=0, func_type=4, rsp_node=3, rsp_dir=-3, ref_node=1, ref_dir=3,
            rsp_ent_name="plate", ref_ent_name="plate", data=h, x=f, id1="FRF",
            abscissa_spacing=1, abscissa_spec_data_type=18, ordinate_spec_data_type=12,
            ordinate_axis_units_lab="g", orddenom_spec_data_type=13,
            orddenom_axis_units_lab="N",
        ),
        pyuff.prepare_58(
            binary=0, func_type=6, rsp_node=3, rsp_dir=-3, ref_node=1, ref_dir=3,
            data=np.full(f.size, 0.95), x=f, abscissa_spacing=1, ordinate_spec_data_type=0,
            orddenom_spec_data_type=0,
        ),
    ]  # fmt: skip
    pyuff.UFF(str(path)).write_sets(sets, mode="overwrite")
    fr, _ = read_frf_uff(path)
    assert fr.outputs == ["n3-z_m_s2"] and fr.inputs == ["n1+z_N"]
    assert fr.info["nodes"]["n3-z_m_s2/n1+z_N"] == {
        "rsp_node": 3, "rsp_dir": -3, "ref_node": 1, "ref_dir": 3,
    }  # fmt: skip
    np.testing.assert_allclose(fr.response[:, 0, 0], h * G, rtol=1e-9)
    np.testing.assert_allclose(fr.coherence[:, 0, 0], 0.95)
    assert fr.info["form"] == "accelerance"


def test_a_file_without_frf_is_refused_in_one_line(tmp_path):
    t = np.arange(10) * 1e-3
    path = write_uff(tmp_path / "t.uff", time_datasets(t, ["force_N"], np.ones((10, 1))))
    with pytest.raises(InputDataError, match="no frequency response record"):
        read_frf_uff(path)
