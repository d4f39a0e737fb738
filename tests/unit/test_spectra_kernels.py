"""One-pass Welch spectral matrices (compiled kernels) against scipy's csd / welch / coherence."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from sysdiag.data import IOData
from sysdiag.frequency import spectra
from sysdiag.frequency.spectra import _spectra_kernels, welch_spectra
from sysdiag.frequency.spectral import spectral_estimate
from sysdiag.identify.kernels import numba_available

#: The same sums in another order (issue 19: spectra equal scipy to 1e-12).
SCIPY_RTOL = 1e-12
#: Compiled against plain-Python kernels.
JIT_RTOL = 1e-12

needs_numba = pytest.mark.skipif(not numba_available(), reason="numba not installed")


def rel(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def mimo_record(n: int, seed: int, offset: float = 0.0) -> IOData:
    rng = np.random.default_rng(seed)
    u = rng.standard_normal((n, 2)) + offset
    y1 = signal.lfilter([0.5, 0.3], [1.0, -1.5, 0.7], u[:, 0]) + 0.2 * u[:, 1]
    y2 = signal.lfilter([0.0, 1.0], [1.0, -0.5], u[:, 1]) + 0.1 * rng.standard_normal(n)
    return IOData(u, np.column_stack([y1, y2]), 1e-3)


@pytest.mark.parametrize("detrend", ["constant", False, "linear"])
@pytest.mark.parametrize("block_elements", [1 << 22, 3000])  # one block, and many (last partial)
def test_welch_matrices_equal_scipy_csd(detrend, block_elements, monkeypatch):
    monkeypatch.setattr(spectra, "BLOCK_ELEMENTS", block_elements)
    rec = mimo_record(6000, seed=1, offset=2.0)
    sp = welch_spectra(rec, nperseg=512, noverlap=200, detrend=detrend)
    chans = {"u": rec.u, "y": rec.y}
    for name, block, left, right in (("suu", sp.suu, "u", "u"), ("syu", sp.syu, "y", "u"),
                                     ("syy", sp.syy, "y", "y")):  # fmt: skip
        for a in range(block.shape[1]):
            for b in range(block.shape[2]):
                # scipy's csd(x, y) is E[conj(X) Y]: ours is E[A conj(B)] = csd(b, a)
                f, ref = signal.csd(chans[right][:, b], chans[left][:, a], fs=1e3, nperseg=512,
                                    noverlap=200, detrend=detrend)  # fmt: skip
                assert rel(block[:, a, b], ref[1:]) < SCIPY_RTOL, (name, a, b)
    np.testing.assert_allclose(sp.freq_hz, f[1:], rtol=1e-15)


def test_h1_and_coherence_equal_scipy():
    rng = np.random.default_rng(2)
    n = 40_000
    u = rng.standard_normal(n)
    y = signal.lfilter([0.5, 0.3], [1.0, -1.5, 0.7], u) + 0.3 * rng.standard_normal(n)
    fr = spectral_estimate(IOData(u[:, None], y[:, None], 1.0), "h1", nperseg=1024)
    _, pxy = signal.csd(u, y, nperseg=1024)
    _, pxx = signal.welch(u, nperseg=1024)
    _, coh = signal.coherence(u, y, nperseg=1024)
    assert rel(fr.response[:, 0, 0], (pxy / pxx)[1:]) < SCIPY_RTOL
    assert rel(fr.coherence[:, 0, 0], coh[1:]) < SCIPY_RTOL


@needs_numba
def test_compiled_spectra_kernels_equal_python():
    rng = np.random.default_rng(3)
    x = rng.standard_normal((3, 5000)) + 1.5
    w = signal.get_window("hann", 256)
    outs = []
    for jit in (False, True):
        windowed, sums = _spectra_kernels(jit)
        seg = np.empty((3, 10, 256))
        windowed(x, 100, 128, w, True, seg)
        acc = np.zeros((3, 3, 129), dtype=complex)
        sums(np.fft.rfft(seg, axis=-1), acc)
        outs.append((seg, acc))
    assert rel(outs[1][0], outs[0][0]) < JIT_RTOL
    assert rel(outs[1][1], outs[0][1]) < JIT_RTOL
