"""Measurement-noise configuration and generation for simulated datasets.

Noise is additive on each output channel, independent between channels, and built from white
Gaussian innovations ``e`` (unit variance before scaling, drawn with
``numpy.random.default_rng(seed)``) passed through a discrete filter ``H(q) = num(q^-1) /
den(q^-1)``:

* no ``color`` and no ``use_model``: white noise, ``H = 1``;
* ``color``: the given filter, the same for every channel;
* ``use_model`` (polynomial plants only): ``H_i = C_i / (A_i D_i)`` of output ``i``, i.e. ARMAX
  / Box-Jenkins noise.

Filtered noise starts in its stationary regime: a burn-in (the filter order for FIR filters,
plus the samples for the slowest pole to decay to 1e-12 for IIR ones, at most ``MAX_BURN_IN``)
is generated first and discarded. White noise has no burn-in: channel ``i`` is
``sigma * rng.standard_normal((N, ny))[:, i]``. A model noise filter with poles on or outside
the unit circle starts from rest instead.

Level
-----
``std``
    Theoretical scaling. With ``color`` it is the standard deviation of the coloured noise:
    ``e`` gets the std ``std / ||h||_2`` (``h`` the filter's impulse response). With
    ``use_model`` it is the standard deviation of the innovations ``e`` (the ``lambda`` of the
    identification literature). The realised sample std fluctuates around it.
``snr_db``
    Exact scaling. The SNR of output channel ``i`` is
    ``10 * log10(var(y_clean_i) / var(noise_i))`` with ``var`` the sample variance about the
    sample mean (``numpy.var``, ``ddof=0``) over the whole record, computed on the noise-free
    simulated output (after actuator and parameter faults, before sensor faults). The filtered
    noise of each channel is scaled so that the realised ratio equals the requested SNR to
    rounding error.
"""

from __future__ import annotations

import math

import lazy_loader
from pydantic import Field, field_validator, model_validator

from sysdiag.config.base import StrictModel
from sysdiag.errors import ConfigError, InputDataError
from sysdiag.model.statespace import companion_realization

np = lazy_loader.load("numpy")  # loaded on first use: config-only commands never need it

#: Longest burn-in generated to bring a slow noise filter to its stationary regime.
MAX_BURN_IN = 100_000
#: Residual decay of the slowest filter pole at the end of the burn-in.
BURN_IN_DECAY = 1e-12


def _max_pole_radius(den) -> float:
    den = np.trim_zeros(np.asarray(den, dtype=float), "b")
    if den.size <= 1:
        return 0.0
    return float(np.max(np.abs(np.roots(den))))


class ColorFilter(StrictModel):
    """A discrete noise-shaping filter ``num(q^-1) / den(q^-1)``.

    Coefficients start at the ``q^0`` term; ``den`` must be stable (roots inside the unit
    circle) and ``num`` not identically zero.
    """

    num: list[float] = Field(default_factory=lambda: [1.0], min_length=1)
    den: list[float] = Field(default_factory=lambda: [1.0], min_length=1)

    @field_validator("num")
    @classmethod
    def _num_nonzero(cls, v: list[float]) -> list[float]:
        if not any(c != 0.0 for c in v):
            raise ValueError("color.num must not be all zeros")
        return v

    @field_validator("den")
    @classmethod
    def _den_stable(cls, v: list[float]) -> list[float]:
        if v[0] == 0.0:
            raise ValueError("color.den must start with a non-zero q^0 coefficient")
        if _max_pole_radius(v) >= 1.0:
            raise ValueError("color.den must be stable (all roots strictly inside |z| = 1)")
        return v


class NoiseConfig(StrictModel):
    """Additive output noise: give ``snr_db`` or ``std`` (neither = no noise, both = error)."""

    snr_db: float | None = None
    std: float | None = Field(None, ge=0.0)
    color: ColorFilter | None = None
    use_model: bool = Field(
        False, description="Polynomial plants: shape the noise with C/(A D) of the model."
    )
    seed: int | None = Field(None, description="Overrides the seed passed to simulate().")

    @model_validator(mode="after")
    def _consistent(self) -> NoiseConfig:
        if self.snr_db is not None and self.std is not None:
            raise ValueError("give either 'snr_db' or 'std' for the noise, not both")
        if self.use_model and self.color is not None:
            raise ValueError("'use_model' and 'color' are exclusive noise shapes")
        return self


def filter_h2_norm(num, den) -> float:
    """Root of the sum of squares of the impulse response of ``num(q^-1) / den(q^-1)``.

    Parameters
    ----------
    num, den : array_like
        Coefficients in ascending powers of ``q^-1``; ``den`` stable.

    Returns
    -------
    float
        ``||h||_2``, computed exactly from a discrete Lyapunov equation.
    """
    num = np.asarray(num, dtype=float)
    den = np.asarray(den, dtype=float)
    length = max(num.size, den.size)
    num = np.pad(num, (0, length - num.size)) / den[0]
    den = np.pad(den, (0, length - den.size)) / den[0]
    if length == 1 or not np.any(num[1:] - num[0] * den[1:]):
        return float(abs(num[0]))
    a, b, c, d = companion_realization(num, den)
    from scipy import linalg

    p = linalg.solve_discrete_lyapunov(a, b @ b.T)
    return float(np.sqrt((c @ p @ c.T + d @ d.T)[0, 0]))


def _burn_in(num, den) -> int:
    """Samples to discard so that the filter output is stationary (0 for white noise)."""
    r = _max_pole_radius(den)
    order = max(len(num), len(den)) - 1
    if r >= 1.0:
        return 0
    if r == 0.0:
        return order
    return min(MAX_BURN_IN, order + math.ceil(math.log(BURN_IN_DECAY) / math.log(r)))


def generate_noise(
    config: NoiseConfig | None,
    y_clean: np.ndarray,
    seed: int = 0,
    model_filters: list[tuple[np.ndarray, np.ndarray]] | None = None,
) -> tuple[np.ndarray, dict]:
    """Generate the additive output noise described by `config`.

    Parameters
    ----------
    config : NoiseConfig or None
        Noise specification; None (or neither ``std`` nor ``snr_db``) gives zeros.
    y_clean : ndarray, shape (N, ny)
        Noise-free output, the reference of ``snr_db``.
    seed : int, optional
        Seed used when ``config.seed`` is None.
    model_filters : list of (num, den), optional
        Per-output ``C_i`` and ``A_i D_i`` of a polynomial plant, required by ``use_model``.

    Returns
    -------
    noise : ndarray, shape (N, ny)
        The noise sequence.
    info : dict
        ``shape`` ("none", "white", "color", "model"), ``seed``, ``burn_in``, and per channel
        ``innovation_std`` (std of the scaled innovations ``e``), ``noise_std`` (realised) and
        ``snr_db`` (realised; None when the noise is zero).

    Raises
    ------
    ConfigError
        ``use_model`` without model filters.
    InputDataError
        ``snr_db`` requested for a channel whose clean output has zero variance.
    """
    n, ny = y_clean.shape
    if config is None or (config.std is None and config.snr_db is None):
        return np.zeros((n, ny)), {"shape": "none"}
    used_seed = seed if config.seed is None else config.seed
    if config.use_model:
        if model_filters is None:
            raise ConfigError(
                "noise 'use_model' needs a polynomial plant (its C/(A D) shapes the noise)",
                hint="use 'color' to shape the noise of other plant types",
            )
        filters = [(np.asarray(b, float), np.asarray(a, float)) for b, a in model_filters]
        shape = "model"
    elif config.color is not None:
        filt = (np.asarray(config.color.num, float), np.asarray(config.color.den, float))
        filters = [filt] * ny
        shape = "color"
    else:
        filters = [(np.ones(1), np.ones(1))] * ny
        shape = "white"
    from scipy import signal

    burn = max(_burn_in(b, a) for b, a in filters)
    rng = np.random.default_rng(used_seed)
    white = rng.standard_normal((n + burn, ny))
    noise = np.empty((n, ny))
    innovation_std = []
    for i, (b, a) in enumerate(filters):
        v = signal.lfilter(b, a, white[:, i])[burn:]
        if config.std is not None:
            scale = config.std if shape == "model" else config.std / filter_h2_norm(b, a)
        else:
            var_clean = float(np.var(y_clean[:, i]))
            var_v = float(np.var(v))
            if var_clean == 0.0:
                raise InputDataError(
                    f"cannot set snr_db: the clean output of channel {i} has zero variance",
                    hint="excite the plant with a non-zero input, or give the noise 'std'",
                )
            scale = math.sqrt(var_clean / 10.0 ** (config.snr_db / 10.0) / var_v)
        noise[:, i] = scale * v
        innovation_std.append(float(scale))
    var_noise = np.var(noise, axis=0)
    var_clean = np.var(y_clean, axis=0)
    snr = [
        float(10.0 * np.log10(vc / vn)) if vn > 0 and vc > 0 else None
        for vc, vn in zip(var_clean, var_noise, strict=True)
    ]
    info = {
        "shape": shape,
        "seed": used_seed,
        "burn_in": burn,
        "innovation_std": innovation_std,
        "noise_std": [float(s) for s in np.sqrt(var_noise)],
        "snr_db": snr,
    }
    return noise, info
