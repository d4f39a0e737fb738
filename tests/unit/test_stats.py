"""The shared statistics: the Ljung-Box test and the false-alarm split."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from sysdiag.stats.multiple import alpha_split
from sysdiag.stats.whiteness import autocorrelation, ljung_box, null_variance

ALPHA = 0.01


def _textbook_q(x: np.ndarray, lags: int) -> float:
    """``N (N + 2) sum_k r_k^2 / (N - k)`` written out."""
    n = x.size
    d = x - x.mean()
    r = [float(d[k:] @ d[:-k]) / float(d @ d) for k in range(1, lags + 1)]
    return n * (n + 2) * sum(rk**2 / (n - k) for k, rk in enumerate(r, 1))


def test_one_record_is_the_textbook_statistic_and_dof_drop_the_fitted_parameters():
    x = np.random.default_rng(0).standard_normal(500)
    acf = autocorrelation(x, 20)
    plain = ljung_box(acf, x.size, alpha=ALPHA)
    assert plain.statistic == pytest.approx(_textbook_q(x, 20), rel=1e-12)
    assert plain.dof == 20
    assert plain.p_value == pytest.approx(stats.chi2.sf(plain.statistic, 20))
    assert plain.threshold == pytest.approx(stats.chi2.isf(ALPHA, 20))
    fitted = ljung_box(acf, x.size, n_params=3)
    assert fitted.statistic == plain.statistic and fitted.dof == 17
    assert fitted.threshold is None and fitted.p_value < plain.p_value
    assert ljung_box(acf, x.size, n_params=40).dof == 1


def test_rows_are_tested_apart_and_pooled_records_weigh_by_length():
    rng = np.random.default_rng(1)
    a, b = rng.standard_normal(300), rng.standard_normal(300)
    both = ljung_box(np.array([autocorrelation(a, 10), autocorrelation(b, 10)]), 300)
    assert both.statistic.shape == (2,)
    assert both.statistic[1] == pytest.approx(ljung_box(autocorrelation(b, 10), 300).statistic)
    var = null_variance([100, 300], 5)
    k = np.arange(1, 6)
    expected = (0.25**2 * (100 - k) / (100 * 102)) + (0.75**2 * (300 - k) / (300 * 302))
    np.testing.assert_allclose(var, expected)


def test_white_noise_rejects_at_about_the_nominal_rate():
    rng = np.random.default_rng(2)
    runs = 400
    rejected = sum(
        ljung_box(autocorrelation(rng.standard_normal(400), 20), 400).p_value < 0.05
        for _ in range(runs)
    )
    assert rejected / runs == pytest.approx(0.05, abs=3 * np.sqrt(0.05 * 0.95 / runs))


def test_constant_signal_and_short_records_give_zero_correlation():
    assert not np.any(autocorrelation(np.ones(50), 5))
    assert autocorrelation(np.arange(3.0), 5)[2:].tolist() == [0.0, 0.0, 0.0]


def test_sidak_and_bonferroni_splits():
    for n in (1, 3, 7):
        a = alpha_split(ALPHA, n)
        assert 1 - (1 - a) ** n == pytest.approx(ALPHA)
        assert alpha_split(ALPHA, n, "bonferroni") == pytest.approx(ALPHA / n)
        assert alpha_split(ALPHA, n, "bonferroni") <= a
    assert alpha_split(ALPHA, 0) == pytest.approx(ALPHA)
    with pytest.raises(ValueError, match="split method"):
        alpha_split(ALPHA, 2, "holm")
