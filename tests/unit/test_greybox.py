"""Grey-box models (issue 20): the expression language and PEM of named parameters."""

from __future__ import annotations

from pathlib import Path

import pytest

from sysdiag.errors import InputDataError
from sysdiag.model.expr import Expression

ROOT = Path(__file__).resolve().parents[2]
#: Issue 20: the gimbal's five parameters within 1 % of the truth.
PARAM_RTOL = 0.01
TRUTH = {"J": 0.02, "k": 4.0, "c": 0.1, "Km": 1.5, "tau": 0.02}


def test_expressions_compute_arithmetic_and_functions():
    e = Expression("-k/J^2 + sqrt(c) * exp(0) - 2**3 + pi*0 + max(k, J)", ["k", "J", "c"])
    assert e.evaluate({"k": 4.0, "J": 2.0, "c": 9.0}) == pytest.approx(-1 + 3 - 8 + 4)
    assert e.names == {"k", "J", "c"}


@pytest.mark.parametrize(
    "text",
    [
        "__import__('os')",
        "k.real",
        "k[0]",
        "k if J else c",
        "lambda: 1",
        "'a'",
        "k < J",
        "open(k)",
        "sin(x=k)",
        "(k, J)",
    ],
)
def test_expressions_outside_the_language_are_refused(text):
    with pytest.raises(InputDataError, match="identify.model.A"):
        Expression(text, ["k", "J", "c"], "identify.model.A[0][0]")


def test_a_typo_names_the_entry_and_suggests_the_parameter():
    with pytest.raises(InputDataError, match=r"A\[1\]\[0\]: unknown name 'stifness'.*'stiffness'"):
        Expression("-stifness/J", ["stiffness", "J"], "identify.model.A[1][0]")


def test_gimbal_example_recovers_five_parameters_with_covering_intervals(tmp_path):
    from sysdiag.artifacts.dataset import read_dataset
    from sysdiag.config.loader import load_config
    from sysdiag.identify.registry import fit
    from sysdiag.pipeline.acquire import run_acquire

    path = ROOT / "configs" / "nozzle-gimbal-greybox.yaml"
    cfg = load_config(path, [])
    run_acquire(cfg, tmp_path / "g.h5", config_path=path)
    model = fit(read_dataset(tmp_path / "g.h5"), cfg.identify).model
    table = {p["name"]: p for p in model.info["parameters"]}
    for name, true in TRUTH.items():
        p = table[name]
        assert abs(p["value"] / true - 1) < PARAM_RTOL, (name, p)
        assert p["low95"] <= true <= p["high95"], (name, p)
    assert model.ss is not None and model.continuous.kind == "greybox"
