"""Several tests at one overall false-alarm rate: the Sidak and Bonferroni splits.

A verdict that alarms when any of ``n`` tests alarms false-alarms with probability
``1 - prod_i (1 - alpha_i)`` for independent tests, and at most ``sum_i alpha_i`` whatever
their dependence. Giving every test

* ``alpha_i = 1 - (1 - alpha)^(1/n)`` (Sidak) makes the overall rate exactly ``alpha`` for
  independent tests; for dependent ones the union bound gives at most ``n alpha_i``, a little
  above ``alpha`` (``alpha + (n - 1) alpha^2 / (2 n)`` to second order);
* ``alpha_i = alpha / n`` (Bonferroni) bounds it by ``alpha`` for any dependence, at a slightly
  smaller per-test rate.
"""

from __future__ import annotations

SPLIT_METHODS = ("sidak", "bonferroni")


def alpha_split(alpha: float, n: int, method: str = "sidak") -> float:
    """Per-test false-alarm rate so that ``n`` tests together false-alarm with rate ``alpha``.

    Parameters
    ----------
    alpha : float
        Overall rate, ``0 < alpha < 1``.
    n : int
        Number of tests (fewer than one counts as one).
    method : {"sidak", "bonferroni"}
        See the module docstring.

    Returns
    -------
    float
        The rate of each test.

    Raises
    ------
    ValueError
        An unknown ``method``.
    """
    n = max(int(n), 1)
    if method == "sidak":
        return 1.0 - (1.0 - alpha) ** (1.0 / n)
    if method == "bonferroni":
        return alpha / n
    raise ValueError(f"unknown split method {method!r}; expected one of {SPLIT_METHODS}")
