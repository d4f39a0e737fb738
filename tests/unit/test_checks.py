"""Data-quality checks and streaming repairs (``check_and_repair``)."""

from __future__ import annotations

import json
import tracemalloc

import h5py
import numpy as np
import pytest
from scipy import signal as sps

from sysdiag.acquire.checks import ChecksConfig, QualityReport, check_and_repair
from sysdiag.acquire.importers import ImportConfig, Source, open_source
from sysdiag.acquire.repairs import RepairConfig, decimation_filter
from sysdiag.data import Channel
from sysdiag.errors import InputDataError

EXACT = 1e-12  # chunked vs whole-array results
RESAMPLE_TOL = 2e-3  # linear/cubic resampling of a slow sine (amplitude 1)
TS = 0.002
N = 2000
CHUNK = 333  # does not divide N

U, Y = Channel("force", "N", "force", "input"), Channel("accel", "m/s^2", "acceleration")


def source(t, u, y, ts=None, path="rec.csv") -> Source:
    src = Source.from_arrays(t, np.asarray(u)[:, None], np.asarray(y)[:, None], [U], [Y], path, ts)
    src.chunk_size = CHUNK
    return src


def record(n: int = N, seed: int = 3):
    rng = np.random.default_rng(seed)
    t = TS * np.arange(n)
    return t, np.sin(2 * np.pi * 3.0 * t), rng.standard_normal(n)


def collect(src: Source, chunk: int = CHUNK):
    chunks = list(src.iter_chunks(chunk))
    t = np.concatenate([c.t for c in chunks])
    x = np.concatenate([np.concatenate([c.u, c.y], axis=1) for c in chunks])
    assert len(t) == src.n_samples
    return t, x


def fails(src: Source, fragment: str, checks=None, repair=None) -> str:
    with pytest.raises(InputDataError) as info:
        out, _ = check_and_repair(src, checks or ChecksConfig(), repair or RepairConfig())
        collect(out)
    assert fragment in info.value.message, info.value.message
    assert "\n" not in info.value.message
    return info.value.message


# -- passing record and report -------------------------------------------------------------------


def test_clean_record_passes_unchanged_with_report():
    t, u, y = record()
    out, report = check_and_repair(source(t, u, y), ChecksConfig(), RepairConfig())
    tt, x = collect(out)
    np.testing.assert_array_equal(tt, t)
    np.testing.assert_array_equal(x, np.c_[u, y])
    assert isinstance(report, QualityReport)
    d = report.to_dict()
    json.dumps(d)
    assert d["n_samples"] == N and d["ts"] == pytest.approx(TS, rel=1e-9)
    assert d["warnings"] == [] and d["repairs"] == []
    st = d["channels"]["force_N"]
    assert st["nan_count"] == 0 and st["clipped_fraction"] == 0.0
    assert st["min"] == u.min() and st["max"] == u.max()
    assert st["mean"] == pytest.approx(u.mean(), abs=EXACT)
    assert st["rms"] == pytest.approx(np.sqrt(np.mean(u**2)), abs=EXACT)
    assert out.ts == pytest.approx(TS, rel=1e-9)


def test_given_ts_disagreeing_with_time_column():
    t, u, y = record()
    fails(source(t, u, y, ts=0.001), "time stamps step by 0.002 s (median) but the sample time")


# -- time stamps ---------------------------------------------------------------------------------


def csv_source(tmp_path, t, u, y) -> Source:
    path = tmp_path / "rec.csv"
    lines = ["time_s,force_N,accel_m_s2"] + [
        f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), u.tolist(), y.tolist(), strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")
    cfg = ImportConfig(path=str(path), inputs=["force_N"], outputs=["accel_m_s2"], chunk_size=16)
    return open_source(cfg)


def test_decreasing_time_stamps_name_the_row(tmp_path):
    t, u, y = record(100)
    t[40], t[41] = 0.086, 0.084
    fails(
        csv_source(tmp_path, t, u, y), "rec.csv: time stamps decrease at row 42 (0.084 after 0.086)"
    )


def test_duplicated_time_stamps_name_the_row(tmp_path):
    t, u, y = record(100)
    t[41] = t[40]
    repair = ChecksConfig(nonuniform="resample")
    fails(csv_source(tmp_path, t, u, y), "rec.csv: time stamp 0.08 duplicated at row 42", repair)


def test_nonuniform_time_is_an_error_with_row():
    t, u, y = record()
    t[1500:] += 0.0007
    fails(source(t, u, y), "rec.csv: non-uniform time step at row 1501: 0.0027 s")


def test_nonuniform_time_resampled():
    rng = np.random.default_rng(11)
    n = N
    t = TS * np.arange(n) + rng.uniform(-0.2, 0.2, n) * TS
    t[0] = 0.0
    f = 1.0  # slow sine: 500 samples per period
    u, y = np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)
    checks = ChecksConfig(nonuniform="resample")
    _, report = check_and_repair(source(t, u, y), checks, RepairConfig())
    assert report.ts == pytest.approx(TS, rel=0.01)  # median step of the jittered stamps
    out, report = check_and_repair(source(t, u, y, ts=TS), checks, RepairConfig())
    tt, x = collect(out)
    assert report.nonuniform_steps > 0 and any("resampled" in r for r in report.repairs)
    np.testing.assert_allclose(np.diff(tt), TS, rtol=1e-9)
    assert tt[0] == 0.0 and tt[-1] <= t[-1]
    np.testing.assert_allclose(x[:, 0], np.sin(2 * np.pi * f * tt), atol=RESAMPLE_TOL)
    np.testing.assert_allclose(x[:, 1], np.cos(2 * np.pi * f * tt), atol=RESAMPLE_TOL)


# -- NaN -----------------------------------------------------------------------------------------


def test_nan_is_an_error_naming_column_and_row(tmp_path):
    t, u, y = record(100)
    y[16] = np.nan
    fails(csv_source(tmp_path, t, u, y), "rec.csv: column 'accel_m_s2' row 17: value is NaN")


def test_nan_interpolated_across_chunk_boundaries():
    t, u, y = record()
    y_nan = y.copy()
    gaps = [slice(0, 3), slice(330, 340), slice(665, 667), slice(1000, 1400), slice(1995, N)]
    for g in gaps:
        y_nan[g] = np.nan
    u_nan = u.copy()
    u_nan[[5, 333, 334, 999]] = np.inf
    out, report = check_and_repair(
        source(t, u_nan, y_nan), ChecksConfig(nan="interpolate"), RepairConfig()
    )
    _, x = collect(out)
    good = np.isfinite(y_nan)
    expected_y = np.interp(t, t[good], y_nan[good])  # clamps: nearest value at the ends
    good = np.isfinite(u_nan)
    expected_u = np.interp(t, t[good], u_nan[good])
    np.testing.assert_allclose(x[:, 1], expected_y, rtol=0, atol=EXACT)
    np.testing.assert_allclose(x[:, 0], expected_u, rtol=0, atol=EXACT)
    assert report.channels["accel_m_s2"].nan_count == int((~np.isfinite(y_nan)).sum())
    assert any("interpolated" in r for r in report.repairs)


def test_all_nan_channel_is_an_error():
    t, u, y = record(50)
    y[:] = np.nan
    fails(
        source(t, u, y), "column 'accel_m_s2' has no finite value", ChecksConfig(nan="interpolate")
    )


# -- constant and clipped channels ---------------------------------------------------------------


def test_constant_channel_error_and_warning():
    t, u, _ = record()
    y = np.full(N, 3.5)
    fails(source(t, u, y), "rec.csv: column 'accel_m_s2' is constant (3.5 in all 2000")
    _, report = check_and_repair(source(t, u, y), ChecksConfig(constant="warn"), RepairConfig())
    assert len(report.warnings) == 1 and "constant" in report.warnings[0]


def test_clipped_sine_is_detected_with_fraction():
    t, u, y = record()
    clipped = np.clip(y * 0 + np.sin(2 * np.pi * 5.0 * t), -0.8, 0.8)
    expected = np.mean(np.abs(np.sin(2 * np.pi * 5.0 * t)) >= 0.8)
    msg = fails(source(t, u, clipped), "rec.csv: column 'accel_m_s2' looks clipped: ")
    assert f"{100 * expected:.0f}" in msg.split("looks clipped: ")[1][:6]
    _, report = check_and_repair(source(t, u, clipped), ChecksConfig(clipping="warn"), None)
    frac = report.channels["accel_m_s2"].clipped_fraction
    assert frac == pytest.approx(expected, abs=0.01)
    assert "clipped" in report.warnings[0]


def test_binary_excitation_is_not_clipping():
    t, _, y = record()
    rng = np.random.default_rng(5)
    prbs = np.repeat(rng.choice([-1.0, 1.0], N // 10), 10)
    _, report = check_and_repair(source(t, prbs, y), ChecksConfig(), RepairConfig())
    assert report.warnings == []


# -- repairs are independent of chunking ---------------------------------------------------------


@pytest.mark.parametrize("q", [2, 5])
def test_decimate_chunkwise_equals_whole_array_filter(q):
    t, u, y = record()
    out, report = check_and_repair(source(t, u, y), ChecksConfig(), RepairConfig(decimate=q))
    tt, x = collect(out, 97)
    sos = decimation_filter(q)
    whole = np.c_[u, y]
    ref = sps.sosfilt(sos, whole, axis=0, zi=sps.sosfilt_zi(sos)[:, :, None] * whole[0])[0]
    np.testing.assert_allclose(x, ref[::q], rtol=0, atol=EXACT)
    np.testing.assert_array_equal(tt, t[::q])
    assert out.ts == pytest.approx(q * TS) and out.n_samples == len(ref[::q])
    assert report.output_n_samples == out.n_samples


def test_remove_mean_and_detrend_equal_whole_array():
    t, u, y = record()
    u, y = u + 0.3 + 2.0 * t, y - 1.5
    out, _ = check_and_repair(source(t, u, y), ChecksConfig(), RepairConfig(remove_mean=True))
    _, x = collect(out)
    whole = np.c_[u, y]
    np.testing.assert_allclose(x, whole - whole.mean(axis=0), rtol=0, atol=EXACT)
    out, _ = check_and_repair(source(t, u, y), ChecksConfig(), RepairConfig(detrend=True))
    _, x = collect(out)
    np.testing.assert_allclose(x, sps.detrend(whole, axis=0), rtol=0, atol=EXACT)


def test_interpolate_then_detrend_uses_repaired_values():
    t, u, y = record()
    y_nan = y.copy()
    y_nan[100:110] = np.nan
    out, _ = check_and_repair(
        source(t, u, y_nan), ChecksConfig(nan="interpolate"), RepairConfig(detrend=True)
    )
    _, x = collect(out)
    good = np.isfinite(y_nan)
    filled = np.interp(t, t[good], y_nan[good])
    np.testing.assert_allclose(x[:, 1], sps.detrend(filled), rtol=0, atol=EXACT)


def test_resample_ts_slow_sine():
    t, _, _ = record()
    f = 2.0
    u, y = np.sin(2 * np.pi * f * t), np.cos(2 * np.pi * f * t)
    out, report = check_and_repair(source(t, u, y), ChecksConfig(), RepairConfig(resample_ts=0.01))
    tt, x = collect(out)
    assert out.ts == 0.01 and report.output_ts == 0.01
    np.testing.assert_allclose(np.diff(tt), 0.01, rtol=1e-9)
    inner = (tt > 0.2) & (tt < t[-1] - 0.2)  # away from the filter's edge effects
    np.testing.assert_allclose(x[inner, 0], np.sin(2 * np.pi * f * tt[inner]), atol=RESAMPLE_TOL)
    np.testing.assert_allclose(x[inner, 1], np.cos(2 * np.pi * f * tt[inner]), atol=RESAMPLE_TOL)


def test_checked_hdf5_stream_stays_in_bounded_memory(tmp_path):
    n, chunk = 1_000_000, 65536
    path = tmp_path / "big.h5"
    k = np.arange(n)
    with h5py.File(path, "w") as f:
        f.create_dataset("u", data=np.sin(k * 1e-3) + 1e-3 * np.cos(k * 0.37))
        f.create_dataset("y", data=np.cos(k * 1e-3) + 1e-3 * np.sin(k * 0.51))
    src = open_source(ImportConfig(path=str(path), inputs=["u"], outputs=["y"], ts=1e-3))
    chunk_bytes = chunk * 8 * 3
    tracemalloc.start()
    try:
        out, _ = check_and_repair(src, ChecksConfig(), RepairConfig(remove_mean=True, decimate=4))
        total = sum(len(c) for c in out.iter_chunks(chunk))
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert total == out.n_samples == n // 4
    assert peak < 10 * chunk_bytes, f"peak {peak / 1e6:.1f} MB"


def test_resampling_then_decimating_chains_sample_times():
    rng = np.random.default_rng(4)
    t = TS * np.arange(N) + rng.uniform(-0.1, 0.1, N) * TS
    t[0] = 0.0
    u, y = np.sin(2 * np.pi * t), np.cos(2 * np.pi * t)
    checks = ChecksConfig(nonuniform="resample")
    out, report = check_and_repair(source(t, u, y, ts=TS), checks, RepairConfig(decimate=3))
    tt, x = collect(out)
    np.testing.assert_allclose(np.diff(tt), 3 * TS, rtol=1e-9)
    assert out.ts == pytest.approx(3 * TS) and report.output_n_samples == len(tt)
    out, _ = check_and_repair(source(t, u, y, ts=TS), checks, RepairConfig(resample_ts=0.005))
    tt, x = collect(out)
    np.testing.assert_allclose(np.diff(tt), 0.005, rtol=1e-9)
    inner = (tt > 0.2) & (tt < t[-1] - 0.2)
    np.testing.assert_allclose(x[inner, 0], np.sin(2 * np.pi * tt[inner]), atol=RESAMPLE_TOL)
