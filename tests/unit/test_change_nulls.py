"""CUSUM and GLR thresholds without a (runs x N) null: the same values on short records, a
scaled null of fixed length on long ones, memory that does not grow with the record."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from sysdiag.diagnosis import change
from sysdiag.diagnosis.residuals import tail_threshold

RHO, NU, FRACTION, RUNS, SEED = 1.5, 0.5, 0.02, 600, 20240601
#: Two outputs at 1 %: the level each CUSUM/GLR threshold is set at in the default diagnosis.
ALPHA = 0.005
#: Scaled (20,000-sample) against directly simulated (40,000-sample) thresholds. Measured:
#: CUSUM 13.87 vs 13.95 (0.6 %), GLR 12.68 vs 12.36 (2.6 %, the scaled one conservative);
#: the Monte Carlo error of a tail-fitted threshold from 600 records is 1-2 %.
SCALED_RTOL = 0.04
#: Traced peak of both nulls for a 2e6-sample record (they are simulated at 20,000 samples,
#: 20 records of them at a time, 3.2 MB a block; cusum_paths holds about a dozen such arrays).
NULL_PEAK_BYTES = 64e6


def _old_cusum_null(n, warm):
    """The null as it was computed before: all records drawn at once."""
    records = np.random.default_rng(SEED).standard_normal((RUNS, n))
    return np.sort(change.cusum_paths(records, warm, RHO, NU).max(axis=(0, 2)))


def test_short_records_keep_their_exact_null():
    n = 1000
    null_s, shift = change.cusum_null(n, FRACTION, RHO, NU, RUNS, SEED)
    assert shift == 0.0
    np.testing.assert_array_equal(null_s, _old_cusum_null(n, change.min_segment(n, FRACTION)))


@pytest.mark.parametrize("detector", ["cusum", "glr"])
def test_scaled_null_matches_a_direct_simulation(detector):
    n = 2 * change.NULL_MAX_SAMPLES
    if detector == "cusum":
        null_s, shift = change.cusum_null(n, FRACTION, RHO, NU, RUNS, SEED)
        scaled = tail_threshold(null_s, ALPHA, "exp") + shift
        direct = change._cusum_null(n, change.min_segment(n, FRACTION), RHO, NU, RUNS, SEED + 7)
        exact = tail_threshold(direct, ALPHA, "exp")
    else:
        scaled = tail_threshold(change.glr_null(n, FRACTION, RUNS, SEED), ALPHA, "x2exp")
        direct = change._glr_null(n, change.min_segment(n, FRACTION), RUNS, SEED + 7)
        exact = tail_threshold(direct, ALPHA, "x2exp")
    assert scaled == pytest.approx(exact, rel=SCALED_RTOL)


def test_null_memory_does_not_grow_with_the_record(monkeypatch):
    monkeypatch.setenv("SYSDIAG_CACHE", "off")  # simulate, do not read a stored null
    change._cusum_null.cache_clear()
    change._glr_null.cache_clear()
    tracemalloc.start()
    try:
        change.cusum_null(2_000_000, FRACTION, RHO, NU, RUNS, SEED)
        change.glr_null(2_000_000, FRACTION, RUNS, SEED)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < NULL_PEAK_BYTES


@pytest.mark.parametrize("n", [150, 1000, 7000])
def test_compiled_record_maxima_equal_the_numpy_forms(n):
    """The compiled null kernels follow the numpy paths operation for operation: bit-equal
    maxima (so a seed's threshold does not depend on whether numba is installed)."""
    pytest.importorskip("numba")
    from sysdiag.diagnosis.null_kernels import null_kernels

    cusum_kernel, glr_kernel = null_kernels(True)
    e = np.random.default_rng(n).standard_normal((16, n))
    warm = change.min_segment(n, FRACTION)
    edges = change._grid(n)
    got_c, got_g = np.empty(16), np.empty(16)
    cusum_kernel(e, warm, RHO, NU, got_c)
    glr_kernel(e, edges, float(warm), got_g)
    np.testing.assert_array_equal(got_c, change.cusum_paths(e, warm, RHO, NU).max(axis=(0, 2)))
    np.testing.assert_array_equal(got_g, change.glr_surface(e, edges, warm).max(axis=(1, 2)))


def test_numpy_fallback_gives_the_same_null(monkeypatch):
    """Without numba the nulls come from the numpy forms: the same sorted maxima."""
    monkeypatch.setenv("SYSDIAG_CACHE", "off")
    n = 800
    warm = change.min_segment(n, FRACTION)
    change._cusum_null.cache_clear()
    change._glr_null.cache_clear()
    compiled = (
        change._cusum_null(n, warm, RHO, NU, 200, SEED),
        change._glr_null(n, warm, 200, SEED),
    )
    change._cusum_null.cache_clear()
    change._glr_null.cache_clear()
    monkeypatch.setattr(change, "null_kernels", lambda: None)
    plain = (change._cusum_null(n, warm, RHO, NU, 200, SEED), change._glr_null(n, warm, 200, SEED))
    change._cusum_null.cache_clear()
    change._glr_null.cache_clear()
    for a, b in zip(compiled, plain, strict=True):
        np.testing.assert_array_equal(a, b)


def test_disk_cache_returns_the_simulated_null(monkeypatch, tmp_path):
    """A null read back from the disk cache equals the simulated one; a damaged file is
    simulated again and replaced."""
    from sysdiag.diagnosis import null_cache

    monkeypatch.setenv("SYSDIAG_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv("SYSDIAG_CACHE", raising=False)
    n, warm = 600, change.min_segment(600, FRACTION)
    key = (n, warm, RHO, NU, 200, SEED)
    simulated = change._simulate_cusum_null(*key)
    change._cusum_null.cache_clear()
    first = change._cusum_null(*key)
    files = list((tmp_path / null_cache.NULLS_SUBDIR).glob("cusum-*.npy"))
    assert len(files) == 1
    change._cusum_null.cache_clear()
    np.testing.assert_array_equal(change._cusum_null(*key), simulated)
    files[0].write_bytes(b"not a null")
    change._cusum_null.cache_clear()
    np.testing.assert_array_equal(change._cusum_null(*key), simulated)
    np.testing.assert_array_equal(np.load(files[0]), simulated)
    np.testing.assert_array_equal(first, simulated)
    change._cusum_null.cache_clear()
