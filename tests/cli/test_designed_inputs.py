"""Recorded designed inputs (3211, doublet, PRBS: a few levels with long flat stretches) import
with the default checks; an output saturated at a rail is still refused, and a clipped input is a
warning."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

EXIT_USAGE = 2
N = 6000
TS = 0.01
#: Fraction of the output's samples held at the rail in the saturated case.
SATURATED_FRACTION = 0.05


def _design(kind: str) -> np.ndarray:
    u = np.zeros(N)
    clock = 150
    if kind == "3211":
        for start, width, sign in ((500, 3, 1), (950, 2, -1), (1250, 1, 1), (1400, 1, -1)):
            u[start : start + width * clock] = sign
    elif kind == "doublet":
        u[500 : 500 + clock], u[500 + clock : 500 + 2 * clock] = 1.0, -1.0
    else:
        u = np.where(signal.max_len_seq(10, length=N // 5)[0].repeat(5) > 0, 1.0, -1.0)
    return 2.5 * u


def _write(path, u, y) -> None:
    t = TS * np.arange(len(u))
    rows = ["time_s,u_V,pitch_rad"] + [
        f"{a:.2f},{b:.6f},{c:.8f}" for a, b, c in zip(t, u, y, strict=True)
    ]
    path.write_text("\n".join(rows) + "\n")


def _response(u: np.ndarray, seed: int) -> np.ndarray:
    y = signal.lfilter([0.0, 0.02], [1.0, -1.8, 0.82], u)
    return y + 1e-3 * np.random.default_rng(seed).standard_normal(len(u))


@pytest.mark.parametrize("kind", ["3211", "doublet", "prbs"])
def test_designed_inputs_import_with_default_checks(sysdiag, tmp_path, kind):
    u = _design(kind)
    raw = tmp_path / f"{kind}.csv"
    _write(raw, u, _response(u, 1))
    r = sysdiag("acquire", "--from", raw, "--input", "u_V", "--output", "pitch_rad",
                "-o", tmp_path / "d.h5")  # fmt: skip
    assert r.code == 0, r.err
    assert "clipped" not in r.err


def test_an_output_saturated_at_a_rail_is_still_refused(sysdiag, tmp_path):
    u = 2.5 * np.random.default_rng(3).standard_normal(N)
    y = _response(u, 2)
    rail = np.quantile(y, 1.0 - SATURATED_FRACTION)
    raw = tmp_path / "sat.csv"
    _write(raw, u, np.minimum(y, rail))
    r = sysdiag("acquire", "--from", raw, "--input", "u_V", "--output", "pitch_rad",
                "-o", tmp_path / "d.h5")  # fmt: skip
    assert r.code == EXIT_USAGE and "column 'pitch_rad' looks clipped" in r.err, r.err
    assert not (tmp_path / "d.h5").exists()


def test_a_clipped_input_is_a_warning(sysdiag, tmp_path):
    smooth = signal.lfilter([0.05], [1.0, -0.95], np.random.default_rng(4).standard_normal(N))
    u = np.clip(smooth / smooth.std(), -1.5, 1.5)  # a slow command saturated at +/-1.5
    raw = tmp_path / "uclip.csv"
    _write(raw, u, _response(u, 5))
    r = sysdiag("acquire", "--from", raw, "--input", "u_V", "--output", "pitch_rad",
                "-o", tmp_path / "d.h5")  # fmt: skip
    assert r.code == 0, r.err
    assert "warning: column 'u_V' looks clipped" in r.err
