"""The frequency-response container, frequency grids and the band conventions.

Conventions shared by every estimator of :mod:`sysdiag.frequency`:

* ``response[k, i, j]`` is the complex response from input ``j`` to output ``i`` at
  ``freq_hz[k]`` (a discrete-time response, ``z = exp(j 2 pi f ts)``).
* Bands are two-sided intervals at ``confidence`` (0.95 by default). From a standard deviation
  ``s`` of ``|H|`` the magnitude band is ``|H| (1 +/- z s / |H|)`` in dB (the linearised
  transformation; its lower limit is ``-inf`` dB where ``z s >= |H|``) and the phase band is
  ``phase +/- z s_phase``. ``band_valid`` flags where the relative standard deviation ``s / |H|``
  exceeds :data:`LINEAR_BAND_MAX_EPS`, beyond which first-order error formulas are unreliable.
* The phase is unwrapped along frequency (per channel pair, NaN entries skipped); band limits
  of the phase are stored relative to that unwrapped phase. Monte Carlo bands of a model are
  percentiles of the drawn responses instead (:mod:`sysdiag.frequency.model`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sysdiag.errors import ConfigError

DEFAULT_CONFIDENCE = 0.95
#: Relative standard deviation of ``|H|`` (Bendat & Piersol's normalised random error) above
#: which the first-order (linearised) band is flagged as unreliable.
LINEAR_BAND_MAX_EPS = 0.2
#: Default number of points and lowest frequency (fraction of Nyquist) of a log grid.
DEFAULT_GRID_POINTS = 500
LOG_GRID_DECADES = 3.0
#: Relative tolerance on a frequency at (not above) the Nyquist frequency.
NYQUIST_TOL = 1e-9

_OPTIONAL_ARRAYS = (
    "std_mag",
    "std_phase",
    "mag_db_low",
    "mag_db_high",
    "phase_deg_low",
    "phase_deg_high",
    "band_valid",
    "coherence",
    "multiple_coherence",
)


@dataclass
class FrequencyResponse:
    """A frequency response (model or estimate) with optional bands and coherence.

    Parameters
    ----------
    freq_hz : ndarray, shape (n,)
        Frequencies in Hz, increasing.
    response : ndarray of complex, shape (n, ny, nu)
        ``response[k, i, j]``: input ``j`` to output ``i``.
    method : str
        How it was obtained: ``"model"``, ``"h1"``, ``"h2"``, ``"hv"``, ``"etfe"``, ``"spa"``,
        ``"periodic"``.
    inputs, outputs : list of str
        Channel column names (e.g. ``"force_N"``, ``"accel_m_s2"``).
    std_mag : ndarray, shape (n, ny, nu), optional
        Standard deviation of ``|H|`` (linear units of the response).
    std_phase : ndarray, shape (n, ny, nu), optional
        Standard deviation of the phase in degrees.
    mag_db_low, mag_db_high, phase_deg_low, phase_deg_high : ndarray, shape (n, ny, nu), optional
        Band limits at ``confidence`` (dB and degrees; phase limits follow
        :meth:`phase_deg`).
    band_valid : ndarray of bool, shape (n, ny, nu), optional
        False where the band's first-order approximation is unreliable.
    confidence : float, optional
        Two-sided confidence level of the band.
    band_method : str, optional
        ``"delta"``, ``"montecarlo"``, ``"random_error"`` (from coherence and averages) or
        ``"periodic"`` (sample variance over periods).
    coherence : ndarray, shape (n, ny, nu), optional
        Ordinary coherence of each pair.
    multiple_coherence : ndarray, shape (n, ny), optional
        Multiple coherence of each output with all inputs (equals ``coherence`` for one input).
    n_averages : float, optional
        Effective number of independent averages behind the estimate (Bendat & Piersol's
        ``n_d``).
    ts : float, optional
        Sample time of the underlying model or data in seconds.
    info : dict
        Estimator settings (window, segment length, overlap, lag window ...).
    """

    freq_hz: np.ndarray
    response: np.ndarray
    method: str
    inputs: list[str]
    outputs: list[str]
    std_mag: np.ndarray | None = None
    std_phase: np.ndarray | None = None
    mag_db_low: np.ndarray | None = None
    mag_db_high: np.ndarray | None = None
    phase_deg_low: np.ndarray | None = None
    phase_deg_high: np.ndarray | None = None
    band_valid: np.ndarray | None = None
    confidence: float | None = None
    band_method: str | None = None
    coherence: np.ndarray | None = None
    multiple_coherence: np.ndarray | None = None
    n_averages: float | None = None
    ts: float | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.freq_hz = np.asarray(self.freq_hz, dtype=float).reshape(-1)
        self.response = np.asarray(self.response, dtype=complex)
        n = self.freq_hz.shape[0]
        if self.response.ndim != 3 or self.response.shape[0] != n:
            raise ValueError(f"response must have shape ({n}, ny, nu), got {self.response.shape}")
        ny, nu = self.response.shape[1:]
        if len(self.inputs) != nu or len(self.outputs) != ny:
            raise ValueError("channel names do not match the response shape")
        for name in _OPTIONAL_ARRAYS:
            value = getattr(self, name)
            if value is None:
                continue
            dtype = bool if name == "band_valid" else float
            value = np.asarray(value, dtype=dtype)
            want = (n, ny) if name == "multiple_coherence" else (n, ny, nu)
            if value.shape != want:
                raise ValueError(f"{name} must have shape {want}, got {value.shape}")
            setattr(self, name, value)

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return self.response.shape[2]

    @property
    def n_outputs(self) -> int:
        """Number of outputs."""
        return self.response.shape[1]

    @property
    def has_band(self) -> bool:
        """Whether magnitude band limits are present."""
        return self.mag_db_low is not None and self.mag_db_high is not None

    def pair_names(self) -> list[str]:
        """``"output/input"`` for every pair, outputs outer, inputs inner."""
        return [f"{o}/{i}" for o in self.outputs for i in self.inputs]

    def magnitude(self) -> np.ndarray:
        """``|H|``, shape (n, ny, nu)."""
        return np.abs(self.response)

    def magnitude_db(self) -> np.ndarray:
        """``20 log10 |H|`` (``-inf`` where the response is zero), shape (n, ny, nu)."""
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(np.abs(self.response))

    def phase_deg(self) -> np.ndarray:
        """Phase in degrees, unwrapped along frequency per pair, shape (n, ny, nu)."""
        return np.degrees(unwrap_phase(self.response))

    def to_dict(self) -> dict[str, Any]:
        """Plain form (arrays kept as ndarrays, complex split into real and imaginary parts)."""
        d: dict[str, Any] = {
            "method": self.method,
            "inputs": list(self.inputs),
            "outputs": list(self.outputs),
            "freq_hz": self.freq_hz,
            "response_real": self.response.real,
            "response_imag": self.response.imag,
            "confidence": self.confidence,
            "band_method": self.band_method,
            "n_averages": self.n_averages,
            "ts": self.ts,
            "info": self.info,
        }
        for name in _OPTIONAL_ARRAYS:
            d[name] = getattr(self, name)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FrequencyResponse:
        """Inverse of :meth:`to_dict` (also accepts its JSON form, ``None`` for non-finite)."""
        response = _float_array(d["response_real"]) + 1j * _float_array(d["response_imag"])
        kwargs = {}
        for name in _OPTIONAL_ARRAYS:
            value = d.get(name)
            if value is not None:
                kwargs[name] = (
                    np.asarray(value, dtype=bool) if name == "band_valid" else _float_array(value)
                )
        if kwargs.get("mag_db_low") is not None and kwargs.get("mag_db_high") is not None:
            low, high = kwargs["mag_db_low"], kwargs["mag_db_high"]  # JSON turned -inf to None
            kwargs["mag_db_low"] = np.where(np.isnan(low) & np.isfinite(high), -np.inf, low)
        return cls(
            freq_hz=_float_array(d["freq_hz"]),
            response=response,
            method=d["method"],
            inputs=list(d["inputs"]),
            outputs=list(d["outputs"]),
            confidence=d.get("confidence"),
            band_method=d.get("band_method"),
            n_averages=d.get("n_averages"),
            ts=d.get("ts"),
            info=dict(d.get("info") or {}),
            **kwargs,
        )


def _float_array(value) -> np.ndarray:
    """An array from nested lists in which ``None`` stands for NaN."""
    arr = np.asarray(value, dtype=object)
    return np.where(arr == None, np.nan, arr).astype(float)  # noqa: E711


def unwrap_phase(response: np.ndarray) -> np.ndarray:
    """Phase in radians unwrapped along axis 0, skipping non-finite entries.

    Parameters
    ----------
    response : ndarray of complex, shape (n, ...)

    Returns
    -------
    ndarray, shape (n, ...)
        NaN where the response is not finite.
    """
    response = np.asarray(response, dtype=complex)
    phase = np.angle(response)
    finite = np.isfinite(response)
    flat_p = phase.reshape(phase.shape[0], -1)
    flat_f = finite.reshape(finite.shape[0], -1)
    out = np.full_like(flat_p, np.nan)
    for c in range(flat_p.shape[1]):
        ok = flat_f[:, c]
        out[ok, c] = np.unwrap(flat_p[ok, c])
    return out.reshape(phase.shape)


def z_value(confidence: float) -> float:
    """Two-sided standard-normal quantile, e.g. 1.96 for 0.95.

    Raises
    ------
    ConfigError
        `confidence` outside (0, 1).
    """
    from statistics import NormalDist

    check_confidence(confidence)
    return NormalDist().inv_cdf(0.5 + confidence / 2.0)


def check_confidence(confidence: float) -> None:
    """Raise ConfigError unless ``0 < confidence < 1``."""
    if not (0.0 < float(confidence) < 1.0):
        raise ConfigError(f"confidence must be between 0 and 1 (exclusive), got {confidence}")


@dataclass
class Band:
    """Band limits and standard deviations derived from a response (see :func:`linear_band`)."""

    std_mag: np.ndarray
    std_phase: np.ndarray
    mag_db_low: np.ndarray
    mag_db_high: np.ndarray
    phase_deg_low: np.ndarray
    phase_deg_high: np.ndarray
    band_valid: np.ndarray

    def as_kwargs(self) -> dict[str, np.ndarray]:
        """The fields as keyword arguments of :class:`FrequencyResponse`."""
        return dict(self.__dict__)


def linear_band(response: np.ndarray, std_mag: np.ndarray, std_phase_rad: np.ndarray, z: float):
    """Linearised band: ``|H| (1 +/- z s/|H|)`` in dB and ``phase +/- z s_phase`` in degrees.

    Parameters
    ----------
    response : ndarray of complex, shape (n, ny, nu)
    std_mag : ndarray, shape (n, ny, nu)
        Standard deviation of ``|H|``.
    std_phase_rad : ndarray, shape (n, ny, nu)
        Standard deviation of the phase in radians.
    z : float
        Quantile (1.96 for a 95 % normal band).

    Returns
    -------
    Band
        ``mag_db_low`` is ``-inf`` where ``z std_mag >= |H|``; ``band_valid`` is
        ``std_mag / |H| <= LINEAR_BAND_MAX_EPS``.
    """
    mag = np.abs(response)
    phase = np.degrees(unwrap_phase(response))
    std_deg = np.degrees(std_phase_rad)
    low_lin = mag - z * std_mag
    with np.errstate(divide="ignore", invalid="ignore"):
        low = np.where(low_lin > 0, 20.0 * np.log10(np.where(low_lin > 0, low_lin, 1.0)), -np.inf)
        high = 20.0 * np.log10(mag + z * std_mag)
        valid = std_mag <= LINEAR_BAND_MAX_EPS * mag
    low = np.where(np.isnan(std_mag) | np.isnan(mag), np.nan, low)
    return Band(
        std_mag=std_mag,
        std_phase=std_deg,
        mag_db_low=low,
        mag_db_high=high,
        phase_deg_low=phase - z * std_deg,
        phase_deg_high=phase + z * std_deg,
        band_valid=valid,
    )


def frequency_grid(
    ts: float,
    n: int = DEFAULT_GRID_POINTS,
    scale: str = "log",
    f_min: float | None = None,
    f_max: float | None = None,
) -> np.ndarray:
    """A frequency grid in Hz up to the Nyquist frequency ``1 / (2 ts)``.

    Parameters
    ----------
    ts : float
        Sample time in seconds.
    n : int, optional
        Number of points (at least 2).
    scale : {"log", "linear"}, optional
        Logarithmic (``geomspace``) or linear spacing.
    f_min : float, optional
        Lowest frequency. Default: Nyquist / 10^3 for a log grid, ``f_max / n`` for a linear
        one (so that the linear grid is ``f_max * (1..n) / n`` and avoids 0 Hz).
    f_max : float, optional
        Highest frequency, at most the Nyquist frequency (the default).

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    ConfigError
        Non-positive `ts`, fewer than 2 points, an unknown scale, ``f_max`` above Nyquist or
        ``f_min`` not below ``f_max`` (or not positive on a log grid).
    """
    ts = check_ts(ts)
    if int(n) != n or n < 2:
        raise ConfigError(f"a frequency grid needs at least 2 points, got n = {n}")
    n = int(n)
    nyq = 0.5 / ts
    f_max = nyq if f_max is None else float(f_max)
    if not (0 < f_max <= nyq * (1 + NYQUIST_TOL)):
        raise ConfigError(
            f"f_max = {f_max:g} Hz must be positive and at most the Nyquist frequency {nyq:g} Hz"
        )
    f_max = min(f_max, nyq)
    if scale == "log":
        f_min = nyq * 10.0**-LOG_GRID_DECADES if f_min is None else float(f_min)
        if not (0 < f_min < f_max):
            raise ConfigError(f"a log grid needs 0 < f_min < f_max, got {f_min:g}, {f_max:g} Hz")
        return np.geomspace(f_min, f_max, n)
    if scale == "linear":
        if f_min is None:
            return f_max * np.arange(1, n + 1) / n
        f_min = float(f_min)
        if not (0 <= f_min < f_max):
            raise ConfigError(f"a linear grid needs 0 <= f_min < f_max, got {f_min:g}, {f_max:g}")
        return np.linspace(f_min, f_max, n)
    raise ConfigError(f"unknown frequency scale {scale!r}", hint="use 'log' or 'linear'")


def check_ts(ts) -> float:
    """``ts`` as a float; ConfigError unless it is a positive finite number of seconds."""
    try:
        value = float(ts)
    except (TypeError, ValueError):
        value = float("nan")
    if not (math.isfinite(value) and value > 0):
        raise ConfigError(f"sample time ts = {ts!r} must be a positive number of seconds")
    return value


def check_frequencies(freq_hz, ts: float) -> np.ndarray:
    """Validate a frequency vector: 1-D, finite, within ``[0, Nyquist]``.

    Raises
    ------
    ConfigError
        Empty, not finite, negative or above the Nyquist frequency.
    """
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)):
        raise ConfigError("frequencies must be a non-empty 1-D array of finite values")
    nyq = 0.5 / ts
    if np.any(f < 0) or np.any(f > nyq * (1 + NYQUIST_TOL)):
        raise ConfigError(
            f"frequencies must lie in [0, {nyq:g}] Hz (the Nyquist frequency of ts = {ts:g} s), "
            f"got [{f.min():g}, {f.max():g}] Hz"
        )
    return f
