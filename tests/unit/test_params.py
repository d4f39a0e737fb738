"""Physical-parameter templates (sysdiag.params.sdof) against known truths."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import signal
from threadpoolctl import threadpool_limits

from sysdiag.data import Channel, IOData
from sysdiag.errors import ConfigError, EstimationError, InputDataError
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.pem.estimator import fit_pem
from sysdiag.model.delta import model_with_parameters, numerical_jacobian
from sysdiag.model.types import Model, PolyBlock, StateSpaceBlock
from sysdiag.params.sdof import (
    bootstrap_intervals,
    damping_from_peak_ratio,
    linear_template_from_data,
    parse_template,
    rigid_stage_from_data,
    sdof_from_model,
    stiffness_from_static_db,
)
from sysdiag.plants.simulate import discretize, simulate

TS = 0.002
N_SAMPLES = 10_000  # 20 s
TRUTH = {"m": 2.0, "k": 6000.0, "c": 5.0}
SNR_DB = 30.0
UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2"}
CFG = {
    "displacement": IdentifyConfig(structure="oe", nb=2, nf=2, nk=1),
    "velocity": IdentifyConfig(structure="oe", nb=2, nf=2, nk=1),
    "acceleration": IdentifyConfig(structure="oe", nb=3, nf=2, nk=0),
}
#: m, k, c of the OE fits: relative error bound required for every seed.
PEM_REL_TOL = 0.005
#: frf-reading on the same fits: read on the continuous equivalent (no ZOH half-sample lag, which
#: moved the -90 degree crossing by -0.125 % and m by +0.25 %), as close as the pole/gain map.
FRF_READING_REL_TOL = 0.005
#: Exact ZOH models: the pole/gain map is exact up to rounding of ss2tf.
EXACT_REL_TOL = 1e-7
N_ACCURACY_SEEDS = 20
#: Coverage over 100 seeds (an OE fit takes about 10 ms with one BLAS thread, so the full test
#: runs by default): 88..99 as specified. With a true coverage of 95 %, Binomial(100, 0.95)
#: gives P(count <= 87) = 0.15 % and P(count = 100) = 0.59 %.
N_COVERAGE_SEEDS = 100
COVERAGE_BAND = (88, 99)


@pytest.fixture(autouse=True)
def _one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):  # a shared runner: no oversubscription
        yield


def _record(seed: int, output: str, snr_db: float | None = SNR_DB) -> IOData:
    """20 s of white random force into the nozzle SDOF, white output noise."""
    u = np.random.default_rng([seed, 1]).standard_normal(N_SAMPLES)  # independent of the noise
    plant = {"type": "sdof", **TRUTH, "output": output}
    noise = {"snr_db": snr_db} if snr_db is not None else None
    res = simulate(plant, u, TS, noise=noise, seed=seed)
    return IOData(
        res.u_applied,
        res.y,
        TS,
        [Channel("force", "N", "force", "input")],
        [Channel("x", UNITS[output], output, "output")],
    )


_FITS: dict[tuple[str, int], Model] = {}


def _fit(output: str, seed: int) -> Model:
    key = (output, seed)
    if key not in _FITS:
        _FITS[key] = fit_pem(_record(seed, output), CFG[output])
    return _FITS[key]


def _exact_model(output: str, cov_scale: float = 1e-14) -> Model:
    """The exact ZOH discretisation of the SDOF as an OE PolyBlock."""
    d = discretize({"type": "sdof", **TRUTH, "output": output}, TS)
    num, den = signal.ss2tf(d.A, d.B, d.C, d.D)
    num = num[0]
    nk = int(np.argmax(np.abs(num) > 1e-12 * np.max(np.abs(num))))
    blk = PolyBlock([1.0], [num[nk:]], [1.0], [1.0], [den], [nk])
    n = blk.parameter_vector().size
    return Model(
        "oe",
        TS,
        [Channel("force", "N", "force", "input")],
        [Channel("x", UNITS[output], output, "output")],
        poly=[blk],
        covariance=cov_scale * np.eye(n),
    )


def _rel(p, name: str) -> float:
    return p.value(name) / TRUTH[name] - 1.0


# --- exact models -----------------------------------------------------------------------------


@pytest.mark.parametrize("output", ["displacement", "velocity", "acceleration"])
def test_exact_zoh_model_gives_exact_parameters(output):
    p = sdof_from_model(_exact_model(output))
    for name in "mkc":
        assert abs(_rel(p, name)) < EXACT_REL_TOL, name
    wn = np.sqrt(TRUTH["k"] / TRUTH["m"])
    assert p.value("fn_hz") == pytest.approx(wn / (2 * np.pi), rel=EXACT_REL_TOL)
    zeta = TRUTH["c"] / (2 * np.sqrt(TRUTH["k"] * TRUTH["m"]))
    assert p.value("zeta") == pytest.approx(zeta, rel=EXACT_REL_TOL)
    assert p.value("compliance") == pytest.approx(1 / TRUTH["k"], rel=EXACT_REL_TOL)
    assert p.parameters["m"]["unit"] == "kg" and p.parameters["k"]["unit"] == "N/m"
    assert p.parameters["c"]["unit"] == "N s/m"
    assert p.checks == []
    assert p.info["quantity"] == output
    json.dumps(p.to_dict())


@pytest.mark.parametrize("output", ["displacement", "velocity", "acceleration"])
def test_frf_reading_on_exact_model(output):
    """The graphical procedure on the exact model's continuous equivalent: exact."""
    p = sdof_from_model(_exact_model(output), method="frf-reading")
    for name in "mkc":
        assert abs(_rel(p, name)) < EXACT_REL_TOL, (name, p.value(name))
    r = p.info["readings"]
    assert r["f_phase_crossing_hz"] == pytest.approx(p.value("fn_hz"))
    if output == "displacement":
        assert p.value("k") == pytest.approx(10 ** (-r["G0_dB"] / 20), rel=1e-12)
        assert p.value("k") == pytest.approx(TRUTH["k"], rel=1e-9)  # G(1) = 1/k under ZOH
        assert r["phase_crossing_deg"] == -90.0
        assert p.value("zeta") == pytest.approx(damping_from_peak_ratio(r["peak_ratio"]))
    if output == "acceleration":
        assert p.value("m") == pytest.approx(10 ** (-r["Ginf_dB"] / 20), rel=1e-12)
    if output == "velocity":
        lo, hi = r["f_half_power_hz"]
        assert lo < r["peak_hz"] < hi


def test_state_space_model_without_covariance():
    d = discretize({"type": "sdof", **TRUTH, "output": "displacement"}, TS)
    mdl = Model("ss", TS, [Channel("force", "N", "force", "input")],
                [Channel("x", "m", "displacement", "output")],
                ss=StateSpaceBlock(d.A, d.B, d.C, d.D))  # fmt: skip
    p = sdof_from_model(mdl)
    for name in "mkc":
        assert abs(_rel(p, name)) < EXACT_REL_TOL
        assert p.parameters[name]["ci95"] is None
    assert any("no parameter covariance" in c for c in p.checks)


def test_paper_readings():
    # the nozzle paper: G(0) = -75.4481 dB gives k = 5921 N/m; 55.257 rad/s is 8.79 Hz
    assert stiffness_from_static_db(-75.4481) == pytest.approx(5921.1, abs=0.1)
    assert 55.257 / (2 * np.pi) == pytest.approx(8.794, abs=1e-3)


@pytest.mark.parametrize("zeta", [0.01, 0.0228, 0.2, 0.5, 0.7])
def test_damping_from_peak_ratio_inverts_the_exact_relation(zeta):
    q = 1.0 / (2 * zeta * np.sqrt(1 - zeta**2))
    assert damping_from_peak_ratio(q) == pytest.approx(zeta, rel=1e-12)
    assert damping_from_peak_ratio(q, "approximate") == pytest.approx(1 / (2 * q))
    assert np.isnan(damping_from_peak_ratio(0.9))


def test_delta_method_helpers_round_trip():
    mdl = _exact_model("displacement")
    theta = mdl.parameter_vector()
    again = model_with_parameters(mdl, theta + 1.0)
    assert np.allclose(again.parameter_vector(), theta + 1.0)
    jac = numerical_jacobian(lambda t: np.array([t[0] ** 2, t[0] * t[1]]), np.array([3.0, 2.0]))
    assert np.allclose(jac, [[6.0, 0.0], [2.0, 3.0]], rtol=1e-8)


# --- OE fits on the simulated nozzle ----------------------------------------------------------


@pytest.mark.parametrize("output", ["displacement", "acceleration"])
def test_pem_fits_give_m_k_c_within_half_a_percent(output):
    worst = {n: 0.0 for n in "mkc"}
    worst_frf = {n: 0.0 for n in "mkc"}
    for seed in range(N_ACCURACY_SEEDS):
        model = _fit(output, seed)
        p = sdof_from_model(model)
        for n in "mkc":
            worst[n] = max(worst[n], abs(_rel(p, n)))
        r = sdof_from_model(model, method="frf-reading")
        for n in "mkc":
            worst_frf[n] = max(worst_frf[n], abs(_rel(r, n)))
        if output == "displacement":
            g0 = r.info["readings"]["G0_dB"]
            assert r.value("k") == pytest.approx(10 ** (-g0 / 20), rel=1e-12)
            assert r.value("m") == pytest.approx(
                r.value("k") / (2 * np.pi * r.info["readings"]["f_phase_crossing_hz"]) ** 2
            )
    # measured (seeds 0..19), m / k / c: displacement 0.087 / 0.089 / 0.100 %,
    # acceleration 0.129 / 0.130 / 0.297 %
    assert max(worst.values()) < PEM_REL_TOL, worst
    # measured: displacement 0.090 / 0.089 / 0.100 %, acceleration 0.129 / 0.130 / 0.153 %
    # (before the hold was removed: 0.32 / 0.09 / 0.23 % and 0.38 / 0.63 / 0.41 %)
    assert max(worst_frf.values()) < FRF_READING_REL_TOL, worst_frf


def _coverage(output: str, seeds) -> dict[str, int]:
    count = {n: 0 for n in "mkc"}
    for seed in seeds:
        p = sdof_from_model(_fit(output, seed))
        for n in "mkc":
            lo, hi = p.parameters[n]["ci95"]
            count[n] += lo <= TRUTH[n] <= hi
    return count


@pytest.mark.parametrize("output", ["displacement", "acceleration"])
def test_interval_coverage_100_seeds(output):
    count = _coverage(output, range(N_COVERAGE_SEEDS))
    # measured: displacement m 96, k 95, c 98; acceleration m 92, k 93, c 96
    for n, c in count.items():
        assert COVERAGE_BAND[0] <= c <= COVERAGE_BAND[1], (n, c)


def test_velocity_template_on_a_fit():
    p = sdof_from_model(_fit("velocity", 0))
    for n in "mkc":
        assert abs(_rel(p, n)) < PEM_REL_TOL


# --- errors and checks ------------------------------------------------------------------------


def _poly_model(F, B=(1.0,), nk=1, quantity="displacement", unit="m") -> Model:
    blk = PolyBlock([1.0], [list(B)], [1.0], [1.0], [list(F)], [nk])
    return Model(
        "oe",
        TS,
        [Channel("force", "N", "force", "input")],
        [Channel("x", unit, quantity, "output")],
        poly=[blk],
    )


def test_no_complex_pair_raises_estimation_error():
    mdl = _poly_model(np.poly([0.9, 0.5]))  # two real poles: overdamped, not an SDOF
    with pytest.raises(EstimationError, match="no complex pole pair") as info:
        sdof_from_model(mdl)
    assert info.value.exit_code == 3
    assert "spring-mass-damper" in str(info.value)


def test_quantity_mismatch_raises_input_data_error():
    mdl = _exact_model("acceleration")
    with pytest.raises(InputDataError, match="measures acceleration") as info:
        sdof_from_model(mdl, quantity="displacement")
    assert info.value.exit_code == 2
    with pytest.raises(InputDataError):
        sdof_from_model(mdl, quantity="jerk")
    with pytest.raises(InputDataError):
        sdof_from_model(mdl, method="guess")
    with pytest.raises(InputDataError):
        sdof_from_model(mdl, output=3)


def test_acceleration_template_needs_feedthrough():
    mdl = _poly_model([1.0, -1.98, 0.995], B=(0.5, -1.0, 0.5), nk=1, quantity="other", unit="")
    with pytest.raises(EstimationError, match="biproper"):
        sdof_from_model(mdl, quantity="acceleration")


def test_checks_flag_unphysical_and_higher_order_models():
    r = 1.001  # a pole pair outside the unit circle: negative damping
    den = np.real(np.poly([r * np.exp(0.1j), r * np.exp(-0.1j)]))
    p = sdof_from_model(_poly_model(den, B=(1e-6, 1e-6)))
    assert any("c = " in c and "not physical" in c for c in p.checks)
    assert any("unstable" in c for c in p.checks)
    assert any("no parameter covariance" in c for c in p.checks)
    assert p.parameters["m"]["ci95"] is None
    # two modes: the larger resonance is used, with a note
    den2 = np.real(np.poly([0.99 * np.exp(0.1j), 0.99 * np.exp(-0.1j), 0.9, 0.3]))
    p2 = sdof_from_model(_poly_model(den2, B=(1e-3, 1e-3)))
    assert p2.info["n_poles"] == 4
    assert any("the model has 4 poles" in c for c in p2.checks)


def test_unknown_quantity_is_never_assumed_and_non_si_units():
    mdl = _poly_model(_exact_model("displacement").poly[0].F[0], B=(1e-6, 1e-6), unit="mm")
    mdl.outputs = [Channel("x", "mm", "other", "output")]
    with pytest.raises(InputDataError, match="quantity 'other'") as info:
        sdof_from_model(mdl)
    assert "--quantity displacement" in info.value.hint  # what the unit says
    with pytest.raises(InputDataError, match=r"mm \(displacement\)"):
        sdof_from_model(mdl, quantity="velocity")
    p = sdof_from_model(mdl, quantity="displacement")
    assert p.info["quantity"] == "displacement"
    assert p.parameters["k"]["unit"] == "N/mm"
    assert any("not SI" in c for c in p.checks)


# --- time-data templates ----------------------------------------------------------------------

STAGE = {"M": 1.5, "Fv": 4.0, "Fc": 2.0, "F0": 0.5}
#: Rigid stage from a noisy position: relative error bound (measured M +0.06 %, Fv +0.09 %,
#: Fc -0.13 %, F0 +0.08 %).
STAGE_REL_TOL = 0.01
EULER_SUBSTEPS = 20
#: Position noise of the stage record (m; the stroke is about 0.5 m).
POSITION_NOISE = 1e-6


def _stage_clean(seed: int = 0) -> IOData:
    """Fine-step (semi-implicit) Euler of M a = F - Fv v - Fc sign(v) - F0, continuous force."""
    rng = np.random.default_rng(seed)
    n = 10_000
    b, a = signal.butter(4, 20 * 2 * TS)
    wiggle = signal.lfilter(b, a, rng.standard_normal(n + 1)) * 3.0

    def force(t):
        k = t / TS
        i = int(k)
        fr = k - i
        smooth = 8 * np.sin(2 * np.pi * 0.7 * t) + 4 * np.sin(2 * np.pi * 1.9 * t + 1)
        return smooth + wiggle[i] * (1 - fr) + wiggle[i + 1] * fr

    dt = TS / EULER_SUBSTEPS
    x, f = np.zeros(n), np.zeros(n)
    pos, vel = 0.0, 0.0
    for k in range(n):
        x[k], f[k] = pos, force(k * TS)
        for s in range(EULER_SUBSTEPS):
            fk = force(k * TS + s * dt)
            acc = (fk - STAGE["Fv"] * vel - STAGE["Fc"] * np.sign(vel) - STAGE["F0"]) / STAGE["M"]
            vel += acc * dt
            pos += vel * dt
    return IOData(
        f,
        x,
        TS,
        [Channel("force", "N", "force", "input")],
        [Channel("pos", "m", "displacement", "output")],
    )


def _noisy(rec: IOData, std: float, seed: int) -> IOData:
    y = rec.y + std * np.random.default_rng(seed).standard_normal(rec.y.shape)
    return IOData(rec.u, y, rec.ts, rec.inputs, rec.outputs)


@pytest.fixture(scope="module")
def stage_clean() -> IOData:
    return _stage_clean()


@pytest.fixture(scope="module")
def stage_record(stage_clean) -> IOData:
    return _noisy(stage_clean, POSITION_NOISE, 1)


def test_rigid_stage_from_position(stage_record):
    p = rigid_stage_from_data(stage_record)
    for name, truth in STAGE.items():
        assert p.value(name) == pytest.approx(truth, rel=STAGE_REL_TOL), name
        assert p.parameters[name]["std"] > 0
    assert p.parameters["M"]["unit"] == "kg" and p.parameters["Fv"]["unit"] == "N s/m"
    assert p.checks == []
    assert 0.8 < p.info["fraction_used"] < 1.0
    json.dumps(p.to_dict())


def test_rigid_stage_interval_is_not_anti_conservative(stage_clean):
    """Newey-West std vs the Monte Carlo spread over 20 position-noise draws (30 um noise)."""
    fits = [rigid_stage_from_data(_noisy(stage_clean, 3e-5, 100 + s)) for s in range(20)]
    mc = np.std([[p.value(n) for n in STAGE] for p in fits], axis=0, ddof=1)
    hac = np.mean([[p.parameters[n]["std"] for n in STAGE] for p in fits], axis=0)
    # measured ratios 1.7 .. 2.6: conservative (regressor noise and the smooth model error of
    # the simulation both enter the residual), never below the actual spread
    assert np.all(hac / mc > 0.8) and np.all(hac / mc < 5.0), hac / mc


def test_rigid_stage_from_velocity_channel(stage_record):
    v = np.gradient(stage_record.y[:, 0], TS)
    rec = IOData(
        stage_record.u,
        v,
        TS,
        stage_record.inputs,
        [Channel("vel", "m/s", "velocity", "output")],
    )
    p = rigid_stage_from_data(rec)
    assert p.info["velocity"] == "vel"
    assert p.parameters["M"]["unit"] == "kg"
    for name, truth in STAGE.items():
        assert p.value(name) == pytest.approx(truth, rel=0.05), name


def test_rigid_stage_without_reversal_is_singular():
    t = np.arange(5000) * TS
    x = 0.1 * t + 0.01 * np.sin(2 * np.pi * 0.5 * t)  # velocity stays positive
    f = 1.5 * -0.01 * (np.pi) ** 2 * np.sin(2 * np.pi * 0.5 * t) + 2.5
    rec = IOData(f, x, TS, [Channel("force", "N", "force", "input")],
                 [Channel("pos", "m", "displacement", "output")])  # fmt: skip
    with pytest.raises(EstimationError, match="linearly dependent"):
        rigid_stage_from_data(rec)
    with pytest.raises(InputDataError, match="position or velocity"):
        rigid_stage_from_data(IOData(f, x, TS, [Channel("force", "N", "force", "input")]))


@pytest.fixture(scope="module")
def sdof_smooth_record() -> IOData:
    """The nozzle SDOF driven by a force band-limited to 20 Hz (ZOH), 60 dB output noise."""
    rng = np.random.default_rng(7)
    b, a = signal.butter(4, 20 * 2 * TS)
    u = signal.lfilter(b, a, rng.standard_normal(N_SAMPLES)) * 50
    res = simulate({"type": "sdof", **TRUTH, "output": "displacement"}, u, TS,
                   noise={"snr_db": 60}, seed=8)  # fmt: skip
    return IOData(res.u_applied, res.y, TS, [Channel("force", "N", "force", "input")],
                  [Channel("x", "m", "displacement", "output")])  # fmt: skip


def test_linear_template_recovers_sdof(sdof_smooth_record):
    tpl = "force = m * d2(x)/dt2 + c * d(x)/dt + k * x"
    p = linear_template_from_data(sdof_smooth_record, tpl, zoh_inputs=True)
    # measured: m -0.19 %, k -0.19 %, c -0.11 % (sampled-data effects of the 20 Hz excitation)
    for name in "mkc":
        assert abs(_rel(p, name)) < 0.01, (name, p.value(name))
    assert p.parameters["k"]["unit"] == "N/(m)"
    assert p.parameters["m"]["unit"] == "N/(m/s^2)"
    # the same template as a dict of regressors
    q = linear_template_from_data(
        sdof_smooth_record,
        {"m": "d2(x)/dt2", "c": "d(x)/dt", "k": "x"},
        target="force",
        zoh_inputs=True,
    )
    for name in "mkc":
        assert q.value(name) == pytest.approx(p.value(name), rel=1e-12)
    # without the ZOH correction the half-sample lag of the force biases c by -5.1 %
    r = linear_template_from_data(sdof_smooth_record, tpl)
    assert abs(_rel(r, "c")) > abs(_rel(p, "c"))


def test_linear_template_known_terms_and_offsets(sdof_smooth_record):
    # k known: moved to the target; an offset f0 estimated (truth 0)
    p = linear_template_from_data(
        sdof_smooth_record, "force = m * d2(x)/dt2 + c * d(x)/dt + 6000 * x + f0", zoh_inputs=True
    )
    assert set(p.parameters) == {"m", "c", "f0"}
    assert p.value("m") == pytest.approx(TRUTH["m"], rel=0.01)
    assert abs(p.value("f0")) < 0.05
    assert "6000*x" in p.info["template"]


def test_template_grammar_is_safe_and_strict():
    ch = ["force", "x", "v"]
    t = parse_template("force = -m*d2(x)/dt2 + 2*c*sign(d(x)/dt) - k*x*abs(v) + f0", ch)
    assert t.parameters == ["m", "c", "k", "f0"]
    assert t.terms[0].coef == -1.0 and t.terms[1].coef == 2.0
    assert t.terms[1].signals[0].func == "sign" and t.terms[1].signals[0].deriv == 1
    assert t.terms[3].signals == ()
    bad = [
        "force = m * k * x",  # not linear in the parameters
        "force = __import__('os').system('ls')",  # no eval: unexpected characters
        "force = m ** x",
        "force = x",  # no parameter
        "force m * x",  # no '='
        "force = d * x",  # reserved name as parameter
        "force = m * d(x)/dq",
    ]
    for text in bad:
        with pytest.raises(ConfigError):
            parse_template(text, ch)
    with pytest.raises(InputDataError, match="not a channel"):
        parse_template("force = m * d(y)/dt", ch)
    with pytest.raises(InputDataError, match="not a channel"):
        parse_template("thrust = m * x", ch)
    with pytest.raises(ConfigError):
        parse_template({"x": "x"}, ch, target="force")  # parameter named like a channel
    with pytest.raises(ConfigError):
        parse_template({"m": "x"}, ch)  # no target


def test_bootstrap_intervals_agree_with_the_sandwich_covariance(stage_record):
    hac = rigid_stage_from_data(stage_record)
    p = bootstrap_intervals(rigid_stage_from_data, stage_record, n_boot=40, segments=10, seed=1)
    for name, truth in STAGE.items():
        lo, hi = p.parameters[name]["ci95"]
        assert lo < p.value(name) < hi
        assert p.value(name) == pytest.approx(truth, rel=STAGE_REL_TOL)
        assert "bootstrap" in p.parameters[name]["method"]
        # the Newey-West std is conservative (see the test above); measured ratios 0.44 .. 0.98
        ratio = p.parameters[name]["std"] / hac.parameters[name]["std"]
        assert 0.2 < ratio < 2.5, (name, ratio)
    assert p.info["bootstrap"]["failed"] == 0
    with pytest.raises(InputDataError):
        bootstrap_intervals(rigid_stage_from_data, stage_record, segments=1)
