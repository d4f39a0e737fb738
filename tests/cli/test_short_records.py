"""A recording shorter than the documented minimum imports with one warning saying what each
command needs; one at the minimum imports without a word."""

from __future__ import annotations

import numpy as np
import pytest

from sysdiag.acquire.checks import SHORT_RECORD_SAMPLES


def _csv(path, n: int) -> None:
    rng = np.random.default_rng(n)
    rows = ["time_s,force_N,accel_m_s2"]
    rows += [
        f"{0.01 * k:.2f},{rng.standard_normal():.6f},{rng.standard_normal():.6f}" for k in range(n)
    ]
    path.write_text("\n".join(rows) + "\n")


@pytest.mark.parametrize("n", [2, SHORT_RECORD_SAMPLES - 1, SHORT_RECORD_SAMPLES])
def test_short_record_warning(sysdiag, tmp_path, n):
    raw = tmp_path / "rec.csv"
    _csv(raw, n)
    r = sysdiag("acquire", "--from", raw, "--input", "force_N", "--output", "accel_m_s2",
                "-o", tmp_path / "d.h5")  # fmt: skip
    assert r.code == 0, r.err
    warnings = [line for line in r.err_lines if line.startswith("warning:")]
    if n < SHORT_RECORD_SAMPLES:
        assert len(warnings) == 1 and f"only {n} samples: identify needs" in warnings[0]
    else:
        assert warnings == []
