"""Modal analysis of models (sysdiag.modal.analysis) and LSCF on FRFs, against known truths."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from threadpoolctl import threadpool_limits

from sysdiag.data import Channel, IOData
from sysdiag.errors import EstimationError, InputDataError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.pem.estimator import fit_pem
from sysdiag.modal.analysis import (
    lscf_fit,
    lsfd_residues,
    mac,
    modal_analysis,
    stabilization_chart_data,
)
from sysdiag.model.poles import frequency_damping
from sysdiag.model.types import Model, PolyBlock, StateSpaceBlock
from sysdiag.plants.simulate import simulate

SHARED_DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
F16_FILE = SHARED_DATA / "f16_gvt" / "F16Data_FullMSine_Level1.mat"

#: Twin-rotor eq. 11 (ts = 0.2 s) and the factors of eq. 12.
TWIN_A = [1, -3.0077, 3.5001, -1.8096, 0.3407]
TWIN_B = [0.0097, -0.0086, 0.006, 0.0284]
TWIN_TS = 0.2
FREQ_TOL_HZ = 0.001
DAMPING_TOL = 0.002
ROOT_TOL = 0.001
#: 3-DOF chain: relative frequency and damping tolerances of the specification.
CHAIN_FREQ_REL = 0.01
CHAIN_DAMPING_REL = 0.10
CHAIN_TS = 0.002
#: Exact discretisations reproduce the continuous modes to rounding.
EXACT_REL = 1e-6


@pytest.fixture(autouse=True)
def _one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):  # a shared runner: no oversubscription
        yield


def _siso(A, B, nk, ts, F=(1.0,), quantity="other") -> Model:
    return Model(
        "arx",
        ts,
        [Channel("u", role="input")],
        [Channel("y", quantity=quantity)],
        poly=[PolyBlock(A, [B], [1.0], [1.0], [list(F)], [nk])],
    )


# --- twin rotor (eq. 11 / 12) -----------------------------------------------------------------


def test_twin_rotor_modes_lags_and_nonminimum_phase_zeros():
    rep = modal_analysis(_siso(TWIN_A, TWIN_B, 1, TWIN_TS))
    ch = rep.channels["y/u"]
    assert len(ch.modes) == 1
    mode = ch.modes[0]
    # exact roots: 0.34247 Hz, zeta 0.04145
    assert mode["freq_hz"] == pytest.approx(0.342, abs=FREQ_TOL_HZ)
    assert mode["damping_ratio"] == pytest.approx(0.041, abs=DAMPING_TOL)
    lags = sorted(p["pole_z"] for p in ch.real_poles)
    assert lags == pytest.approx([0.469, 0.753], abs=ROOT_TOL)
    assert all(p["kind"] == "lag" for p in ch.real_poles)
    tau = {round(p["pole_z"], 3): p["tau_s"] for p in ch.real_poles}
    assert tau[0.753] == pytest.approx(-TWIN_TS / np.log(0.7530432), rel=1e-6)
    zeros = sorted((z["zero_z"] for z in ch.zeros), key=lambda z: (z[0], z[1]))
    assert zeros[0] == pytest.approx([-1.074, 0.0], abs=ROOT_TOL)
    assert zeros[1] == pytest.approx([0.980, -1.328], abs=ROOT_TOL)
    assert zeros[2] == pytest.approx([0.980, 1.328], abs=ROOT_TOL)
    assert all("non-minimum phase (|z| > 1)" in z["flags"] for z in ch.zeros)
    assert any("3 non-minimum-phase" in f for f in ch.flags)
    assert ch.delay_samples == 1 and ch.delay_s == pytest.approx(TWIN_TS)
    assert ch.integrators == 0 and ch.poles_at_origin == 0
    json.dumps(rep.to_dict())


def test_twin_rotor_factorisation_and_residues():
    ch = modal_analysis(_siso(TWIN_A, TWIN_B, 1, TWIN_TS)).channels["y/u"]
    p = complex(*ch.modes[0]["pole_z"])
    poles = [p, p.conjugate()] + [q["pole_z"] for q in ch.real_poles]
    # eq. 12: A(z) = (z^2 - 2 Re(p) z + |p|^2)(z - 0.753)(z - 0.469)
    assert np.real(np.poly(poles)) == pytest.approx(TWIN_A, abs=1e-9)
    # partial fractions: G(z) = sum r_i / (z - p_i) (strictly proper) at a test point
    num, den = _siso(TWIN_A, TWIN_B, 1, TWIN_TS).transfer(0, 0)
    r_p = complex(*ch.modes[0]["residue_z"])
    zt = 0.3 + 1.7j
    real_res = [np.polyval(num, q) / np.polyval(np.polyder(den), q) for q in poles[2:]]
    total = r_p / (zt - p) + r_p.conjugate() / (zt - p.conjugate())
    total += sum(r / (zt - q) for r, q in zip(real_res, poles[2:], strict=True))
    assert total == pytest.approx(np.polyval(num, zt) / np.polyval(den, zt), rel=1e-10)


def test_continuous_residue_is_the_modal_constant():
    """ZOH of 1/(m s^2 + c s + k): residue at s = lambda is 1 / (2 j m wd) exactly."""
    m, k, c, ts = 2.0, 6000.0, 5.0, 0.002
    a = np.array([[0.0, 1.0], [-k / m, -c / m]])
    sys = (a, np.array([[0.0], [1 / m]]), np.array([[1.0, 0.0]]), np.zeros((1, 1)))
    ad, bd, cd, dd, _ = signal.cont2discrete(sys, ts)
    num, den = signal.ss2tf(ad, bd, cd, dd)
    mdl = _siso([1.0], num[0][1:], 1, ts, F=den)
    mode = modal_analysis(mdl).channels["y/u"].modes[0]
    lam = complex(*mode["pole_s"])
    assert lam == pytest.approx(np.roots([m, c, k])[np.argmax(np.roots([m, c, k]).imag)])
    assert complex(*mode["residue_s"]) == pytest.approx(1 / (2j * m * lam.imag), rel=1e-8)


def test_real_pole_kinds_and_flags():
    ts = 0.1
    # integrator, lag, negative real pole, unstable real pole; a zero outside the circle
    den = np.poly([1.0, 0.5, -0.4, 1.2])
    ch = modal_analysis(_siso(den, [1.0, -2.5], 2, ts)).channels["y/u"]
    kinds = {p["kind"]: p for p in ch.real_poles}
    assert set(kinds) == {"integrator", "lag", "negative real", "unstable"}
    assert kinds["lag"]["tau_s"] == pytest.approx(-ts / np.log(0.5))
    assert kinds["negative real"]["tau_s"] is None
    assert "no continuous equivalent" in kinds["negative real"]["flags"][0]
    assert kinds["unstable"]["tau_s"] == pytest.approx(ts / np.log(1.2))
    assert ch.integrators == 1
    assert ch.delay_samples == 2 and ch.delay_s == pytest.approx(0.2)
    text = " ".join(ch.flags)
    assert "unstable" in text and "integrator" in text and "non-minimum-phase" in text
    assert "negative real" in text
    # an unstable oscillatory pair and one on the unit circle
    for r, flag in ((1.01, "unstable (|z| > 1)"), (1.0, "marginal (|z| = 1)")):
        den = np.real(np.poly([r * np.exp(0.3j), r * np.exp(-0.3j)]))
        mode = modal_analysis(_siso(den, [1.0], 1, ts)).channels["y/u"].modes[0]
        assert flag in mode["flags"]
    s, wn, zeta = frequency_damping(np.exp(-0.1 + 0.5j), 0.5)
    assert s == pytest.approx(-0.2 + 1.0j)
    assert wn == pytest.approx(np.hypot(0.2, 1.0))
    assert zeta == pytest.approx(0.2 / np.hypot(0.2, 1.0))


# --- 3-DOF chain ------------------------------------------------------------------------------

CHAIN_M = np.array([1.0, 1.5, 0.8])
CHAIN_K = np.array([4000.0, 3000.0, 2000.0])
CHAIN_C = np.array([1.0, 0.8, 0.6])


def _chain_matrix(v):
    out = np.zeros((3, 3))
    out[0, 0] = v[0]
    for i in range(1, 3):
        out[i - 1, i - 1] += v[i]
        out[i, i] += v[i]
        out[i - 1, i] -= v[i]
        out[i, i - 1] -= v[i]
    return out


def _chain_ss(inputs=(0,)):
    """Ground - k1 - m1 - k2 - m2 - k3 - m3 (dampers in parallel), force(s) in, positions out."""
    mi = np.diag(1 / CHAIN_M)
    a = np.block(
        [
            [np.zeros((3, 3)), np.eye(3)],
            [-mi @ _chain_matrix(CHAIN_K), -mi @ _chain_matrix(CHAIN_C)],
        ]
    )
    b = np.vstack([np.zeros((3, len(inputs))), mi[:, list(inputs)]])
    c = np.hstack([np.eye(3), np.zeros((3, 3))])
    return a, b, c


def _chain_truth():
    a, _, _ = _chain_ss()
    lam = np.linalg.eigvals(a)
    lam = lam[lam.imag > 0]
    lam = lam[np.argsort(np.abs(lam))]
    return np.abs(lam) / (2 * np.pi), -lam.real / np.abs(lam)  # 3.963, 9.893, 14.543 Hz


def _chain_frf(f_hz, inputs=(0,)):
    a, b, c = _chain_ss(inputs)
    return np.array([c @ np.linalg.solve(2j * np.pi * f * np.eye(6) - a, b) for f in f_hz])


def _assert_modes(freqs, zetas, rel_f=CHAIN_FREQ_REL, rel_z=CHAIN_DAMPING_REL):
    fn, zeta = _chain_truth()
    assert len(freqs) == 3, freqs
    assert np.allclose(freqs, fn, rtol=rel_f), (freqs, fn)
    assert np.allclose(zetas, zeta, rtol=rel_z), (zetas, zeta)


def test_chain_state_space_model_modes():
    a, b, c = _chain_ss()
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c, np.zeros((3, 1))), CHAIN_TS)
    mdl = Model(
        "ss",
        CHAIN_TS,
        [Channel("F", role="input")],
        [Channel(f"x{i + 1}") for i in range(3)],
        ss=StateSpaceBlock(ad, bd, cd, dd),
    )
    rep = modal_analysis(mdl)
    assert set(rep.channels) == {"x1/F", "x2/F", "x3/F"}
    for ch in rep.channels.values():
        _assert_modes(
            [m["freq_hz"] for m in ch.modes], [m["damping_ratio"] for m in ch.modes], EXACT_REL
        )
        assert ch.delay_samples == 1 and not ch.real_poles
        assert ch.modes[0]["freq_std_hz"] is None  # no covariance for state space


def test_chain_polynomial_model_modes():
    a, b, c = _chain_ss()
    ad, bd, cd, dd, _ = signal.cont2discrete((a, b, c[2:], np.zeros((1, 1))), CHAIN_TS)
    num, den = signal.ss2tf(ad, bd, cd, dd)
    mdl = _siso([1.0], num[0][1:], 1, CHAIN_TS, F=den)
    ch = modal_analysis(mdl).channels["y/u"]
    _assert_modes(
        [m["freq_hz"] for m in ch.modes], [m["damping_ratio"] for m in ch.modes], EXACT_REL
    )


@pytest.fixture(scope="module")
def chain_lscf():
    f = np.linspace(0.5, 30.0, 2000)
    h = _chain_frf(f)[:, :, 0]
    rng = np.random.default_rng(0)
    scale = 0.01 * np.sqrt(np.mean(np.abs(h) ** 2, axis=0))  # 1 % complex noise per output
    noise = scale * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape))
    return f, h + noise / np.sqrt(2), lscf_fit(f, h + noise / np.sqrt(2), band=(0.5, 30.0))


def test_chain_lscf_selects_the_three_modes(chain_lscf):
    f, h, res = chain_lscf
    sel = res.selected
    # measured: frequencies within 0.001 %, damping within 0.3 %
    _assert_modes([m["freq_hz"] for m in sel], [m["damping_ratio"] for m in sel])
    for m in sel:
        assert m["n_orders"] >= res.min_orders
        assert len(m["mode_shape"]) == 3
    # LSFD mode shapes vs the exact residues of the continuous model
    a, b, c = _chain_ss()
    lam, vec = np.linalg.eig(a)
    left = np.linalg.inv(vec)
    for m in sel:
        i = int(np.argmin(np.abs(lam - complex(*m["pole_s"]))))
        exact = (c @ vec[:, i]) * (left[i] @ b[:, 0])
        shape = np.array([complex(*v) for v in m["mode_shape"]])
        assert mac(shape, exact) > 0.999
        assert shape == pytest.approx(exact, rel=0.05)


def test_stabilization_chart_data(chain_lscf):
    _, _, res = chain_lscf
    chart = stabilization_chart_data(res)
    n = len(chart["order"])
    assert n > 0 and all(len(chart[k]) == n for k in ("freq_hz", "damping_ratio", "label"))
    assert set(chart["label"]) <= set("ofdvs") and "s" in chart["label"]
    assert chart["selected_freq_hz"] == [m["freq_hz"] for m in res.selected]
    assert len(chart["frf_freq_hz"]) == len(chart["frf_magnitude"]) == res.freq_hz.size
    assert sorted(set(chart["order"])) == [o for o in res.orders if any(
        p for r in res.chart if r["order"] == o for p in r["poles"])]  # fmt: skip
    # labels follow the flags
    for lab, fs, ds, ms in zip(chart["label"], chart["freq_stable"], chart["damping_stable"],
                               chart["mac_stable"], strict=True):  # fmt: skip
        assert (lab != "o") == fs
        if lab == "s":
            assert ds and ms in (True, None)
    json.dumps(chart)
    json.dumps(res.to_dict())


def test_lscf_with_two_inputs_polymax():
    """Matrix-fraction (poly-reference) LSCF: forces on masses 1 and 3."""
    f = np.linspace(0.5, 30.0, 800)
    h = _chain_frf(f, inputs=(0, 2))
    res = lscf_fit(f, h, band=(0.5, 30.0), orders=range(2, 20, 1))
    _assert_modes(
        [m["freq_hz"] for m in res.selected], [m["damping_ratio"] for m in res.selected],
        1e-4, 1e-3,
    )  # fmt: skip
    assert len(res.selected[0]["mode_shape"]) == 6  # ny * nu residue entries


def test_lsfd_reproduces_the_frf():
    f = np.linspace(0.5, 30.0, 500)
    h = _chain_frf(f)[:, :, 0]
    a, _, _ = _chain_ss()
    lam = np.linalg.eigvals(a)
    res, synth = lsfd_residues(f, h, lam[lam.imag > 0])
    assert res.shape == (3, 3, 1)
    assert np.max(np.abs(synth[:, :, 0] - h)) < 1e-8 * np.max(np.abs(h))


def test_lscf_errors():
    f = np.linspace(1, 10, 50)
    with pytest.raises(InputDataError):
        lscf_fit(f, np.ones(49))
    with pytest.raises(InputDataError):
        lscf_fit(f, np.ones(50), band=(5, 2))
    with pytest.raises(EstimationError, match="too few"):
        lscf_fit(f, np.ones(50, complex), orders=[80])
    with pytest.raises(InputDataError):
        lscf_fit(f, np.full(50, np.nan))


# --- uncertainty of modes from an identified model --------------------------------------------


def test_mode_uncertainty_from_an_oe_fit():
    ts, n = 0.002, 10_000
    u = np.random.default_rng([5, 1]).standard_normal(n)
    res = simulate({"type": "sdof", "m": 2.0, "k": 6000.0, "c": 5.0}, u, ts,
                   noise={"snr_db": 30}, seed=5)  # fmt: skip
    data = IOData(res.u_applied, res.y, ts, [Channel("force", "N", "force", "input")],
                  [Channel("x", "m", "displacement", "output")])  # fmt: skip
    mdl = fit_pem(data, IdentifyConfig(structure="oe", nb=2, nf=2, nk=1))
    mode = modal_analysis(mdl).channels["x/force"].modes[0]
    fn = np.sqrt(3000.0) / (2 * np.pi)
    zeta = 5.0 / (2 * np.sqrt(12000.0))
    assert 0 < mode["freq_std_hz"] < 1e-3 * fn
    assert abs(mode["freq_hz"] - fn) < 4 * mode["freq_std_hz"]
    assert abs(mode["damping_ratio"] - zeta) < 4 * mode["damping_std"]


# --- F-16 ground vibration test ---------------------------------------------------------------

F16_PERIOD = 8192
F16_BAND = (2.0, 15.0)


def _f16_frf():
    from scipy.io import loadmat

    d = loadmat(F16_FILE)
    fs = float(d["Fs"].ravel()[0])
    n_per = d["Force"].size // F16_PERIOD
    u = d["Force"].ravel().reshape(n_per, F16_PERIOD)[1:]  # drop the transient period
    y = d["Acceleration"].reshape(3, n_per, F16_PERIOD)[:, 1:]
    um = np.fft.rfft(u, axis=-1).mean(axis=0)
    ym = np.fft.rfft(y, axis=-1).mean(axis=1)
    f = np.fft.rfftfreq(F16_PERIOD, 1 / fs)
    band = (f >= F16_BAND[0]) & (f <= F16_BAND[1])
    excited = np.abs(um) > 0.1 * np.median(np.abs(um[band]))  # full grid 2..15 Hz
    sel = band & excited
    return f[sel], (ym[:, sel] / um[sel]).T


@pytest.mark.skipif(not F16_FILE.exists(), reason="F-16 benchmark data not available")
def test_f16_lscf_finds_wing_bending_and_torsion():
    f, h = _f16_frf()
    assert h.shape == (267, 3)  # every bin of the 2..15 Hz full-grid multisine
    res = lscf_fit(f, h, band=F16_BAND)
    freqs = [m["freq_hz"] for m in res.selected]
    # measured (orders 2..38): 3.479, 3.963, 5.188, 6.610, 7.319, 9.167 Hz
    assert min(abs(fr - 5.2) for fr in freqs) < 0.15, freqs
    assert min(abs(fr - 7.3) for fr in freqs) < 0.2, freqs
    for m in res.selected:
        assert 0 < m["damping_ratio"] < 0.05
    chart = stabilization_chart_data(res)
    assert len(chart["order"]) > 0
