"""Continuous transfer functions from sampled data (issue 20): SRIVC + PEM, ZOH/FOH/delay."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from sysdiag.data import Channel, IOData
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.continuous.srivc import fit_tf
from sysdiag.identify.registry import fit
from sysdiag.model.continuous import ContinuousModel, discretize_tf
from sysdiag.model.types import Model

WN, ZETA, GAIN = 10.0, 0.2, 2.0
TS = 0.01
N = 2000
SNR_DB = 30.0
#: Issue 20: wn within 0.1 %, zeta within 1 % of the truth.
WN_RTOL, ZETA_RTOL = 1e-3, 1e-2
#: Free-run fit of the continuous model and of the discrete OE model agree to this (points).
FIT_TOL = 0.1
#: Noise-free data: continuous poles and those of the discrete OE model mapped by ln(z)/ts.
POLE_RTOL = 1e-6
Z95 = 1.959963984540054
#: 100 seeds: the 95 % intervals of wn and zeta cover between 88 and 99 times (issue 20).
COVER_RANGE_100 = (88, 99)
#: 20 seeds (fast version): binomial(20, 0.95) is below 16 with probability 0.3 %.
COVER_MIN_20 = 16


def _record(seed: int, snr_db: float | None = SNR_DB, n: int = N, delay: float = 0.0):
    rng = np.random.default_rng(seed)
    u = np.sign(rng.standard_normal(n))
    b, f, nk = discretize_tf([GAIN * WN**2], [1, 2 * ZETA * WN, WN**2], TS, "zoh", delay, True)
    y = signal.lfilter(np.r_[np.zeros(nk), b], f, u)
    if snr_db is not None:
        y = y + np.std(y) * 10 ** (-snr_db / 20) * rng.standard_normal(n)
    return IOData(
        u[:, None],
        y[:, None],
        TS,
        [Channel("u", "V", "voltage", "input")],
        [Channel("y", "m", "displacement", "output")],
    )


def _wn_zeta(cm: ContinuousModel):
    """wn, zeta and their standard deviations (delta method) from a1, a2."""
    a1, a2 = cm.values[:2]
    wn, zeta = np.sqrt(a2), a1 / (2 * np.sqrt(a2))
    g_wn = np.array([0.0, 0.5 / np.sqrt(a2)])
    g_z = np.array([1 / (2 * np.sqrt(a2)), -a1 / (4 * a2**1.5)])
    p = cm.covariance[:2, :2]
    return wn, zeta, np.sqrt(g_wn @ p @ g_wn), np.sqrt(g_z @ p @ g_z)


def _cfg(**kw):
    return IdentifyConfig(structure="tf", np=2, nz=0, **kw)


#: Noise-free comparisons keep the absolute signals (removing the means adds a transient).
RAW = {"preprocess": {"remove_mean": False}}


def test_srivc_recovers_wn_and_zeta():
    model = fit(_record(1), _cfg()).model
    wn, zeta, _, _ = _wn_zeta(model.continuous)
    assert abs(wn / WN - 1) < WN_RTOL
    assert abs(zeta / ZETA - 1) < ZETA_RTOL
    assert model.structure == "tf" and model.continuous.hold == "zoh"
    assert model.orders_label() == "TF np=2 nz=0"


def test_srivc_alone_is_close_to_the_refined_estimate():
    model = fit(_record(2), _cfg()).model
    srivc = np.asarray(model.info["srivc_estimate"])
    assert np.allclose(srivc, model.continuous.values, rtol=1e-2)


def _coverage(seeds) -> tuple[int, int]:
    hits_wn = hits_z = 0
    for seed in seeds:
        wn, zeta, s_wn, s_z = _wn_zeta(fit_tf([_record(seed)], _cfg()).continuous)
        hits_wn += abs(wn - WN) <= Z95 * s_wn
        hits_z += abs(zeta - ZETA) <= Z95 * s_z
    return hits_wn, hits_z


def test_srivc_intervals_cover_fast():
    hits = _coverage(range(100, 120))
    assert min(hits) >= COVER_MIN_20, hits


@pytest.mark.slow
def test_srivc_intervals_cover_100_seeds():
    lo, hi = COVER_RANGE_100
    hits = _coverage(range(1000, 1100))
    assert all(lo <= h <= hi for h in hits), hits


def test_free_run_fit_equals_discrete_oe():
    rec = _record(3)
    tf_model = fit(rec, _cfg()).model
    oe_model = fit(rec, IdentifyConfig(structure="oe", nb=2, nf=2, nk=1)).model
    assert abs(tf_model.fit["fit_percent"][0] - oe_model.fit["fit_percent"][0]) < FIT_TOL


def test_noise_free_poles_match_discrete_oe_through_python_control():
    import control

    rec = _record(4, snr_db=None)
    tf_model = fit(rec, _cfg(**RAW)).model
    oe_model = fit(rec, IdentifyConfig(structure="oe", nb=2, nf=2, nk=1, **RAW)).model
    # python-control 0.10 has no d2c: its discrete OE model's poles, mapped by s = ln(z) / ts
    z = np.asarray(oe_model.to_control().poles(), dtype=complex)
    s_oe = np.sort_complex(np.log(z) / TS)
    s_tf = np.sort_complex(np.roots(tf_model.continuous.tf()[1]))
    assert np.allclose(s_tf, s_oe, rtol=POLE_RTOL, atol=0)
    # and the other way: python-control's c2d of the continuous fit gives the OE denominator
    num, den, _ = tf_model.continuous.tf()
    dz = control.c2d(control.tf(num, den), TS, "zoh")
    assert np.allclose(np.ravel(dz.den[0][0]), oe_model.poly[0].F[0], rtol=POLE_RTOL)


def test_discretisation_matches_python_control_zoh_and_foh():
    import control

    num, den = [1.0, 3.0], [1.0, 2.0, 50.0]
    for hold in ("zoh", "foh"):
        b, f, nk = discretize_tf(num, den, TS, hold)
        gd = control.c2d(control.tf(num, den), TS, hold)
        ref_num = np.ravel(gd.num[0][0]) / np.ravel(gd.den[0][0])[0]
        ours = np.r_[np.zeros(nk), b]
        assert np.allclose(ours[: ref_num.size + nk][-ref_num.size :], ref_num, atol=1e-12)
        assert np.allclose(f, np.ravel(gd.den[0][0]) / np.ravel(gd.den[0][0])[0], atol=1e-12)


def test_fractional_delay_is_estimated():
    delay = 0.0234  # 2.34 samples
    model = fit(_record(5, n=3000, delay=delay), _cfg(delay=True)).model
    tau = model.continuous.tf()[2]
    assert abs(tau - delay) < 0.05 * TS
    wn, zeta, _, _ = _wn_zeta(model.continuous)
    assert abs(wn / WN - 1) < WN_RTOL


def test_foh_input_is_identified_with_foh():
    rng = np.random.default_rng(6)
    u = signal.lfilter([1.0], [1, -0.5], rng.standard_normal(N))
    b, f, nk = discretize_tf([GAIN * WN**2], [1, 2 * ZETA * WN, WN**2], TS, "foh")
    y = signal.lfilter(np.r_[np.zeros(nk), b], f, u)
    rec = IOData(u[:, None], y[:, None], TS, [Channel("u")], [Channel("y")])
    model = fit(rec, _cfg(hold="foh", **RAW)).model
    assert np.allclose(model.continuous.values, [2 * ZETA * WN, WN**2, GAIN * WN**2], rtol=1e-6)


def test_model_round_trip_and_bode_is_the_continuous_response():
    from sysdiag.frequency.model import model_frequency_response

    model = fit(_record(7), _cfg()).model
    back = Model.from_dict(
        __import__("json").loads(
            __import__("sysdiag.artifacts.jsonio", fromlist=["dumps"]).dumps(model.to_dict())
        )
    )
    assert np.allclose(back.continuous.values, model.continuous.values, rtol=1e-12)
    assert np.allclose(back.covariance, model.covariance, rtol=1e-9)
    freq = np.array([0.5, 1.59, 10.0])
    fr = model_frequency_response(back, freq)
    num, den, _ = model.continuous.tf()
    s = 2j * np.pi * freq
    assert np.allclose(fr.response[:, 0, 0], np.polyval(num, s) / np.polyval(den, s), rtol=1e-12)
    assert fr.band_method == "delta" and np.all(np.isfinite(fr.std_mag))
