"""LSCF's automatic pole choice and its refinement (issue 11, item 5), against known truths: a
2-input 2-output spring-mass chain tuned to 1.324 and 2.139 Hz, a 2x2 modal model whose second
mode is weak, and the simulated nozzle (fn = 8.717 Hz, zeta = 0.0228) seen through Welch H1
estimates too coarse for its 0.40 Hz half-power bandwidth.

Measured: on the chain's exact FRF with 0.5 % noise both modes within 0.003 % in frequency and
0.3 % in damping (old and new code); on the weak-mode model the old choice missed the second
mode (12 orders labelled ``s``, 23 stable in frequency and damping, 10 needed), the new one
finds it at 2.1385 Hz / zeta 0.0502 (truth 2.139 / 0.05); on a 100 s nozzle record the H1 with
the old bode default segment (2222 samples) gives LSCF's median zeta +17 % (+16 % over 30 seeds
of 20 s), refined with the estimate's leakage -4 % (-2 % +/- 9 % over the 30 seeds).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from sysdiag.data import Channel, IOData
from sysdiag.frequency import spectral_estimate
from sysdiag.frequency.resolution import estimate_lag_kernel
from sysdiag.modal.lscf import lscf_fit
from sysdiag.modal.lsfd import Smoothing
from sysdiag.plants.simulate import simulate

F1, F2 = 1.324, 2.139
BAND = (0.3, 6.0)
ORDERS = range(2, 41)
#: The issue's targets: every mode found within these of the truth.
FREQ_REL = 0.005
DAMPING_REL = 0.10
#: The nozzle (accelerometer output).
SDOF = {"type": "sdof", "m": 2.0, "k": 6000.0, "c": 5.0, "output": "acceleration"}
TS = 0.002
FN = np.sqrt(3000.0) / (2 * np.pi)
ZETA = 5.0 / (2 * np.sqrt(12000.0))
OLD_BODE_NPERSEG = 2222  # N / 4.5 of the 20 s nozzle record: 0.225 Hz


@pytest.fixture(autouse=True)
def _one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _state_space(k_mat, c_mat, shapes=None):
    """Displacements of a 2-DOF system forced at both coordinates: A, B, C."""
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-k_mat, -c_mat]])
    phi = np.eye(2) if shapes is None else shapes
    return a, np.vstack([np.zeros((2, 2)), phi.T]), np.hstack([phi, np.zeros((2, 2))])


def _chain(z1: float, z2: float):
    """Unit masses between walls, springs k - k2 - k (modes sqrt(k), sqrt(k + 2 k2) rad/s) and
    dashpots c - c2 - c in the same places (modal damping z1, z2)."""
    w1, w2 = 2 * np.pi * F1, 2 * np.pi * F2
    k, k2 = w1**2, (w2**2 - w1**2) / 2
    c, c2 = 2 * z1 * w1, (2 * z2 * w2 - 2 * z1 * w1) / 2
    return _state_space(
        np.array([[k + k2, -k2], [-k2, k2 + k]]), np.array([[c + c2, -c2], [-c2, c2 + c]])
    )


def _frf(system, f_hz, noise: float, seed: int) -> np.ndarray:
    a, b, c = system
    h = np.array([c @ np.linalg.solve(2j * np.pi * f * np.eye(4) - a, b) for f in f_hz])
    rng = np.random.default_rng(seed)
    scale = noise * np.sqrt(np.mean(np.abs(h) ** 2, axis=0))
    return h + scale * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / 2**0.5


def _truth(system):
    lam = np.linalg.eigvals(system[0])
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]
    return np.abs(lam) / (2 * np.pi), -lam.real / np.abs(lam)


def _assert_found(selected, fn, zeta):
    for f_true, z_true in zip(fn, zeta, strict=True):
        hits = [
            m
            for m in selected
            if abs(m["freq_hz"] / f_true - 1) <= FREQ_REL
            and abs(m["damping_ratio"] / z_true - 1) <= DAMPING_REL
        ]
        assert hits, (f_true, z_true, [(m["freq_hz"], m["damping_ratio"]) for m in selected])


def test_both_modes_of_the_2x2_chain():
    system = _chain(0.02, 0.03)
    f = np.linspace(*BAND, 400)
    res = lscf_fit(f, _frf(system, f, 0.005, 0), band=BAND, orders=ORDERS)
    assert len(res.selected) == 2
    _assert_found(res.selected, *_truth(system))
    assert all(m["refined"] and len(m["mode_shape"]) == 4 for m in res.selected)
    json.dumps(res.to_dict())


def test_a_weak_mode_stable_in_frequency_and_damping_is_selected():
    """Mode 2 has 1/25 of mode 1's participation (mode-shape entries scaled by 0.2: a heavy
    modal mass) and 5 times its damping: its poles settle in frequency and damping over the
    orders while its LSFD shape (MAC) wobbles, and its low-order damping is high."""
    c45 = np.cos(np.pi / 4)
    shapes = np.array([[c45, -0.2 * c45], [c45, 0.2 * c45]])
    w = 2 * np.pi * np.array([F1, F2])
    system = _state_space(np.diag(w**2), np.diag(2 * np.array([0.01, 0.05]) * w), shapes)
    f = np.linspace(*BAND, 200)
    res = lscf_fit(f, _frf(system, f, 0.01, 1), band=BAND, orders=ORDERS)
    _assert_found(res.selected, *_truth(system))


def _nozzle(n: int, seed: int) -> IOData:
    u = 10.0 * np.random.default_rng(seed).standard_normal(n)
    y = simulate(SDOF, u, TS, noise={"snr_db": 30.0}, seed=seed + 1000).y
    return IOData(
        u.reshape(-1, 1),
        y,
        TS,
        [Channel("force", "N", "force", "input")],
        [Channel("accel", "m/s^2", "acceleration", "output")],
    )


@pytest.mark.parametrize(("nperseg", "median_bias"), [(OLD_BODE_NPERSEG, 0.10), (1024, 0.40)])
def test_the_leakage_of_a_coarse_h1_does_not_inflate_the_damping(nperseg, median_bias):
    """A 100 s record: many averages, so the error left is the segment's smoothing (0.225 and
    0.49 Hz bins against the 0.40 Hz bandwidth). LSCF's median zeta is biased high; the
    refinement with the estimate's smoothing is not, and the leakage-split poles of the
    smoothed peak are one mode."""
    fr = spectral_estimate(_nozzle(50_000, 0), "h1", nperseg=nperseg)
    smoothing = Smoothing(estimate_lag_kernel("h1", fr.info), fr.ts)
    res = lscf_fit(fr.freq_hz, fr.response, band=(3.0, 100.0), orders=ORDERS, smoothing=smoothing)
    (mode,) = res.selected
    assert mode["lscf_damping_ratio"] > (1 + median_bias) * ZETA
    assert abs(mode["freq_hz"] / FN - 1) <= FREQ_REL
    assert abs(mode["damping_ratio"] / ZETA - 1) <= DAMPING_REL
    assert res.settings["leakage_corrected"] and mode["refined"]


def test_smoothing_resolution_is_the_equivalent_bandwidth():
    fr = spectral_estimate(_nozzle(10_000, 0), "h1", nperseg=OLD_BODE_NPERSEG)
    smoothing = Smoothing(estimate_lag_kernel("h1", fr.info), fr.ts)
    assert smoothing.resolution_hz == pytest.approx(1.5 / (OLD_BODE_NPERSEG * TS), rel=1e-3)
