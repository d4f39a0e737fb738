"""The Gauss-Newton factor of PEM from the Gram matrix of ``[J, e]`` against the chunked QR."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from sysdiag.data import IOData
from sysdiag.identify.config import IdentifyConfig
from sysdiag.identify.pem import predictor
from sysdiag.identify.pem.estimator import fit_pem
from sysdiag.identify.pem.predictor import combine, gradient_signals, triangularize
from sysdiag.model.predictor import one_step_errors
from sysdiag.model.types import PolyBlock, PolyOrders

#: Normal equations against Householder QR on well-conditioned Jacobians.
GRAM_RTOL = 1e-10
#: Whole fits (the iterations stop on a tolerance, so the last step differs in rounding).
FIT_RTOL = 1e-8

CASES = [
    PolyOrders(0, (2,), 1, 1, (2,), (1,)),  # BJ
    PolyOrders(2, (2,), 2, 0, (0,), (1,)),  # ARMAX (start-up correction through 1/C)
    PolyOrders(0, (2,), 0, 0, (2,), (0,)),  # OE, direct feed-through
    PolyOrders(2, (2, 3), 2, 2, (2, 1), (1, 3)),  # general, two inputs
]


def normal_equations(parts, e, method):
    r, qte = combine(triangularize(parts, e, method=method), parts.columns)
    return r.T @ r, r.T @ qte


@pytest.mark.parametrize("orders", CASES)
def test_gram_factor_equals_chunked_qr(orders):
    rng = np.random.default_rng(1)
    n = 20_000
    u, y = rng.standard_normal((orders.n_inputs, n)), rng.standard_normal(n)
    p = PolyBlock.from_parameters(0.3 * rng.standard_normal(orders.n_params), orders)
    e, ws, v = one_step_errors(p, u, y)
    parts = gradient_signals(p, u, y, e, ws, v)
    assert len(triangularize(parts, e)) == 1  # the Gram path was taken
    jtj, jte = normal_equations(parts, e, "auto")
    ref_jtj, ref_jte = normal_equations(parts, e, "qr")
    assert np.max(np.abs(jtj - ref_jtj)) < GRAM_RTOL * np.max(np.abs(ref_jtj))
    assert np.max(np.abs(jte - ref_jte)) < GRAM_RTOL * np.max(np.abs(ref_jtj))


def test_ill_conditioned_jacobian_takes_the_qr():
    orders = PolyOrders(0, (6,), 0, 0, (2,), (1,))  # OE with 6 B taps on a narrow-band input
    rng = np.random.default_rng(2)
    n = 20_000
    u = signal.lfilter([1.0], np.poly([0.999, 0.999]), rng.standard_normal(n))[None, :]
    y = rng.standard_normal(n)
    p = PolyBlock.from_parameters(0.1 * np.ones(orders.n_params), orders)
    e, ws, v = one_step_errors(p, u, y)
    parts = gradient_signals(p, u, y, e, ws, v)
    assert predictor.gram_triangle(parts, e) is None
    assert len(triangularize(parts, e)) > 1  # chunked QR


@pytest.mark.parametrize("structure", ["oe", "armax"])
def test_fit_equals_the_qr_fit(structure, monkeypatch):
    rng = np.random.default_rng(3)
    n = 20_000
    u = rng.standard_normal(n)
    if structure == "oe":
        y = signal.lfilter([0.0, 1.0, 0.5], [1.0, -1.5, 0.7], u) + 0.2 * rng.standard_normal(n)
        cfg = IdentifyConfig(structure="oe", nb=2, nf=2, nk=1)
    else:
        x = signal.lfilter([0.0, 1.0, 0.5], [1.0], u)
        noise = signal.lfilter([1.0, -0.2, 0.3], [1.0], 0.2 * rng.standard_normal(n))
        y = signal.lfilter([1.0], [1.0, -1.5, 0.7], x + noise)
        cfg = IdentifyConfig(structure="armax", na=2, nb=2, nc=2, nk=1)
    data = IOData(u[:, None], y[:, None], 1.0)
    fast = fit_pem(data, cfg)
    original = predictor.triangularize

    def qr_only(parts, e, chunk=predictor.QR_CHUNK, method="auto", jit=None):
        return original(parts, e, chunk, method="qr")

    monkeypatch.setattr("sysdiag.identify.pem.estimator.triangularize", qr_only, raising=False)
    monkeypatch.setattr(predictor, "triangularize", qr_only)
    ref = fit_pem(data, cfg)
    a, b = fast.parameter_vector(), ref.parameter_vector()
    assert np.max(np.abs(a - b)) < FIT_RTOL * np.max(np.abs(b))
    np.testing.assert_allclose(fast.standard_errors(), ref.standard_errors(), rtol=FIT_RTOL)
