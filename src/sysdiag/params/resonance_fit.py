"""A local fit of a measured FRF's resonance through a model of the estimator that measured it.

The nozzle paper reads the peak, the phase crossing and the half-power points off the FRF. On a
sampled estimate these readings carry three biases that no amount of averaging removes:

* the grid: the peak falls between two lines and the crossing is interpolated linearly
  (-0.12 % in fn, +1.5 % in c on the nozzle's periodic FRF with 0.25 Hz lines);
* the zero-order hold of a held input: the sampled plant lags the continuous one by half a
  sample, which moves the crossing by ``zeta fn omega ts / 2`` (-0.125 % in fn at 2 ms);
* leakage of Welch-averaged (and smoothed or lag-windowed) estimates: the expected H1 of a
  white input is the plant's response smoothed by the window's spectral kernel, which with the
  nozzle's 0.225 Hz Hann lines against its 0.40 Hz half-power bandwidth lowers the peak and
  raises zeta and c by about 25 %.

So the resonance is read on the curve ``g s^p / (s^2 + 2 zeta wn s + wn^2)`` (``p`` = 0, 1, 2
for displacement, velocity, acceleration) fitted to the lines around the peak through the
forward model of the estimate (:class:`EstimateModel`)::

    E[H](f) = sum_tau h[tau] rho(tau) exp(-j 2 pi f tau ts)

``h`` is the impulse response of the sampled curve (its ZOH image when the input was held, else
the band-limited continuous response) and ``rho`` the estimator's lag window
(:func:`estimator_lag_window`): the normalised autocorrelation of the data window for Welch
estimates (``E[S_yu] / E[S_uu]`` for a white input), the Hann lag window for spa, ``1 - |tau| /
N`` (times the transform of the smoothing weights) for an ETFE, and none for periodic and model
responses, which are exact at their lines. The fitted curve is the plant's own (hold and leakage
removed), so its peak, crossing and half-power points are read in closed form
(:func:`sdof_peak`).

The fit is generalised least squares with the covariance of the lines' random errors
(:func:`line_errors`). For Welch estimates it is derived, not assumed independent: with
``Y_k, U_k`` a segment's windowed DFT lines, ``V_k = Y_k - E[H_k] U_k`` and a Gaussian white
input, Isserlis' theorem gives the covariance ``E[V_k conj(V_l)] conj(E[U_k conj(U_l)])`` and
pseudo-covariance ``E[V_k conj(U_l)] E[V_l conj(U_k)]`` of one segment's ``V_k conj(U_k)``,
summed over pairs of overlapping segments and divided by ``K E|U|^4``. ``V`` holds the white
output noise (its level fitted in log to the frf's band over the fit's lines) and the leakage of
the resonance itself, whose errors are anticorrelated on adjacent lines (about -0.3 on the
nozzle): an independent-lines model doubles the interval of fn. This first-order theory
predicts the spread of the fitted fn exactly with 19 segments but not with the few a short
record leaves once its segments resolve the peak, so a Welch fit takes its parameter
covariance, its bias and the reference distribution of its chi-square from replicates of the
estimator run on the fitted curve (:mod:`sysdiag.params.welch_errors`). A periodic estimate's
lines are independent, each with the variance of its ``P`` periods, scaled by ``nu / (nu - 2)``
(``nu = 2 (P - 1)``: the mean of an inverse chi-square, as the weights are estimated). A fit
whose chi-square exceeds the 99 % point of its reference (chi-square of ``2 n - 3`` degrees of
freedom, or the replicates') widens its covariance by the chi-square over the reference's
median: the misfit is taken as error the model does not know.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import linalg, optimize, stats
from scipy import signal as sps

from sysdiag.params.welch_errors import first_order_errors, simulate_h1_errors

#: Power of ``s`` in the numerator of the SDOF curve, per measured quantity.
QUANTITY_POWER = {"displacement": 0, "velocity": 1, "acceleration": 2}
#: The fit uses the lines within this many (raw) half-power bandwidths of the peak ...
FIT_SPAN_BANDWIDTHS = 3.0
#: ... and at least this many lines on each side of the peak line.
FIT_MIN_SIDE_LINES = 3
#: Relative step tolerance of the fit (a thousandth of the nozzle's spread of fn).
FIT_XTOL = 1e-9
#: Bounds of the fitted damping ratio.
ZETA_BOUNDS = (1e-6, 0.9)
#: The band-limited impulse response is computed on a grid of at least this many decay times
#: ``1 / (zeta wn)`` (aliasing below exp(-20)).
DECAY_TIMES = 20.0
MAX_GRID = 1 << 21
#: A fit's covariance is widened when its chi-square exceeds this quantile of its reference.
CHI2_QUANTILE = 0.99
#: The weight-noise factor of a periodic estimate of fewer than 3 periods.
MAX_WEIGHT_NOISE = 3.0
#: Relative ridge added to the line covariance before its Cholesky factor.
COV_RIDGE = 1e-10


@dataclass(frozen=True)
class LagWindow:
    """An estimator's lag window (``taus``, ``rho``; None: exact at its lines), the error model
    of its lines (``"welch"``, ``"periodic"``, ``"independent"``), a label and, for Welch, the
    data window, the segment step and count (periodic: the periods), and the correlation of
    output-noise errors ``l`` lines apart (``line_corr[l]``)."""

    taus: np.ndarray | None
    rho: np.ndarray | None
    errors: str
    label: str
    data_window: np.ndarray | None = None
    line_corr: np.ndarray = field(default_factory=lambda: np.ones(1))
    step: int = 0
    segments: int = 0
    records: int = 1


EXACT_LINES = LagWindow(None, None, "independent", "exact at its lines")


def estimator_lag_window(fr) -> LagWindow:
    """The lag window and error model of the estimate that produced ``fr``.

    Parameters
    ----------
    fr : FrequencyResponse
        Its ``method`` and ``info`` (``window``, ``nperseg``; ``lag``; ``resolution_hz`` and
        ``smoothing_bins``) select the window.

    Returns
    -------
    LagWindow
    """
    info, ts = fr.info or {}, float(fr.ts or 0.0)
    if fr.method in ("h1", "h2", "hv") and info.get("nperseg") and info.get("window") != "array":
        n = int(info["nperseg"])
        w = sps.get_window(info.get("window", "hann"), n)
        rho = np.correlate(w, w, mode="full") / np.sum(w**2)
        corr = np.abs(np.fft.fft(w**2 / np.sum(w**2))) ** 2  # |rho_w(l)|^2, lines l apart
        corr = corr[: max(1, int(np.argmax(corr[: n // 2] < 1e-6)))]
        step = n - int(info.get("noverlap", n // 2))
        segments, records = int(info.get("n_segments", 1)), int(info.get("n_records", 1))
        label = f"Welch, {segments} segments of {n} samples"
        taus = np.arange(-n + 1, n)
        return LagWindow(taus, rho, "welch", label, w, corr, step, segments, records)
    if fr.method == "spa" and info.get("lag"):
        m = int(info["lag"])
        taus = np.arange(-m, m + 1)
        rho = 0.5 * (1 + np.cos(np.pi * taus / m))
        if info.get("n_samples"):  # the biased covariances' 1 - |tau| / N
            rho = rho * (1.0 - np.abs(taus) / float(info["n_samples"]))
        return LagWindow(taus, rho, "independent", f"spa, lag window {m}")
    if fr.method == "etfe" and (info.get("n_samples") or info.get("resolution_hz")) and ts > 0:
        n = int(info.get("n_samples") or round(1.0 / (ts * info["resolution_hz"])))
        taus = np.arange(-n + 1, n)
        rho = 1.0 - np.abs(taus) / n
        width = int(info.get("smoothing_bins", 1))
        if width > 1:
            v = sps.windows.hann(width + 2)[1:-1]
            k = np.arange(width) - (width - 1) / 2
            rho = rho * np.real(np.exp(2j * np.pi * np.outer(taus, k) / n) @ v) / np.sum(v)
        return LagWindow(taus, rho, "independent", f"ETFE of {n} samples")
    if fr.method == "periodic":
        periods = int(fr.n_averages or 0)
        label = f"periodic, {periods} periods: exact at its lines"
        return LagWindow(None, None, "periodic", label, segments=periods)
    return LagWindow(None, None, "independent", f"{fr.method}: exact at its lines")


def _zoh(wn: float, zeta: float, p: int, ts: float):
    """``(Ad, Bd, C, D)`` of the ZOH image of ``s^p / (s^2 + 2 zeta wn s + wn^2)``."""
    a = np.array([[0.0, 1.0], [-(wn**2), -2 * zeta * wn]])
    aug = np.zeros((3, 3))
    aug[:2, :2], aug[1, 2] = a, 1.0
    e = linalg.expm(aug * ts)
    c = [np.array([1.0, 0.0]), np.array([0.0, 1.0]), a[1]][p]
    return e[:2, :2], e[:2, 2], c, float(p == 2)


def sdof_curve(theta, f, p: int, ts: float, hold: bool) -> np.ndarray:
    """``g s^p / (s^2 + 2 zeta wn s + wn^2)`` at ``f`` Hz, or its ZOH image (``hold``).

    ``theta = (g, fn_hz, zeta)``; the ZOH image is evaluated at ``z = exp(j 2 pi f ts)``.
    """
    g, fn, zeta = theta
    wn = 2 * np.pi * fn
    f = np.asarray(f, dtype=float)
    if not hold:
        s = 2j * np.pi * f
        return g * s**p / (s**2 + 2 * zeta * wn * s + wn**2)
    ad, bd, c, d = _zoh(wn, zeta, p, ts)
    z = np.exp(2j * np.pi * f * ts)
    det = (z - ad[0, 0]) * (z - ad[1, 1]) - ad[0, 1] * ad[1, 0]
    x0 = ((z - ad[1, 1]) * bd[0] + ad[0, 1] * bd[1]) / det
    x1 = (ad[1, 0] * bd[0] + (z - ad[0, 0]) * bd[1]) / det
    return g * (c[0] * x0 + c[1] * x1 + d)


class EstimateModel:
    """The expected estimate of an SDOF curve at given lines (the module docstring)."""

    def __init__(self, f, quantity: str, ts: float, hold: bool, window: LagWindow):
        self.f = np.asarray(f, dtype=float)
        self.p = QUANTITY_POWER[quantity]
        self.ts, self.hold, self.window = float(ts), bool(hold), window
        if window.taus is not None:
            self._dtft = np.exp(-2j * np.pi * np.outer(self.f, window.taus) * self.ts)
            self._dtft *= window.rho

    def __call__(self, theta) -> np.ndarray:
        """``E[H]`` at the lines for ``theta = (g, fn_hz, zeta)``."""
        if self.window.taus is None:
            return sdof_curve(theta, self.f, self.p, self.ts, self.hold)
        h, n = self.impulse(theta, self.window.taus[-1])
        return self._dtft @ h[self.window.taus % n]

    def impulse(self, theta, max_lag: int, squared: bool = False) -> tuple[np.ndarray, int]:
        """The sampled curve's (band-limited) impulse response, or its autocorrelation
        (``squared``), circular on ``n`` points (lag ``d`` at index ``d % n``)."""
        _, fn, zeta = theta
        reach = DECAY_TIMES / (2 * np.pi * fn * zeta * self.ts)
        n = min(1 << int(math.ceil(math.log2(max(2 * max_lag + 2, reach)))), MAX_GRID)
        g = sdof_curve(theta, np.arange(n // 2 + 1) / (n * self.ts), self.p, self.ts, self.hold)
        return np.fft.irfft(np.abs(g) ** 2 if squared else g, n), n


def line_errors(model: EstimateModel, theta, std) -> tuple[np.ndarray, np.ndarray, float]:
    """Covariance of ``[Re e, Im e]`` and mean of the lines' random errors ``e``.

    Parameters
    ----------
    model : EstimateModel
        The lines and the estimator (its window's error model).
    theta : array_like
        The curve ``(g, fn_hz, zeta)`` at which leakage errors are evaluated (Welch).
    std : ndarray
        The frf's standard deviation of ``|H|`` per line.

    Returns
    -------
    cov : ndarray, shape (2 n, 2 n)
    mean : ndarray of complex, shape (n,)
        Zero except for the O(1 / segments) bias of a Welch ratio.
    noise_var : float
        Welch: the white output-noise variance per unit input variance (else 0).
    """
    kind = model.window.errors
    if kind == "welch":
        c, p, mean, lam = first_order_errors(model, theta, std)
    else:
        var, lam = 2 * std**2, 0.0
        if kind == "periodic":  # weights from variances of 2 (P - 1) degrees of freedom
            nu = 2 * (model.window.segments - 1)
            var = var * (nu / (nu - 2) if nu > 3 else MAX_WEIGHT_NOISE)
        c, p, mean = np.diag(var).astype(complex), np.zeros((var.size, var.size)), 0
    cov = 0.5 * np.block([[(c + p).real, (p - c).imag], [(c + p).imag, (c - p).real]])
    return cov, np.broadcast_to(mean, (std.size,)).astype(complex), lam


@dataclass
class ResonanceFit:
    """The fitted curve ``theta = (g, fn_hz, zeta)``, its covariance (None without a band),
    the lines used, the fit's chi-square over the median of its reference (``chi2_red``, about
    1 when the curve fits within the errors) and whether that widened the covariance."""

    theta: np.ndarray
    cov: np.ndarray | None
    lines: np.ndarray
    chi2_red: float
    widened: bool
    model: EstimateModel


def _lines(f, guess) -> np.ndarray:
    f_pk, fn0, zeta0 = guess
    k_pk = int(np.argmin(np.abs(f - f_pk)))
    sel = np.abs(f - f_pk) <= FIT_SPAN_BANDWIDTHS * 2 * zeta0 * fn0
    sel[max(k_pk - FIT_MIN_SIDE_LINES, 0) : k_pk + FIT_MIN_SIDE_LINES + 1] = True
    return np.flatnonzero(sel)


def _least_squares(model, hl, whiten, x0):
    def resid(x):
        r = hl - model(x)
        return whiten(np.concatenate([r.real, r.imag]))

    fl = model.f
    return optimize.least_squares(
        resid,
        x0,
        bounds=([-np.inf, fl[0], ZETA_BOUNDS[0]], [np.inf, fl[-1], ZETA_BOUNDS[1]]),
        x_scale=[abs(x0[0]) or 1.0, 2 * x0[2] * x0[1], x0[2]],
        xtol=FIT_XTOL,
    )


def fit_resonance(
    f, h, std, quantity, ts, hold, window, guess, n_rep: int = 0, seed: int = 0
) -> ResonanceFit:
    """Generalised least-squares fit of the SDOF curve to the lines around the peak.

    Parameters
    ----------
    f, h : ndarray
        Lines (Hz, increasing) and the measured response.
    std : ndarray or None
        Standard deviation of ``|H|`` per line; None: relative weights ``1 / |H|`` and no
        covariance.
    quantity : str
        Measured quantity (the power of ``s``).
    ts : float
        Sample time of the data.
    hold : bool
        The input was held by a zero-order hold.
    window : LagWindow
        The estimator's (:func:`estimator_lag_window`).
    guess : (float, float, float)
        ``(f_peak, fn, zeta)`` starting values from the raw readings (they also choose the
        lines: within ``FIT_SPAN_BANDWIDTHS`` half-power bandwidths of the peak).
    n_rep : int, optional
        Welch: replicates of the estimator simulated for the covariance, bias and chi-square
        reference (:mod:`sysdiag.params.welch_errors`); 0: the first-order theory.
    seed : int, optional
        Of the replicates.

    Returns
    -------
    ResonanceFit
    """
    lines = _lines(f, guess)
    if std is not None:
        lines = lines[np.isfinite(std[lines]) & (std[lines] > 0)]
    hl = h[lines]
    model = EstimateModel(f[lines], quantity, ts, hold, window)
    sd = np.abs(hl) if std is None else std[lines]
    fn0 = float(np.clip(guess[1], model.f[0], model.f[-1]))
    unit = model((1.0, fn0, guess[2]))
    g0 = float(np.real(np.vdot(unit / sd, hl / sd)) / np.sum(np.abs(unit / sd) ** 2))
    scale = np.concatenate([sd, sd])
    res = _least_squares(model, hl, lambda r: r / scale, [g0, fn0, guess[2]])
    dof = max(2 * lines.size - 3, 1)
    if std is None:
        return ResonanceFit(res.x, None, lines, float(np.sum(res.fun**2) / dof), False, model)
    cov_lines, mean, noise_var = line_errors(model, res.x, sd)
    cov_lines += COV_RIDGE * np.trace(cov_lines) / cov_lines.shape[0] * np.eye(len(cov_lines))
    chol = linalg.cholesky(cov_lines, lower=True)

    def whiten(r):
        return linalg.solve_triangular(chol, r, lower=True)

    simulate = window.errors == "welch" and n_rep > 1
    res = _least_squares(model, hl if simulate else hl - mean, whiten, res.x)
    theta, chi2 = np.asarray(res.x), float(np.sum(res.fun**2))
    with np.errstate(all="ignore"):
        bread = np.linalg.pinv(res.jac.T @ res.jac)
    if simulate:
        errors = simulate_h1_errors(model, theta, noise_var, n_rep, seed)
        white = whiten(np.concatenate([errors.real, errors.imag], axis=1).T)
        shifts = bread @ res.jac.T @ white  # the fit's linear response to each replicate
        theta = theta - shifts.mean(axis=1)  # the estimator's few-average bias
        cov = np.cov(shifts)
        reference = np.sum((white - res.jac @ shifts) ** 2, axis=0)
        limit, typical = np.quantile(reference, CHI2_QUANTILE), float(np.median(reference))
    else:
        cov = bread
        limit, typical = stats.chi2.ppf(CHI2_QUANTILE, dof), float(stats.chi2.median(dof))
    widened = chi2 > limit
    if widened:
        cov = cov * chi2 / typical
    return ResonanceFit(theta, cov, lines, chi2 / typical, bool(widened), model)


def sdof_peak(theta, quantity: str) -> tuple[float, float]:
    """Peak frequency (Hz) and level ``|G|`` of the continuous curve ``theta`` (closed form).

    Displacement peaks at ``wn sqrt(1 - 2 zeta^2)`` with ``|g| / (2 zeta sqrt(1 - zeta^2)
    wn^2)``; velocity at ``wn`` with ``|g| / (2 zeta wn)``; acceleration at ``wn / sqrt(1 - 2
    zeta^2)`` with ``|g| / (2 zeta sqrt(1 - zeta^2))``. ``nan`` frequency without a peak.
    """
    g, fn, zeta = (abs(float(x)) for x in theta)
    wn = 2 * math.pi * fn
    root = 1 - 2 * zeta**2
    if quantity == "velocity":
        return fn, g / (2 * zeta * wn)
    level = g / (2 * zeta * math.sqrt(1 - zeta**2))
    if quantity == "displacement":
        return (fn * math.sqrt(root) if root > 0 else math.nan), level / wn**2
    return (fn / math.sqrt(root) if root > 0 else math.nan), level
