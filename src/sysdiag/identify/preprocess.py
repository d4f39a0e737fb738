"""Preprocessing before estimation: mean/trend removal, band-pass prefilter, decimation; and the
same steps applied to another record before a model meets it.

Every step is recorded so the model artifact says what was done to the data.

Offsets
-------
By default (``identify.preprocess.remove_mean``) the estimation data's means are removed and
stored in the model as its operating point (``Model.offsets``): the model maps ``u - u0`` to
``y - y0``. Several estimation records share one operating point, their pooled (sample-weighted)
means. A model estimated without mean removal records zero offsets. :func:`prepare_record` readies
another record for a model in one of three ways (``validate.offsets``, ``diagnose.offsets``):

``"model"`` (default)
    The record keeps its levels and the model applies its own offsets when it simulates or
    predicts (:mod:`sysdiag.model.simulate`): a record whose output level moved (a sensor bias)
    shows it as a prediction error. A trend (``detrend``) is a property of a record, not of the
    model, so a detrended model has the record's own trend removed and the model's levels put
    back; a prefilter runs on the deviations from the model's levels (a band-pass would
    otherwise remove the record's level before the model sees it).
``"record"``
    Each record's own means (or trend) removed and the model used without offsets: what MATLAB
    users do with ``detrend`` before ``compare``. A level shift goes unseen.
``"none"``
    No level removed at all and the model used without offsets (data already centred, or a
    model of absolute signals).

A model that records no offsets (written before they existed) but whose preprocessing removed
the means is used in ``"record"`` mode, as it was then, with a note.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sysdiag.data import IOData
from sysdiag.errors import ConfigError
from sysdiag.identify.config import PreprocessConfig

if TYPE_CHECKING:
    from sysdiag.model.types import Model

PREFILTER_ORDER = 4
#: How another record's levels are handled before a model meets it (see the module docstring).
OFFSET_MODES = ("model", "record", "none")
#: Preprocessing that does nothing (the refit of a record already prepared).
NO_PREPROCESSING = PreprocessConfig(remove_mean=False)


def preprocess(
    data: IOData, cfg: PreprocessConfig, means: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[IOData, dict]:
    """Apply the configured preprocessing to a record.

    Parameters
    ----------
    data : IOData
        Raw record.
    cfg : PreprocessConfig
        Steps to apply, in the order decimate, detrend or remove mean, prefilter.
    means : tuple of ndarray, optional
        ``(u0, y0)`` removed instead of the record's own means (``remove_mean``); several
        records of one model share their pooled means (:func:`preprocess_records`).

    Returns
    -------
    IOData
        The processed record (``ts`` multiplied by the decimation factor).
    dict
        The record of what was done: removed means/trends per channel, filter band and order,
        decimation factor.
    """
    from scipy import signal  # on first use (scipy.signal is slow to import)

    u, y, ts, record = _decimated(data, cfg)
    if cfg.detrend:
        t = np.arange(len(u), dtype=float)
        record["detrend"] = {"u": _linear_fit(t, u), "y": _linear_fit(t, y)}
        u = signal.detrend(u, axis=0, type="linear")
        y = signal.detrend(y, axis=0, type="linear")
    elif cfg.remove_mean:
        mu, my = (u.mean(axis=0), y.mean(axis=0)) if means is None else means
        record["remove_mean"] = {"u": np.asarray(mu).tolist(), "y": np.asarray(my).tolist()}
        u, y = u - mu, y - my
    if cfg.prefilter is not None:
        u, y = _prefiltered(u, y, ts, cfg.prefilter)
        record["prefilter"] = {
            "band_hz": list(cfg.prefilter),
            "order": PREFILTER_ORDER,
            "type": "butterworth, zero phase",
        }
    return _record_like(data, u, y, ts), record


def preprocess_records(
    records: list[IOData], cfg: PreprocessConfig
) -> tuple[list[IOData], list[dict], dict]:
    """Preprocess the estimation records of one model and give the model's offsets.

    Parameters
    ----------
    records : list of IOData
        Raw estimation records (same channels).
    cfg : PreprocessConfig
        The steps (:func:`preprocess`).

    Returns
    -------
    processed : list of IOData
        The records the estimator sees.
    steps : list of dict
        What was done to each.
    offsets : dict
        ``{"u": [...], "y": [...]}``: the pooled means of the (decimated) records when
        ``remove_mean`` or ``detrend`` is set, else zeros (a model of the absolute signals).
    """
    decimated = [_decimated(r, cfg)[:2] for r in records]
    n = sum(u.shape[0] for u, _ in decimated)
    mu = sum(u.sum(axis=0) for u, _ in decimated) / n
    my = sum(y.sum(axis=0) for _, y in decimated) / n
    if not (cfg.remove_mean or cfg.detrend):
        mu, my = np.zeros_like(mu), np.zeros_like(my)
    out = [preprocess(r, cfg, (mu, my)) for r in records]
    return [o[0] for o in out], [o[1] for o in out], {"u": mu.tolist(), "y": my.tolist()}


def prepare_record(
    model: Model, data: IOData, cfg: PreprocessConfig, mode: str = "model"
) -> tuple[Model, IOData, dict]:
    """Another record readied for a model: its preprocessing, its levels handled by ``mode``.

    Parameters
    ----------
    model : Model
        The model (its ``offsets``).
    data : IOData
        Raw record with the model's channels.
    cfg : PreprocessConfig
        The model's preprocessing (from its envelope).
    mode : {"model", "record", "none"}
        See the module docstring.

    Returns
    -------
    Model
        The model to use on the record: itself (``"model"``) or :meth:`Model.without_offsets`.
    IOData
        The prepared record.
    dict
        ``mode`` (the one applied), ``u``, ``y`` (the levels removed, or the model's own
        applied; None for ``"none"``) and ``note`` (None, or why the mode changed).
    """
    if mode not in OFFSET_MODES:
        raise ConfigError(f"offsets: must be one of {', '.join(OFFSET_MODES)}, not {mode!r}")
    note = None
    if mode == "model" and model.offsets is None and (cfg.remove_mean or cfg.detrend):
        mode = "record"
        note = (
            "the model records no offsets (written by an older sysdiag): each record's own "
            "means are removed"
        )
    u, y, ts, _ = _decimated(data, cfg)
    if mode == "none":
        levels = None
    elif mode == "record":
        mu, my = u.mean(axis=0), y.mean(axis=0)
        levels = {"u": mu.tolist(), "y": my.tolist()}
        u, y = _centred(u, y, cfg, mu, my)
    else:
        mu, my = model.offset_arrays()
        levels = {"u": mu.tolist(), "y": my.tolist()}
    # The model's levels: a trend or a prefilter acts on the deviations from them, which are
    # then put back on them (the record's samples untouched otherwise).
    recentre = mode == "model" and (cfg.detrend or cfg.prefilter is not None)
    if recentre:
        u, y = _centred(u, y, cfg, mu, my)
    if cfg.prefilter is not None:
        u, y = _prefiltered(u, y, ts, cfg.prefilter)
    if recentre:
        u, y = u + mu, y + my
    view = model if mode == "model" else model.without_offsets()
    info = {"mode": mode, "u": None, "y": None, "note": note}
    if levels is not None:
        info.update(levels)
    return view, _record_like(data, u, y, ts), info


def deviations(model: Model, data: IOData) -> tuple[Model, IOData, dict | None]:
    """A record as deviations from the model's operating point, and the model without offsets
    (for code that filters the data itself, not through :mod:`sysdiag.model.simulate`).

    The input is taken about the record's own mean ``u_bar`` and the output about the level the
    model gives that input in steady state, ``y0 + G(1) (u_bar - u0)``: the record is assumed
    to start in steady state at its own input level, not at rest at the model's (``u_bar`` and
    ``u0`` differ by the sampling error of two means, whose step would otherwise start every
    record with a transient). A level the model does not explain (a sensor bias) stays in the
    output. A model without offsets leaves the record as it is.

    Returns
    -------
    Model, IOData
        The model without offsets and the record.
    dict or None
        ``u`` and ``y``: the levels removed (None when nothing was removed).
    """
    if not model.has_offsets:
        return model.without_offsets(), data, None
    u0, y0 = model.offset_arrays()
    u_bar = data.u.mean(axis=0)
    level = y0 + model.dc_gain() @ (u_bar - u0) + _level_correction(model)
    if not np.all(np.isfinite(level)):  # an integrating model: no steady state
        u_bar, level = u0, y0
    shifted = _record_like(data, data.u - u_bar, data.y - level, data.ts)
    return model.without_offsets(), shifted, {"u": u_bar.tolist(), "y": level.tolist()}


def estimation_residual_mean(model: Model, records: list[IOData]) -> list[float] | None:
    """Mean of the model's one-step errors on its preprocessed estimation records, per output.

    The estimators fit no intercept: on a record whose output mean is not quite
    ``G(1)`` times its input mean (the input's last samples have not reached the output yet,
    of the order of ``G(1) sigma_u sqrt(tau) / N``) their errors keep a small mean. Stored in
    ``fit["residual_mean"]``, it completes the level the offsets give (:func:`deviations`).
    None when the errors are not finite.
    """
    from sysdiag.model.simulate import prediction_start, residuals

    plain = model.without_offsets()
    total, count = 0.0, 0
    with np.errstate(all="ignore"):
        for rec in records:
            k = prediction_start(plain, "zero", 0, rec.n_samples)
            e = residuals(plain, rec, "zero")[k:]
            total = total + e.sum(axis=0)
            count += e.shape[0]
    mean = np.asarray(total, dtype=float) / max(count, 1)
    return mean.tolist() if count and np.all(np.isfinite(mean)) else None


def _level_correction(model: Model) -> np.ndarray:
    """The output level that gives the errors the mean they had on the estimation data
    (``fit["residual_mean"]`` over the errors' steady-state gain ``A(1) D(1) / C(1)``)."""
    m0 = model.fit.get("residual_mean")
    out = np.zeros(model.n_outputs)
    if m0 is None or model.poly is None or len(m0) != model.n_outputs:
        return out
    for i, b in enumerate(model.poly):
        gain = np.sum(b.A) * np.sum(b.D) / np.sum(b.C)
        if np.isfinite(gain) and abs(gain) > 1e-12:
            out[i] = float(m0[i]) / gain
    return out


# -- steps ----------------------------------------------------------------------------------------


def _decimated(data: IOData, cfg: PreprocessConfig):
    from scipy import signal  # on first use (scipy.signal is slow to import)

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
    return u, y, ts, record


def _centred(u, y, cfg: PreprocessConfig, mu, my):
    """The record's own trend (``detrend``), else the levels ``mu, my``, removed."""
    from scipy import signal  # on first use (scipy.signal is slow to import)

    if cfg.detrend:
        return signal.detrend(u, axis=0, type="linear"), signal.detrend(y, axis=0, type="linear")
    return u - mu, y - my


def _prefiltered(u, y, ts: float, band) -> tuple[np.ndarray, np.ndarray]:
    from scipy import signal  # on first use (scipy.signal is slow to import)

    low, high = band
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
    return signal.sosfiltfilt(sos, u, axis=0), signal.sosfiltfilt(sos, y, axis=0)


def _record_like(data: IOData, u, y, ts) -> IOData:
    return IOData(u, y, ts, data.inputs, data.outputs, data.t0, dict(data.meta))


def _linear_fit(t: np.ndarray, x: np.ndarray) -> list[list[float]]:
    coef = np.polynomial.polynomial.polyfit(t, x, 1)
    return np.atleast_2d(coef).T.tolist()
