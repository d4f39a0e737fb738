"""Figures of merit of an excitation signal: levels, crest factor, band and excitation order.

``summarize`` works on any sampled 1-D signal (generated or recorded); ``sysdiag.signals.generate``
re-exports it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from sysdiag.errors import InputDataError

#: Fraction of the (mean-removed) signal power the reported band must hold.
BAND_POWER_FRACTION = 0.95
#: Eigenvalues of the lagged covariance below this fraction of the largest count as zero.
PE_RTOL = 1e-8


@dataclass(frozen=True)
class SignalSummary:
    """Figures of merit of a sampled signal (see :func:`summarize` for the definitions).

    Attributes
    ----------
    n_samples : int
        Number of samples.
    ts : float
        Sample time (s).
    duration : float
        ``n_samples * ts`` (s).
    mean, minimum, maximum : float
        Mean, smallest and largest sample.
    rms : float
        Root mean square of the signal itself (mean included).
    rms_ac : float
        Root mean square of the signal minus its mean (the population standard deviation).
    peak : float
        Largest absolute deviation from the mean.
    crest_factor : float or None
        ``peak / rms_ac``; None for a constant signal.
    band_hz : tuple of float or None
        ``(f_low, f_high)`` in Hz, the narrowest contiguous band of periodogram bins holding
        ``band_fraction`` of the mean-removed power; None for a constant signal.
    band_fraction : float
        The power fraction used for ``band_hz``.
    pe_order : int
        Numerical order of persistent excitation, at most ``pe_max_order``.
    pe_max_order : int
        Size of the largest covariance matrix tested (``max_pe_order`` capped by the length).
    """

    n_samples: int
    ts: float
    duration: float
    mean: float
    minimum: float
    maximum: float
    rms: float
    rms_ac: float
    peak: float
    crest_factor: float | None
    band_hz: tuple[float, float] | None
    band_fraction: float
    pe_order: int
    pe_max_order: int

    def to_dict(self) -> dict:
        """Plain-dict form (Python ints, floats, None and a 2-list for ``band_hz``)."""
        out = asdict(self)
        out["band_hz"] = None if self.band_hz is None else [float(f) for f in self.band_hz]
        return out


def summarize(
    u: np.ndarray,
    ts: float,
    max_pe_order: int = 100,
    *,
    band_fraction: float = BAND_POWER_FRACTION,
    pe_rtol: float = PE_RTOL,
) -> SignalSummary:
    """Summarise an excitation signal.

    Parameters
    ----------
    u : array_like
        The 1-D sampled signal.
    ts : float
        Sample time (s), > 0.
    max_pe_order : int, default 100
        Largest order of persistent excitation tested; capped to ``(len(u) + 1) // 2`` so the
        lagged data matrix has at least as many rows as columns.
    band_fraction : float, default 0.95
        Power fraction defining ``band_hz``.
    pe_rtol : float, default 1e-8
        Relative eigenvalue tolerance for the excitation order.

    Returns
    -------
    SignalSummary
        The figures of merit.

    Raises
    ------
    InputDataError
        If ``u`` is not a non-empty finite 1-D array or ``ts`` is not positive.

    Notes
    -----
    *Band*: the periodogram ``|rfft(u - mean)|**2`` (one-sided, interior bins doubled) is
    searched for the narrowest run of contiguous bins whose power is at least
    ``band_fraction`` of the total; ``band_hz`` gives the frequencies of its first and last
    bins (a pure tone on the DFT grid gives ``(f, f)``).

    *Persistent excitation*: with ``m = min(max_pe_order, (N + 1) // 2)`` and the lagged
    regressor ``phi(t) = [u(t), u(t-1), ..., u(t-m+1)]`` for ``t = m-1 .. N-1``, the sample
    covariance ``R = sum phi(t) phi(t)^T`` (an m x m, nearly Toeplitz matrix; no zero padding,
    mean not removed) is formed exactly and ``pe_order`` is the number of its eigenvalues
    above ``pe_rtol`` times the largest. Truths that hold for this definition: a constant
    gives 1, a sinusoid 2 (3 with a nonzero mean), a maximum-length sequence of period P
    covering at least ``P + m - 1`` samples gives ``min(P, m)`` exactly, white noise gives
    ``m``. A step *inside* the record is not rank 1 over a finite record (its transition
    makes the lagged columns independent), so it scores ``m``; raise ``pe_rtol`` to about
    ``m / N`` to ask for asymptotic (statistically significant) rank instead. A signal
    band-limited to B Hz far below Nyquist scores about ``2 B m ts`` plus a few, whatever its
    number of tones: the other eigenvalues of its covariance are numerically zero.
    """
    u = np.asarray(u, dtype=float)
    if u.ndim != 1 or u.size == 0:
        raise InputDataError(f"signal to summarize must be a non-empty 1-D array, got {u.shape}")
    if not np.all(np.isfinite(u)):
        raise InputDataError("signal to summarize contains NaN or infinite samples")
    if not (np.isfinite(ts) and ts > 0):
        raise InputDataError(f"sample time ts must be > 0, got {ts}")
    if max_pe_order < 1:
        raise InputDataError(f"max_pe_order must be >= 1, got {max_pe_order}")
    n = u.size
    mean = float(np.mean(u))
    x = u - mean
    rms_ac = float(np.sqrt(np.mean(x * x)))
    peak = float(np.max(np.abs(x)))
    constant = rms_ac == 0.0 or peak == 0.0
    m = max(1, min(int(max_pe_order), (n + 1) // 2))
    return SignalSummary(
        n_samples=int(n),
        ts=float(ts),
        duration=float(n * ts),
        mean=mean,
        minimum=float(np.min(u)),
        maximum=float(np.max(u)),
        rms=float(np.sqrt(np.mean(u * u))),
        rms_ac=rms_ac,
        peak=peak,
        crest_factor=None if constant else peak / rms_ac,
        band_hz=None if constant else excitation_band(x, ts, band_fraction),
        band_fraction=float(band_fraction),
        pe_order=pe_order(u, m, pe_rtol),
        pe_max_order=m,
    )


def excitation_band(x: np.ndarray, ts: float, fraction: float = BAND_POWER_FRACTION):
    """Narrowest contiguous periodogram band holding ``fraction`` of the power of ``x``.

    Parameters
    ----------
    x : ndarray
        1-D signal, used as given (remove the mean first to ignore DC).
    ts : float
        Sample time (s).
    fraction : float, default 0.95
        Required power fraction, in (0, 1].

    Returns
    -------
    tuple of float or None
        ``(f_low, f_high)`` in Hz (first and last bin of the band), None if ``x`` is all zero.
    """
    n = x.size
    p = np.abs(np.fft.rfft(x)) ** 2
    p[1:] *= 2.0
    if n % 2 == 0:
        p[-1] /= 2.0
    total = float(p.sum())
    if total <= 0.0:
        return None
    c = np.concatenate(([0.0], np.cumsum(p)))
    target = fraction * c[-1]
    # for each first bin lo, the first cumulative index reaching the target gives the last bin
    ends = np.searchsorted(c, c[:-1] + target * (1.0 - 1e-12), side="left")
    valid = ends <= p.size
    lo = np.flatnonzero(valid)
    widths = ends[lo] - 1 - lo
    best = int(lo[np.argmin(widths)])
    hi = int(ends[best]) - 1
    f = np.fft.rfftfreq(n, ts)
    return float(f[best]), float(f[hi])


def pe_order(u: np.ndarray, m: int, rtol: float = PE_RTOL) -> int:
    """Numerical rank of the m x m lagged sample covariance of ``u`` (see :func:`summarize`).

    Parameters
    ----------
    u : ndarray
        1-D signal with at least ``2 * m - 1`` samples.
    m : int
        Matrix size (largest order tested).
    rtol : float, default 1e-8
        Eigenvalues at or below ``rtol`` times the largest count as zero.

    Returns
    -------
    int
        The order of persistent excitation, between 0 (all-zero signal) and ``m``.
    """
    u = np.asarray(u, dtype=float)
    n = u.size
    if m < 1 or n < 2 * m - 1:
        raise InputDataError(f"pe_order needs at least 2*m-1 = {2 * m - 1} samples, got {n}")
    t0 = m - 1
    rows = n - t0
    g = np.empty((m, m))
    # first row: G[0, j] = sum_{t=t0}^{n-1} u(t) u(t-j)
    g[0] = [np.dot(u[t0:], u[t0 - j : n - j]) for j in range(m)]
    # G[i, j] = G[i-1, j-1] + u(t0-i) u(t0-j) - u(n-i) u(n-j), for j >= i >= 1
    for i in range(1, m):
        first = u[t0 - i :: -1]
        last = u[n - i : n - m : -1]
        g[i, i:] = g[i - 1, i - 1 : m - 1] + u[t0 - i] * first - u[n - i] * last
    g = np.triu(g) + np.triu(g, 1).T
    g /= rows
    eig = np.linalg.eigvalsh(g)
    lam_max = float(eig[-1])
    if lam_max <= 0.0:
        return 0
    return int(np.count_nonzero(eig > rtol * lam_max))
