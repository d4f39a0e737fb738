"""FRF forms: receptance, mobility and accelerance of an SDOF mode by (j w)^k."""

from __future__ import annotations

import numpy as np
import pytest

from sysdiag.errors import ConfigError, InputDataError
from sysdiag.frequency.forms import convert_form, convert_response, form_of
from sysdiag.frequency.response import FrequencyResponse

REL_TOL = 1e-12
M, K, C = 2.0, 6000.0, 5.0


def _sdof(f, power):
    s = 2j * np.pi * f
    return s**power / (M * s**2 + C * s + K)


def test_conversions_match_the_analytic_forms():
    f = np.linspace(0.0, 50.0, 201)
    rec = FrequencyResponse(f, _sdof(f, 0)[:, None, None], "model", ["force_N"], ["disp_m"])
    assert form_of(rec) == "receptance"
    acc = convert_form(rec, "accelerance")
    np.testing.assert_allclose(acc.response[:, 0, 0], _sdof(f, 2), rtol=REL_TOL)
    mob = convert_form(acc, "mobility")
    np.testing.assert_allclose(mob.response[1:, 0, 0], _sdof(f[1:], 1), rtol=REL_TOL)
    assert np.isnan(mob.response[0, 0, 0])  # integration is undefined at 0 Hz
    assert mob.info["form"] == "mobility" and form_of(mob) == "mobility"
    back = convert_response(f[1:], mob.response[1:], "mobility", "receptance")
    np.testing.assert_allclose(back[:, 0, 0], _sdof(f[1:], 0), rtol=REL_TOL)


def test_band_shifts_with_the_response():
    f = np.linspace(1.0, 50.0, 50)
    h = _sdof(f, 0)[:, None, None]
    low = 20 * np.log10(np.abs(h)) - 1.0
    fr = FrequencyResponse(
        f, h, "h1", ["force_N"], ["disp_m"], mag_db_low=low, mag_db_high=low + 2,
        phase_deg_low=np.zeros_like(low), phase_deg_high=np.zeros_like(low),
    )  # fmt: skip
    acc = convert_form(fr, "accelerance")
    np.testing.assert_allclose(acc.magnitude_db() - acc.mag_db_low, 1.0, atol=1e-9)
    np.testing.assert_allclose(acc.phase_deg_low, 180.0)


def test_unknown_form_and_unknown_source():
    f = np.linspace(1.0, 5.0, 5)
    fr = FrequencyResponse(f, np.ones((5, 1, 1)), "h1", ["u"], ["y"])
    with pytest.raises(InputDataError, match="not known"):
        convert_form(fr, "mobility")
    with pytest.raises(ConfigError):
        convert_form(fr, "inertance", source="receptance")
