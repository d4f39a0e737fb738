"""Zeros judged with their uncertainty (issue 11, item 2): the sampling and differentiating zeros
of identified nozzle models are on the unit circle, not non-minimum phase; the twin rotor's
zeros outside it stay flagged.

The models are made as the sample runs make them: the estimation experiment of
configs/nozzle.yaml (accelerometer, OE nb=3 nf=2 nk=0), of configs/nozzle-displacement.yaml
(OE 2/2/1) and of a velocity variant (OE 2/2/1: the ZOH image of ``s / (m s^2 + c s + k)`` is
``b (z - 1) / (z^2 + f1 z + f2)``), and of configs/trms.yaml (ARMAX(4,4,1,1)). The true zeros
come from the zero-order-hold discretisation of the simulated plant.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from threadpoolctl import threadpool_limits

from sysdiag.artifacts.dataset import read_dataset
from sysdiag.config.loader import load_config
from sysdiag.identify.registry import fit
from sysdiag.modal.analysis import modal_analysis
from sysdiag.pipeline.acquire import run_acquire
from sysdiag.plants.simulate import discretize
from sysdiag.validation.validate import validate

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
VELOCITY = [
    "acquire.plant.output=velocity",
    "system.outputs=[{name: vel, unit: m/s, quantity: velocity}]",
    "identify.nb=2",
    "identify.nk=1",
]
NOZZLE = {
    "acceleration": ("nozzle.yaml", []),
    "velocity": ("nozzle.yaml", VELOCITY),
    "displacement": ("nozzle-displacement.yaml", []),
}
#: An estimated zero lies within this many of its standard deviations of the true zero.
TRUTH_SIGMAS = 3.0
#: The twin rotor's zeros (eq. 11 of the paper): radii 1.651 (pair) and 1.074.
TRMS_TRUE_RADII = np.sort(np.abs(np.roots([0.0097, -0.0086, 0.006, 0.0284])))
UNIT_FLAG = "on the unit circle (a sampling or differentiating zero)"


@pytest.fixture(autouse=True)
def _one_blas_thread():
    with threadpool_limits(limits=1, user_api="blas"):
        yield


def _identified(tmp_path, config: str, overrides: list[str], experiment="estimation"):
    cfg = load_config(CONFIGS / config, overrides)
    path = tmp_path / f"{experiment}.h5"
    run_acquire(cfg, path, experiment)
    data = read_dataset(path)
    return cfg, data, fit(data, cfg.identify).model


def _true_zero_radii(cfg) -> np.ndarray:
    plant = cfg.acquire.plant.model_dump()
    d = discretize(plant, cfg.system.ts)
    num, _ = signal.ss2tf(*(np.asarray(getattr(d, k)) for k in "ABCD"))
    num = np.trim_zeros(np.where(np.abs(num[0]) > 1e-14 * np.abs(num[0]).max(), num[0], 0), "f")
    return np.sort(np.abs(np.roots(num)))


@pytest.mark.parametrize("quantity", list(NOZZLE))
def test_nozzle_zeros_are_on_the_unit_circle_and_pass_the_minimum_phase_check(tmp_path, quantity):
    from sysdiag.model.zeros import UNIT_CIRCLE, classify_zeros

    config, overrides = NOZZLE[quantity]
    cfg, data, model = _identified(tmp_path, config, overrides)
    truth = _true_zero_radii(cfg)
    zeros = classify_zeros(model, 0, 0)
    assert len(zeros) == truth.size
    for z, r_true in zip(sorted(zeros, key=lambda z: z.radius), truth, strict=True):
        assert z.radius_std is not None and z.radius_std > 0
        assert abs(z.radius - r_true) <= TRUTH_SIGMAS * z.radius_std, (z, r_true)
    # the differentiating zero at z = 1 (acceleration, velocity), the sampling zero (displacement)
    near = min(zeros, key=lambda z: abs(z.radius - 1.0))
    assert near.location == UNIT_CIRCLE
    rep = validate(model, [data.select(0, 5000)], estimation_data=data.select(5000))
    mp = rep.tests["minimum_phase"]
    assert mp.passed, mp.to_dict()
    assert not any("non-minimum phase" in n for n in rep.notes)
    assert any("on the unit circle" in n for n in rep.notes)
    flags = [f for z in modal_analysis(model).channels[f"{data.outputs[0].name}/force"].zeros
             for f in z["flags"]]  # fmt: skip
    assert UNIT_FLAG in flags and not any(f.startswith("non-minimum") for f in flags)


def test_twin_rotor_zeros_outside_the_circle_stay_flagged(tmp_path):
    from sysdiag.model.zeros import OUTSIDE, classify_zeros

    cfg, data, model = _identified(tmp_path, "trms.yaml", [])
    zeros = sorted(classify_zeros(model, 0, 0), key=lambda z: z.radius)
    assert [z.location for z in zeros] == [OUTSIDE] * 3
    for z, r_true in zip(zeros, TRMS_TRUE_RADII, strict=True):
        assert abs(z.radius - r_true) <= TRUTH_SIGMAS * z.radius_std, (z, r_true)
        assert z.radius - 1.0 > z.allowance
    rep = validate(model, [data.select(0, 150)], estimation_data=data.select(150))
    assert not rep.tests["minimum_phase"].passed
    assert any("non-minimum phase" in n for n in rep.notes)
    ch = modal_analysis(model).channels["pitch/main_rotor"]
    assert all(z["flags"] == ["non-minimum phase (|z| > 1)"] for z in ch.zeros)
