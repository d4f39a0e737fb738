"""The sample time of a recording from its time stamps: a least-squares line through all of them.

Time stamps written with a fixed number of significant digits (a spreadsheet export keeps ten)
are rounded, so their steps scatter by up to one unit of the last digit: at ``t = 5000 s`` and
ten digits that is 1 us, 6e-4 of a 1.6384 ms step. The median of the steps is one of the
rounded steps and carries that error whole; two records of the same rig then disagree by far
more than :data:`sysdiag.data.TS_RTOL`. The slope of the least-squares line ``t_k = t_0 + ts k``
through all ``N`` stamps averages the rounding out: its error is about the rounding error over
``N^1.5 / sqrt(12)`` (periodic rounding patterns, as those of an exact decimal step, do better
still), far below one part per million for any record of practical length.

:class:`TimeFit` accumulates the fit chunk by chunk (imports stream), merging the chunks'
means and co-moments (Chan, Golub and LeVeque's pairwise update), on stamps taken relative to
the first one so that large absolute times keep their precision.
"""

from __future__ import annotations

import lazy_loader

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

#: Relative deviation of a time step from the median step within which the stamps are uniform
#: (the default of ``acquire.checks.time_tolerance``).
STEP_TOLERANCE = 1e-3


class TimeFit:
    """Streamed least-squares fit of time stamps against their sample index."""

    def __init__(self) -> None:
        self.n = 0
        self.origin: float | None = None
        self._mk = self._mt = 0.0  # means of index and (relative) time
        self._ckk = self._ckt = 0.0  # co-moments about the means

    def feed(self, t: np.ndarray) -> None:
        """Add the next consecutive block of time stamps (seconds)."""
        t = np.asarray(t, dtype=float).reshape(-1)
        nb = t.size
        if nb == 0:
            return
        if self.origin is None:
            self.origin = float(t[0])
        k = np.arange(self.n, self.n + nb, dtype=float)
        tr = t - self.origin
        mkb, mtb = float(k.mean()), float(tr.mean())
        ckkb = float(np.sum((k - mkb) ** 2))
        cktb = float(np.sum((k - mkb) * (tr - mtb)))
        na, n = self.n, self.n + nb
        dk, dt = mkb - self._mk, mtb - self._mt
        self._mk += dk * nb / n
        self._mt += dt * nb / n
        self._ckk += ckkb + dk * dk * na * nb / n
        self._ckt += cktb + dk * dt * na * nb / n
        self.n = n

    @property
    def ts(self) -> float | None:
        """The fitted sample time (slope in s per sample); None with fewer than two stamps."""
        if self.n < 2 or self._ckk <= 0.0:
            return None
        return self._ckt / self._ckk

    @property
    def t0(self) -> float | None:
        """The fitted time of sample 0 (intercept); None with fewer than two stamps."""
        ts = self.ts
        if ts is None or self.origin is None:
            return None
        return self.origin + self._mt - ts * self._mk


def fit_sample_time(t, tolerance: float = STEP_TOLERANCE) -> float:
    """Sample time of a record from all its time stamps.

    Parameters
    ----------
    t : array_like, shape (n,)
        Increasing time stamps in s, ``n >= 2``.
    tolerance : float, optional
        Relative deviation of a step from the median step up to which the stamps count as
        uniform (``acquire.checks.time_tolerance``).

    Returns
    -------
    float
        The least-squares slope of ``t`` against the sample index when every step is within
        ``tolerance`` of the median step; otherwise (gaps, dropped samples, jitter beyond the
        tolerance, where the index no longer counts the time) the median step.
    """
    t = np.asarray(t, dtype=float).reshape(-1)
    steps = np.diff(t)
    med = float(np.median(steps))
    if med <= 0 or np.any(np.abs(steps - med) > tolerance * med):
        return med
    fit = TimeFit()
    fit.feed(t)
    return float(fit.ts)
