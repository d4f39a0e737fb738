"""Preprocessing before estimation: mean/trend removal, band-pass prefilter, decimation.

Every step is recorded so the model artifact says what was done to the data.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from sysdiag.data import IOData
from sysdiag.errors import ConfigError
from sysdiag.identify.config import PreprocessConfig

PREFILTER_ORDER = 4


def preprocess(data: IOData, cfg: PreprocessConfig) -> tuple[IOData, dict]:
    """Apply the configured preprocessing to a record.

    Parameters
    ----------
    data : IOData
        Raw record.
    cfg : PreprocessConfig
        Steps to apply, in the order decimate, detrend or remove mean, prefilter.

    Returns
    -------
    IOData
        The processed record (``ts`` multiplied by the decimation factor).
    dict
        The record of what was done: removed means/trends per channel, filter band and order,
        decimation factor.
    """
    u, y, ts = data.u.copy(), data.y.copy(), data.ts
    record: dict = {}
    if cfg.decimate > 1:
        q = cfg.decimate
        if data.n_samples < 30 * q:
            raise ConfigError(
                f"identify.preprocess.decimate: {q} is too large for {data.n_samples} samples"
            )
        u = signal.decimate(u, q, axis=0, ftype="iir", zero_phase=True)
        y = signal.decimate(y, q, axis=0, ftype="iir", zero_phase=True)
        ts *= q
        record["decimate"] = q
    if cfg.detrend:
        t = np.arange(len(u), dtype=float)
        record["detrend"] = {"u": _linear_fit(t, u), "y": _linear_fit(t, y)}
        u = signal.detrend(u, axis=0, type="linear")
        y = signal.detrend(y, axis=0, type="linear")
    elif cfg.remove_mean:
        mu, my = u.mean(axis=0), y.mean(axis=0)
        record["remove_mean"] = {"u": mu.tolist(), "y": my.tolist()}
        u, y = u - mu, y - my
    if cfg.prefilter is not None:
        low, high = cfg.prefilter
        nyq = 0.5 / ts
        if not (high < nyq and low < high):
            raise ConfigError(
                f"identify.preprocess.prefilter: band {low}-{high} Hz must lie below the "
                f"Nyquist frequency {nyq:g} Hz with low < high"
            )
        if low > 0:
            sos = signal.butter(PREFILTER_ORDER, [low, high], "bandpass", fs=1 / ts, output="sos")
        else:
            sos = signal.butter(PREFILTER_ORDER, high, "lowpass", fs=1 / ts, output="sos")
        u = signal.sosfiltfilt(sos, u, axis=0)
        y = signal.sosfiltfilt(sos, y, axis=0)
        record["prefilter"] = {
            "band_hz": [low, high],
            "order": PREFILTER_ORDER,
            "type": "butterworth, zero phase",
        }
    out = IOData(u, y, ts, data.inputs, data.outputs, data.t0, dict(data.meta))
    return out, record


def _linear_fit(t: np.ndarray, x: np.ndarray) -> list[list[float]]:
    coef = np.polynomial.polynomial.polyfit(t, x, 1)
    return np.atleast_2d(coef).T.tolist()
