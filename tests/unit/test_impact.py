"""Impact-hammer processing: hits, double hits, H1 against pyFRF, modes against sdypy-EMA,
and the exponential window's damping correction."""

from __future__ import annotations

import contextlib
import io
import warnings
from pathlib import Path

import numpy as np
import pytest

from sysdiag.frequency.config import ImpactConfig
from sysdiag.frequency.impact import (
    average_hits,
    correct_exponential_damping,
    find_hits,
    impact_estimate,
)
from sysdiag.modal.lscf import lscf_fit

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "pyfrf_impact"
#: H1 against pyFRF where the coherence exceeds COHERENT.
H1_DB_TOL = 0.1
COHERENT = 0.9
#: Modes against sdypy-EMA on the same FRF.
FREQ_REL_TOL = 0.01
DAMPING_REL_TOL = 0.10
#: Exponential-window correction of a simulated mode's damping ratio.
ZETA_REL_TOL = 0.02
#: Trigger sample of each of the five recorded hits (first sample above 10 % of the peak).
HAMMER_TRIGGERS = (20, 19, 20, 20, 20)

needs_data = pytest.mark.skipif(not DATA.is_dir(), reason="shared impact data not present")


def _records():
    recs = [np.load(DATA / f"measurements_{k}.npy") for k in range(1, 6)]
    return recs, float(recs[0][0, 1] - recs[0][0, 0])


@needs_data
def test_hits_found_in_the_recorded_hammer_test():
    recs, ts = _records()
    force = np.concatenate([r[1] for r in recs])
    resp = np.concatenate([r[2] for r in recs])
    n = recs[0].shape[1]
    res = impact_estimate(force, resp, ts, ImpactConfig(pretrigger=19))
    assert [h.trigger for h in res.hits] == [k * n + t for k, t in enumerate(HAMMER_TRIGGERS)]
    assert all(h.accepted for h in res.hits)
    assert res.spectra.n_hits == 5


def test_synthetic_double_hit_is_rejected():
    ts = 1e-3
    force = np.zeros(4200)
    pulse = np.sin(np.pi * np.arange(4) / 3)
    for k, t0 in enumerate((100, 1100, 2100, 3100)):
        force[t0 : t0 + 4] += 100 * pulse
        if k == 1:
            force[t0 + 9 : t0 + 13] += 30 * pulse  # bounce 9 ms later
    resp = np.convolve(force, np.exp(-np.arange(300) / 50.0) * np.sin(np.arange(300) / 3))[:4200]
    res = impact_estimate(force, resp, ts, ImpactConfig())
    assert [h.accepted for h in res.hits] == [True, False, True, True]
    assert "double hit" in res.hits[1].note
    assert res.spectra.n_hits == 3
    assert len(res.notes) == 1


def test_clipped_response_is_rejected():
    ts = 1e-3
    force = np.zeros(3200)
    force[[100, 1100, 2100]] = 50.0
    resp = np.convolve(force, np.exp(-np.arange(400) / 60.0) * np.sin(np.arange(400) / 4))[:3200]
    resp[1100:1300] = np.clip(resp[1100:1300], -5, 5)
    res = impact_estimate(force, resp, ts, ImpactConfig(pretrigger=8))
    assert [h.accepted for h in res.hits] == [True, False, True]
    assert "overload" in res.hits[1].note


@needs_data
def test_h1_equals_pyfrf_on_the_recorded_hits():
    pyFRF = pytest.importorskip("pyFRF")
    recs, ts = _records()
    force = np.concatenate([r[1] for r in recs])
    resp = np.concatenate([r[2] for r in recs])
    cfg = ImpactConfig(pretrigger=19, offset="none", force_window=0.01)
    res = impact_estimate(force, resp, ts, cfg)
    ours = res.spectra
    # pyFRF on the very records the trigger cut, with the same force window
    exc = np.stack([force[h.start : h.stop] for h in res.hits])
    rsp = np.stack([resp[h.start : h.stop] for h in res.hits])
    frf = pyFRF.FRF(int(round(1 / ts)), exc=exc, resp=rsp, window=("force:0.01", "none"))
    theirs = np.squeeze(frf.get_FRF(frf_estimator="H1", frf_form="accelerance"))
    coherent = ours.coherence()[1:, 0] > COHERENT
    assert coherent.sum() > 1000
    diff_db = 20 * np.log10(np.abs(ours.h1()[1:, 0]) / np.abs(theirs[1:]))
    assert np.max(np.abs(diff_db[coherent])) < H1_DB_TOL


@needs_data
def test_modes_match_sdypy_ema_on_the_same_frf():
    EMA = pytest.importorskip("sdypy.EMA")
    recs, ts = _records()
    exc = np.stack([r[1] for r in recs])
    resp = np.stack([r[2] for r in recs])[:, :, None]
    cfg = ImpactConfig(pretrigger=0, offset="none", exp_end=0.1)
    sp = average_hits(exc, resp, ts, 0, [30] * 5, cfg)
    f, h = sp.freq_hz, sp.h1()[:, 0]
    band = (300.0, 2000.0)
    ours = lscf_fit(f, h, band=band, orders=range(2, 41, 2))
    assert len(ours.selected) >= 2
    keep = f <= 5000
    with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
        warnings.simplefilter("ignore")
        model = EMA.Model(
            frf=h[keep][None, :], freq=f[keep], lower=band[0], upper=band[1],
            pol_order_high=40, frf_form="accelerance",
        )  # fmt: skip
        model.get_poles(show_progress=False)
        model.select_closest_poles([m["freq_hz"] for m in ours.selected])
    for m, fn, xi in zip(ours.selected, model.nat_freq, model.nat_xi, strict=True):
        assert abs(m["freq_hz"] / fn - 1) < FREQ_REL_TOL
        # both PolyMAX: the cluster's LSCF damping (before our FRF refinement)
        assert abs(m["lscf_damping_ratio"] / xi - 1) < DAMPING_REL_TOL


def _simulated_hits(fn=20.0, zeta=0.005, ts=1e-3, length=1000, hits=3):
    """Single-sample impulses on an impulse-invariant SDOF mode, records cut short."""
    lam = -zeta * 2 * np.pi * fn + 1j * 2 * np.pi * fn * np.sqrt(1 - zeta**2)
    t = np.arange(length) * ts
    h = np.imag(np.exp(lam * t))
    force = np.zeros((hits, length))
    force[:, 0] = 1.0
    return force, np.tile(h, (hits, 1))[:, :, None], ts


def test_exponential_window_correction_recovers_damping():
    fn, zeta = 20.0, 0.005
    force, resp, ts = _simulated_hits(fn, zeta)
    cfg = ImpactConfig(pretrigger=0, offset="none", force_window=0.01, exp_end=0.01)
    sp = average_hits(force, resp, ts, 0, [1] * 3, cfg)
    fit = lscf_fit(sp.freq_hz, sp.h1()[:, 0], band=(5.0, 60.0), orders=range(2, 21, 2))
    mode = min(fit.selected, key=lambda m: abs(m["freq_hz"] - fn))
    windowed = mode["damping_ratio"]
    fn_c, zeta_c = correct_exponential_damping(mode["freq_hz"], windowed, sp.tau)
    assert windowed > 2 * zeta  # the window's damping dominates without the correction
    assert abs(zeta_c / zeta - 1) < ZETA_REL_TOL
    assert abs(fn_c / fn - 1) < FREQ_REL_TOL


def test_find_hits_record_length_is_the_shortest_spacing():
    force = np.zeros(5000)
    force[[100, 1100, 2600]] = 1.0
    hits = find_hits(force, 1e-3, ImpactConfig(pretrigger=10))
    assert [h.stop - h.start for h in hits] == [1000, 1000, 1000]
    assert [h.accepted for h in hits] == [True, True, True]
