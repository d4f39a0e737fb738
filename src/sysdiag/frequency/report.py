"""CSV columns of a frequency response and its coherent frequency bands (for the CLI report)."""

from __future__ import annotations

import numpy as np

from sysdiag.errors import ConfigError, EstimationError
from sysdiag.frequency.response import FrequencyResponse

#: The per-pair quantities of :func:`frf_columns`, in column order.
PAIR_QUANTITIES = (
    "mag_db",
    "phase_deg",
    "real",
    "imag",
    "coherence",
    "mag_db_low",
    "mag_db_high",
    "phase_deg_low",
    "phase_deg_high",
)


def frf_column_name(quantity: str, pair: str) -> str:
    """Column name of one per-pair quantity, e.g. ``"mag_db_accel_m_s2/force_N"``."""
    return f"{quantity}_{pair}"


def frf_columns(fr: FrequencyResponse) -> dict[str, np.ndarray]:
    """The columns of the frequency-response CSV, in order.

    Parameters
    ----------
    fr : FrequencyResponse

    Returns
    -------
    dict of str to ndarray, each of shape (n,)
        ``freq_hz``, then for every pair ``"output/input"`` (outputs outer) the quantities
        :data:`PAIR_QUANTITIES` named by :func:`frf_column_name`: ``mag_db``, ``phase_deg``
        (unwrapped), ``real``, ``imag``, ``coherence`` (ordinary coherence of the pair; NaN for a
        model), ``mag_db_low``, ``mag_db_high``, ``phase_deg_low``, ``phase_deg_high`` (NaN
        without a band; ``mag_db_low`` is ``-inf`` where the band reaches zero magnitude).
        Every pair always has all columns, so the CSV layout does not depend on the method.
    """
    arrays = {
        "mag_db": fr.magnitude_db(),
        "phase_deg": fr.phase_deg(),
        "real": fr.response.real,
        "imag": fr.response.imag,
        "coherence": fr.coherence,
        "mag_db_low": fr.mag_db_low,
        "mag_db_high": fr.mag_db_high,
        "phase_deg_low": fr.phase_deg_low,
        "phase_deg_high": fr.phase_deg_high,
    }
    ordered = {q: arrays[q] for q in PAIR_QUANTITIES}
    return {"freq_hz": fr.freq_hz.copy(), **pair_columns(fr, ordered)}


def pair_columns(fr: FrequencyResponse, arrays: dict[str, np.ndarray | None]) -> dict:
    """Per-pair columns of ``arrays``, named by :func:`frf_column_name`.

    Parameters
    ----------
    fr : FrequencyResponse
        Gives the frequencies and the channel names.
    arrays : dict of str to ndarray of shape (n, ny, nu), or None
        The quantities, in column order; ``None`` gives a column of NaN.

    Returns
    -------
    dict of str to ndarray, each of shape (n,)
        For every pair ``"output/input"`` (outputs outer), every quantity of ``arrays`` as a
        float column (a copy).
    """
    nan = np.full(fr.freq_hz.shape, np.nan)
    cols: dict[str, np.ndarray] = {}
    for i, out in enumerate(fr.outputs):
        for j, inp in enumerate(fr.inputs):
            pair = f"{out}/{inp}"
            for q, arr in arrays.items():
                cols[frf_column_name(q, pair)] = np.array(
                    nan if arr is None else arr[:, i, j], dtype=float
                )
    return cols


def coherent_band(
    fr: FrequencyResponse,
    threshold: float = 0.9,
    output: int | None = None,
    min_points: int = 1,
) -> list[tuple[float, float]]:
    """Frequency ranges where the (multiple) coherence exceeds a threshold.

    Parameters
    ----------
    fr : FrequencyResponse
        An estimate from data (with coherence).
    threshold : float, optional
        Coherence level, strictly exceeded.
    output : int, optional
        Output whose multiple coherence is used; default: the smallest over all outputs at
        each frequency (a frequency is coherent when every output is).
    min_points : int, optional
        Shortest run of consecutive grid points that counts as a range.

    Returns
    -------
    list of (float, float)
        ``(f_first, f_last)`` in Hz of each run of consecutive grid points above the threshold,
        in increasing frequency.

    Raises
    ------
    EstimationError
        The response has no coherence (a model response), or no run reaches the threshold; the
        message gives the largest coherence found and where.
    ConfigError
        A threshold outside (0, 1] or an output index out of range.
    """
    if not (0.0 < threshold <= 1.0):
        raise ConfigError(f"coherence threshold must be in (0, 1], got {threshold}")
    coh = fr.multiple_coherence
    if coh is None and fr.coherence is not None and fr.n_inputs == 1:
        coh = fr.coherence[:, :, 0]
    if coh is None:
        raise EstimationError(
            f"no coherent band: the {fr.method} response has no coherence",
            hint="coherence comes from data estimates (h1, h2, hv, spa, smoothed etfe, periodic)",
        )
    if output is not None:
        if not 0 <= output < fr.n_outputs:
            raise ConfigError(f"output index {output} out of range (0..{fr.n_outputs - 1})")
        c = coh[:, output]
    else:
        c = np.min(coh, axis=1)
    above = np.nan_to_num(c, nan=0.0) > threshold
    ranges = [
        (float(fr.freq_hz[a]), float(fr.freq_hz[b - 1]))
        for a, b in _runs(above)
        if b - a >= max(1, min_points)
    ]
    if not ranges:
        finite = np.isfinite(c)
        if np.any(finite):
            k = int(np.nanargmax(c))
            best = f"the largest coherence is {c[k]:.3f} at {fr.freq_hz[k]:g} Hz"
        else:
            best = "the coherence is undefined everywhere"
        raise EstimationError(
            f"no coherent band: coherence never exceeds {threshold:g} over {min_points} or more "
            f"consecutive frequencies; {best}",
            hint="increase the excitation level or record length, or check the sensor channels",
        )
    return ranges


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` index pairs of the runs of True in a 1-D boolean mask."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    return list(zip(starts.tolist(), stops.tolist(), strict=True))
