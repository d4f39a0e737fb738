"""Discrete poles as continuous modes (sysdiag.model.poles) against poles built from known modes."""

from __future__ import annotations

import numpy as np

from sysdiag.model.poles import frequency_damping, pole_modes, slowest_time_constant

REL_TOL = 1e-12
TS = 0.01


def _pole(wn: float, zeta: float) -> complex:
    s = complex(-zeta * wn, wn * np.sqrt(1.0 - zeta**2))
    return complex(np.exp(s * TS))


def test_pole_modes_recover_frequency_damping_and_time_constant():
    wn = np.array([3.0, 25.0, 120.0])
    zeta = np.array([0.01, 0.2, 0.7])
    z = np.array([_pole(w, d) for w, d in zip(wn, zeta, strict=True)])
    m = pole_modes(z, TS)
    np.testing.assert_allclose(m.wn_rad_s, wn, rtol=REL_TOL)
    np.testing.assert_allclose(m.fn_hz, wn / (2 * np.pi), rtol=REL_TOL)
    np.testing.assert_allclose(m.zeta, zeta, rtol=1e-10)
    np.testing.assert_allclose(m.tau_s, 1.0 / (zeta * wn), rtol=1e-10)
    for p, w, d in zip(z, wn, zeta, strict=True):
        _, w1, d1 = frequency_damping(p, TS)
        assert abs(w1 - w) < REL_TOL * w and abs(d1 - d) < 1e-10 * d


def test_a_real_lag_and_an_integrator():
    m = pole_modes(np.array([np.exp(-TS / 0.5), 1.0]), TS)
    assert abs(m.tau_s[0] - 0.5) < REL_TOL * 0.5 and abs(m.zeta[0] - 1.0) < REL_TOL
    assert np.isinf(m.tau_s[1]) and np.isnan(m.zeta[1])


def test_slowest_time_constant_ignores_integrators_origin_and_unstable_poles():
    z = [np.exp(-TS / 0.2), np.exp(-TS / 3.0), 0.0, 1.0, 1.2]
    assert abs(slowest_time_constant(z, TS) - 3.0) < 1e-9
    assert slowest_time_constant([0.0, 1.0], TS) == TS
