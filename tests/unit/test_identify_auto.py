"""The automatic mode (``identify.structure: auto``) and the PEM order search (issue 14, 3-4).

Truths are simulated plants: an OE(2,2,1) and an OE(3,3,1) plant with white output noise, an
ARMAX and a BJ plant with coloured equation noise.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import lfilter

from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError
from sysdiag.identify.auto_score import make_split, model_label, score_model
from sysdiag.identify.config import AutoConfig, GridConfig, IdentifyConfig
from sysdiag.identify.order import select_order
from sysdiag.identify.pem.estimator import fit_pem
from sysdiag.identify.registry import fit

#: OE(2,2,1): lightly damped pair, significant b1 and b2.
OE2 = {"b": [0.5, 0.3], "f": np.poly([0.8 + 0.4j, 0.8 - 0.4j]).real}
#: OE(3,3,1) of the order-search test: three well separated poles, three distinct taps.
OE3 = {"b": [1.0, -0.8, 0.5], "f": np.poly([0.9, 0.6 + 0.6j, 0.6 - 0.6j]).real}
ARMAX = {
    "a": np.poly([0.85 + 0.3j, 0.85 - 0.3j]).real,
    "b": [1.0, 0.5],
    "c": [1.0, 0.7],
}
BJ = {
    "b": [1.0, 0.5],
    "f": np.poly([0.9 + 0.2j, 0.9 - 0.2j]).real,
    "c": [1.0, 0.5],
    "d": [1.0, -0.9],
}
#: Truth-relative pole error of the auto mode's OE(2,2,1) at 30 dB SNR, 4000 samples.
POLE_TOL = 0.01
#: The auto choice's held-out RMS against the true structure's (issue 14, item 3).
HELDOUT_RATIO = 1.05
#: ``identify --grid --structure oe`` must select the true orders in this many of 20 seeds.
GRID_HITS_OF_20 = 18


def _oe_record(plant, n, seed, snr_db=30.0, nk=1):
    rng = np.random.default_rng(seed)
    u = rng.standard_normal(n)
    y0 = lfilter(np.r_[np.zeros(nk), plant["b"]], plant["f"], u)
    y = y0 + rng.standard_normal(n) * y0.std() * 10 ** (-snr_db / 20)
    return IOData(u[:, None], y[:, None], 1.0)


def _armax_record(n, seed, noise=0.3):
    rng = np.random.default_rng(seed)
    u, e = rng.standard_normal(n), noise * rng.standard_normal(n)
    y = lfilter(np.r_[0.0, ARMAX["b"]], ARMAX["a"], u) + lfilter(ARMAX["c"], ARMAX["a"], e)
    return IOData(u[:, None], y[:, None], 1.0)


def _bj_record(n, seed, noise=0.3):
    rng = np.random.default_rng(seed)
    u, e = rng.standard_normal(n), noise * rng.standard_normal(n)
    y = lfilter(np.r_[0.0, BJ["b"]], BJ["f"], u) + lfilter(BJ["c"], BJ["d"], e)
    return IOData(u[:, None], y[:, None], 1.0)


def _selected(model):
    rows = model.info["auto"]["candidates"]
    chosen = [r for r in rows if r["selected"]]
    assert len(chosen) == 1
    return chosen[0]


# -- config --


def test_auto_is_the_default_and_orders_without_a_structure_stay_arx():
    assert IdentifyConfig().structure == "auto"
    assert IdentifyConfig(nk=2).structure == "auto"  # a delay alone is a hint to auto
    assert IdentifyConfig(na=2, nb=2).structure == "arx"
    assert IdentifyConfig(grid=GridConfig()).structure == "arx"
    assert IdentifyConfig(structure="oe", nb=2, nf=2).structure == "oe"
    assert IdentifyConfig.model_validate({"nb": 3}).structure == "arx"
    with pytest.raises(ValueError, match="candidates"):
        AutoConfig(candidates=["ssest"])


def test_labels():
    assert model_label("oe", {"nb": 2, "nf": 2, "nk": 1}) == "OE nb=2 nf=2 nk=1"
    assert model_label("moesp", {"order": 4}) == "MOESP n=4"
    assert model_label("arx", {"na": 2, "nb": [1, 2], "nk": [1, 0]}) == "ARX na=2 nb=1,2 nk=1,0"


# -- the automatic choice --


def test_auto_finds_the_oe_plant_and_records_why():
    data = _oe_record(OE2, 4000, seed=1)
    model = fit(data, IdentifyConfig()).model
    info = model.info["auto"]
    assert model.structure == "oe"
    assert model.poly[0].orders["nb"] == [2] and model.poly[0].orders["nf"] == [2]
    assert model.poly[0].orders["nk"] == [1]
    poles = np.sort_complex(np.roots(model.poly[0].F[0]))
    true = np.sort_complex(np.roots(OE2["f"]))
    assert np.max(np.abs(poles - true) / np.abs(true)) < POLE_TOL
    assert info["chosen"] == "OE nb=2 nf=2 nk=1" and info["delay"]["nk"] == 1
    assert info["scheme"] == "penalised" and "fitted on all the data" in info["holdout"]
    assert "BIC factor" in info["rule"] and "fewest parameters" in info["rule"]
    win = _selected(model)
    ok = [r for r in info["candidates"] if r["status"] == "ok"]
    assert win["score"] <= min(r["score"] for r in ok) * (1 + AutoConfig().tolerance)
    assert all(r["n_params"] >= win["n_params"] for r in ok if r["score"] <= win["score"])
    for r in ok:
        assert set(r) >= {"structure", "label", "n_params", "heldout_rms", "heldout_fit", "time_s"}
    # The old default is in the table, and the choice beats it.
    ref = next(r for r in info["candidates"] if r["label"] == "ARX na=2 nb=2 nk=1")
    assert ref["score"] > win["score"]
    families = {r["structure"] for r in info["candidates"]}
    assert families == {"arx", "moesp", "oe", "armax", "bj"}


@pytest.mark.parametrize(("make", "structure", "orders"), [
    (_armax_record, "armax", {"na": 2, "nb": 2, "nc": 1, "nk": 1}),
    (_bj_record, "bj", {"nb": 2, "nc": 1, "nd": 1, "nf": 2, "nk": 1}),
])  # fmt: skip
def test_auto_choice_simulates_as_well_as_the_true_structure(make, structure, orders):
    data = make(6000, seed=4)
    cfg = IdentifyConfig()
    model = fit(data, cfg).model
    split = make_split([data], cfg.auto.holdout, cfg.auto.scheme)
    true_cfg = IdentifyConfig(structure=structure, **orders)
    _, _, true_score = score_model(fit_pem(split.est, true_cfg), split)
    win = _selected(model)
    assert win["score"] <= HELDOUT_RATIO * true_score, (win["label"], win["score"], true_score)


#: A robot-arm-like OE(4,4,1) plant: two lightly damped modes, driven by a linear sine sweep.
SWEPT = {
    "b": [0.2, -0.1, 0.15, 0.05],
    "f": np.poly([0.95 * np.exp(1j * s * 0.3) for s in (1, -1)]
                 + [0.9 * np.exp(1j * s * 1.2) for s in (1, -1)]).real,
}  # fmt: skip
#: Free-run NRMSE of the choice on a fresh noise-free sweep against the true structure's fit.
SWEPT_RATIO = 1.05
#: The end-of-record hold-out's choice on the sweep is worse than the penalised one by more.
HOLDOUT_WORSE = 5.0


def _swept_record(n, seed, snr_db=30.0):
    from scipy.signal import chirp

    rng = np.random.default_rng(seed)
    u = chirp(np.arange(n), 0.005, n, 0.45, method="linear")
    y0 = lfilter(np.r_[0.0, SWEPT["b"]], SWEPT["f"], u)
    y = y0 + rng.standard_normal(n) * y0.std() * 10 ** (-snr_db / 20)
    return IOData(u[:, None], y[:, None], 1.0), y0


def test_swept_input_the_penalised_scheme_finds_the_plant():
    """The robot arm's failure (issue 14): on a sine sweep the held-out end of the record holds
    frequencies the estimation part never saw, and the end hold-out chose a model that
    simulates badly; fitted on all of it and penalised, the true OE structure wins."""
    from sysdiag.model.simulate import simulate

    data, _ = _swept_record(1000, seed=1)
    fresh, y0 = _swept_record(1000, seed=2)

    def nrmse(model):
        return float(np.linalg.norm(simulate(model, fresh.u)[:, 0] - y0) / np.linalg.norm(y0))

    auto = AutoConfig(candidates=["arx", "oe"], max_order=4)
    model = fit(data, IdentifyConfig(auto=auto)).model
    assert model.info["auto"]["chosen"] == "OE nb=4 nf=4 nk=1"
    truth = fit(data, IdentifyConfig(structure="oe", nb=4, nf=4, nk=1)).model
    assert nrmse(model) <= SWEPT_RATIO * nrmse(truth)
    old = fit(data, IdentifyConfig(auto=auto.model_copy(update={"scheme": "holdout"}))).model
    assert nrmse(old) > HOLDOUT_WORSE * nrmse(model)


def test_candidates_narrow_the_search():
    data = _oe_record(OE2, 3000, seed=2)
    model = fit(data, IdentifyConfig(auto=AutoConfig(candidates=["arx"]))).model
    assert model.structure == "arx"
    assert {r["structure"] for r in model.info["auto"]["candidates"]} == {"arx"}
    model = fit(data, IdentifyConfig(auto=AutoConfig(candidates=["oe"]))).model
    rows = model.info["auto"]["candidates"]
    assert model.structure == "oe"
    probe = next(r for r in rows if r["structure"] == "moesp")
    assert probe["status"] == "excluded" and "order probe" in probe["note"]


def test_a_failing_candidate_is_a_note_not_a_failure(monkeypatch):
    from sysdiag.identify.pem import estimator

    real = estimator.fit_pem

    def flaky(records, cfg, progress=None, threads=None):
        if cfg.structure == "bj":
            raise EstimationError("PEM: singular Jacobian at the estimate (condition inf)")
        return real(records, cfg, progress=progress, threads=threads)

    monkeypatch.setattr(estimator, "fit_pem", flaky)
    model = fit(_oe_record(OE2, 3000, seed=3), IdentifyConfig()).model
    bj = [r for r in model.info["auto"]["candidates"] if r["structure"] == "bj"]
    assert bj and all(r["status"] == "failed" and "singular Jacobian" in r["note"] for r in bj)
    assert model.structure == "oe"


def test_the_time_budget_skips_candidates_but_keeps_a_model():
    cfg = IdentifyConfig(auto=AutoConfig(budget_s=1e-6))
    model = fit(_oe_record(OE2, 2000, seed=5), cfg).model
    rows = model.info["auto"]["candidates"]
    skipped = [r for r in rows if r["status"] == "skipped"]
    assert skipped and all("time budget" in r["note"] for r in skipped)
    assert model.structure == "arx"  # only the ARX grid ran before the budget was spent


@pytest.mark.parametrize(("scheme", "described"), [
    ("penalised", "free-run NRMSE over every record"), ("holdout", "record 2 of 2"),
])  # fmt: skip
def test_several_records(scheme, described):
    recs = [_oe_record(OE2, 1500, seed=s) for s in (6, 7)]
    model = fit(recs, IdentifyConfig(auto=AutoConfig(scheme=scheme))).model
    assert described in model.info["auto"]["holdout"]
    assert model.info["auto"]["scheme"] == scheme
    assert model.structure == "oe" and model.info["n_records"] == 2


def test_auto_needs_a_record_long_enough():
    with pytest.raises(EstimationError, match="too few to choose"):
        fit(_oe_record(OE2, 60, seed=8), IdentifyConfig())
    with pytest.raises(EstimationError, match="too short to hold out"):
        fit(_oe_record(OE2, 100, seed=8), IdentifyConfig(auto=AutoConfig(scheme="holdout")))


def test_auto_on_two_inputs():
    rng = np.random.default_rng(9)
    u = rng.standard_normal((3000, 2))
    y = lfilter([0, 0.5, 0.3], OE2["f"], u[:, 0]) + lfilter([0, 0, 1.0], [1, -0.7], u[:, 1])
    y = y + 0.01 * rng.standard_normal(3000)
    model = fit(IOData(u, y[:, None], 1.0), IdentifyConfig()).model
    assert _selected(model)["heldout_fit"][0] > 95.0


# -- order search for the PEM structures (item 4) --


def _oe3_hits(seeds) -> int:
    hits = 0
    for seed in seeds:
        cfg = IdentifyConfig(structure="oe", nk=1, grid=GridConfig())
        model, rows = select_order(_oe_record(OE3, 2000, seed, snr_db=20.0), cfg)
        chosen = model.info["order_selection"]["chosen"]
        hits += chosen["nb"] == 3 and chosen["nf"] == 3
        assert model.info["order_selection"]["criterion"] == "bic"
        assert sum(r["selected"] for r in rows) == 1 and len(rows) == 16
    return hits


def test_oe_grid_selects_the_true_orders_three_seeds():
    assert _oe3_hits(range(3)) == 3


@pytest.mark.slow
def test_oe_grid_selects_the_true_orders_in_18_of_20_seeds():
    assert _oe3_hits(range(20)) >= GRID_HITS_OF_20


def test_armax_grid_and_validation_criterion():
    data = _armax_record(4000, seed=10)
    grid = GridConfig(na=(1, 3), nb=(1, 3), nc=(1, 2), criterion="validation")
    model, rows = select_order(data, IdentifyConfig(structure="armax", nk=1, grid=grid))
    assert model.structure == "armax"
    assert all(r["val_fit"] is not None for r in rows if not r["note"])
    best = max(r["val_fit"] for r in rows if r["val_fit"] is not None)
    assert next(r for r in rows if r["selected"])["val_fit"] == best


def test_a_singular_candidate_of_the_grid_is_noted(monkeypatch):
    from sysdiag.identify.pem import estimator

    real = estimator.fit_pem

    def flaky(records, cfg, progress=None, threads=None):
        if cfg.nf == 4:
            raise EstimationError("PEM: singular Jacobian at the estimate (condition inf)")
        return real(records, cfg, progress=progress, threads=threads)

    monkeypatch.setattr(estimator, "fit_pem", flaky)
    model, rows = select_order(
        _oe_record(OE3, 2000, 0, snr_db=20.0),
        IdentifyConfig(structure="oe", nk=1, grid=GridConfig()),
    )
    noted = [r for r in rows if r["note"]]
    assert len(noted) == 4 and all("singular Jacobian" in r["note"] for r in noted)
    assert all(r["bic"] is None for r in noted)
    assert model.info["order_selection"]["n_failed"] == 4


def test_pem_grid_errors():
    data = _oe_record(OE3, 500, 0)
    with pytest.raises(ConfigError, match="has no na"):
        select_order(data, IdentifyConfig(structure="oe", grid=GridConfig(na=(1, 2))))
    with pytest.raises(ConfigError, match="at most"):
        grid = GridConfig(nb=(1, 8), nc=(1, 8), nd=(1, 8), nf=(1, 8))
        select_order(data, IdentifyConfig(structure="bj", grid=grid))
    with pytest.raises(ConfigError, match="not auto"):
        select_order(data, IdentifyConfig(structure="auto", grid=GridConfig()))


# -- timing (reported, not asserted) --


@pytest.mark.slow
@pytest.mark.parametrize("n", [10_000, 100_000])
def test_auto_timing_report(n, capsys):
    data = _oe_record(OE2, n, seed=11)
    t = time.perf_counter()
    model = fit(data, IdentifyConfig()).model
    elapsed = time.perf_counter() - t
    with capsys.disabled():
        print(f"\nauto mode, {n} samples: {elapsed:.2f} s, chosen {model.info['auto']['chosen']}")
    assert model.structure == "oe"


def test_a_subspace_order_above_max_order_still_gives_pem_candidates():
    """The MOESP order caps at ``auto.max_order`` for PEM (it once left no PEM candidate)."""
    cfg = IdentifyConfig(order=9, auto=AutoConfig(max_order=4))
    model = fit(_oe_record(OE2, 3000, seed=13), cfg).model
    pem = [r for r in model.info["auto"]["candidates"] if r["structure"] in ("oe", "armax", "bj")]
    # orders 4, 3, 2 (5 and 6 are above max_order), at the estimated delay and, when the ARX
    # grid's best delay differs, at that one too
    delays = {model.info["auto"]["delay"]["nk"], model.info["auto"]["delay"]["pem_nk"]}
    assert len(pem) == 3 * 3 * len(delays)
    assert {r["orders"]["nf"] for r in pem if r["structure"] == "oe"} == {2, 3, 4}
    assert _selected(model)["structure"] != "moesp" or model.ss.A.shape[0] == 9


# -- a real recording (issue 14, Done-when 1) --

ROBOT_ARM = Path(__file__).resolve().parents[2].parent / "shared/data/daisy_robot_arm/robot_arm.dat"
#: Free-run test RMS of the best of benchmarks/real_data_sweep.py's 476 models on the robot arm
#: (OE nb=6 nf=5 nk=0 on the mean-removed first half, simulated over the second half from rest;
#: benchmarks/README.md, "Real-data sweep").
ROBOT_ARM_SWEEP_BEST = 0.03173
#: ARX(2,2,1), the old default, on the same split.
ROBOT_ARM_ARX221 = 0.2673
#: Issue 14's target: the automatic choice within 5 % of the sweep's best.
SWEEP_RATIO = 1.05


@pytest.mark.slow
@pytest.mark.skipif(not ROBOT_ARM.exists(), reason="shared DaISy robot arm recording absent")
def test_robot_arm_auto_is_within_5_percent_of_the_sweep_best():
    """The robot arm's sine sweep defeated the end-of-record hold-out (ratio 1.39)."""
    from sysdiag.model.simulate import simulate

    a = np.loadtxt(ROBOT_ARM)
    n = a.shape[0] // 2
    train = IOData(a[:n, [0]], a[:n, [1]], 1.0)
    u_test, y_test = a[n : 2 * n, [0]], a[n : 2 * n, [1]]
    # A budget no load can spend: the test is of the scheme, not of the machine's speed.
    model = fit(train, IdentifyConfig(auto=AutoConfig(budget_s=600.0))).model
    rms = float(np.sqrt(np.mean((y_test - simulate(model, u_test)) ** 2)))
    assert rms <= SWEEP_RATIO * ROBOT_ARM_SWEEP_BEST, (model.info["auto"]["chosen"], rms)
    assert rms < ROBOT_ARM_ARX221
