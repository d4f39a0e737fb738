"""``bode`` as a pure function of files and config: a model's frequency response, optionally a
non-parametric estimate from data, the frf artifact(s), the plots and a summary.

Outputs of one run (all written atomically and together: a failure leaves none of them):

* ``FRF.csv`` -- the model's response on the ``bode`` grid with its confidence band
  (frf artifact, ``role: model``);
* ``FRF_data.csv`` (with ``--data``) -- the estimate from the datasets on its own frequencies
  (the Welch bins for h1/h2/hv, the FFT bins for etfe, the model grid for spa, the excited bins
  for periodic), with coherence and random-error band (frf artifact, ``role: data``). Each
  file names the other in its ``companion`` header field;
* the Bode plot(s): the given file for one channel pair, one file per pair otherwise, named
  ``<stem>_<output>-<input><suffix>``.

Per channel pair the summary reports the model's peak (refined between grid points by bounded
minimisation on the model itself), its DC gain (the response at 0 Hz), its modes (complex pole
pairs ``z``, ``s = ln(z) / ts``, ``fn = |s| / 2 pi``, ``zeta = -Re(s) / |s|``) and band method;
for the data estimate its peak (over the coherent bands when there are any), the coherent bands
of the pair's output (multiple coherence above ``bode.coherence_threshold`` over at least
``bode.coherence_min_points`` consecutive frequencies) and its band method.
"""

from __future__ import annotations

import contextlib
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sysdiag.artifacts.atomic import atomic_output, check_output_path
from sysdiag.artifacts.dataset import read_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.frf_io import format_frf_csv
from sysdiag.artifacts.model_io import read_model
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.data import IOData
from sysdiag.errors import ConfigError, EstimationError, InputDataError, OutputPathError
from sysdiag.frequency import (
    FrequencyResponse,
    coherent_band,
    frequency_grid,
    model_frequency_response,
    periodic_estimate,
    spectral_estimate,
)
from sysdiag.frequency.config import BodeConfig
from sysdiag.model.types import Model

#: Relative tolerance of the refined model peak frequency.
PEAK_XTOL = 1e-10
#: A pole ``z`` belongs to a complex pair when ``Im z`` exceeds this (relative to ``|z|``).
COMPLEX_POLE_TOL = 1e-9
#: Relative tolerance on equal sample times of the model and a dataset.
TS_RTOL = 1e-9
PLOT_SUFFIXES = {".png": "png", ".svg": "svg"}
DATA_SUFFIX = "_data"


@dataclass(frozen=True)
class Mode:
    """A mode of the model: a complex pole pair.

    Parameters
    ----------
    fn_hz : float
        Natural frequency ``|s| / (2 pi)``.
    zeta : float
        Damping ratio ``-Re(s) / |s|``.
    pole : complex
        The discrete pole ``z`` with positive imaginary part.
    """

    fn_hz: float
    zeta: float
    pole: complex

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"fn_hz": self.fn_hz, "zeta": self.zeta, "pole": [self.pole.real, self.pole.imag]}


def model_modes(model: Model, i: int, j: int) -> list[Mode]:
    """The modes of channel pair ``(i, j)`` from :meth:`Model.poles_zeros`, by frequency."""
    key = f"{model.outputs[i].name}/{model.inputs[j].name}"
    poles = [complex(re_, im) for re_, im in model.poles_zeros()[key]["poles"]]
    modes = []
    for z in poles:
        if z.imag <= COMPLEX_POLE_TOL * abs(z):
            continue
        s = np.log(z) / model.ts
        modes.append(Mode(float(abs(s) / (2 * np.pi)), float(-s.real / abs(s)), z))
    return sorted(modes, key=lambda m: m.fn_hz)


def _response_at(model: Model, freq_hz) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return model_frequency_response(model, np.atleast_1d(freq_hz), band=None).response


def model_peak(model: Model, fr: FrequencyResponse, i: int, j: int) -> tuple[float, float]:
    """``(f_hz, mag_db)`` of the largest magnitude of pair ``(i, j)``, refined on the model."""
    from scipy.optimize import minimize_scalar

    mag = np.abs(fr.response[:, i, j])
    if not np.any(np.isfinite(mag)):
        return float("nan"), float("nan")
    k = int(np.nanargmax(mag))
    f = fr.freq_hz
    lo, hi = f[max(k - 1, 0)], f[min(k + 1, f.size - 1)]
    best_f, best = float(f[k]), float(mag[k])
    if hi > lo:
        res = minimize_scalar(
            lambda x: -abs(_response_at(model, x)[0, i, j]),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": PEAK_XTOL * hi},
        )
        if np.isfinite(res.fun) and -res.fun > best:
            best_f, best = float(res.x), float(-res.fun)
    return best_f, float(20 * np.log10(best)) if best > 0 else float("-inf")


def data_peak(fr: FrequencyResponse, i: int, j: int, bands) -> tuple[float, float]:
    """``(f_hz, mag_db)`` of the largest estimated magnitude, within the coherent bands if any."""
    mag = fr.magnitude_db()[:, i, j]
    mask = np.isfinite(mag)
    if bands:
        inside = np.zeros_like(mask)
        for lo, hi in bands:
            inside |= (fr.freq_hz >= lo) & (fr.freq_hz <= hi)
        if np.any(inside & mask):
            mask &= inside
    if not np.any(mask):
        return float("nan"), float("nan")
    k = int(np.flatnonzero(mask)[np.argmax(mag[mask])])
    return float(fr.freq_hz[k]), float(mag[k])


def check_channels(model: Model, data: IOData, path) -> list[str]:
    """Refuse a dataset whose channels differ from the model's; warn on another sample time."""
    m_in, m_out = [c.column for c in model.inputs], [c.column for c in model.outputs]
    d_in, d_out = [c.column for c in data.inputs], [c.column for c in data.outputs]
    if (m_in, m_out) != (d_in, d_out):
        raise InputDataError(
            f"{path}: channels (inputs {', '.join(d_in) or 'none'}; outputs "
            f"{', '.join(d_out) or 'none'}) do not match the model's (inputs "
            f"{', '.join(m_in) or 'none'}; outputs {', '.join(m_out) or 'none'})",
            hint="give datasets recorded on the model's channels",
        )
    if not np.isclose(data.ts, model.ts, rtol=TS_RTOL, atol=0.0):
        return [f"{path}: sample time {data.ts:g} s differs from the model's {model.ts:g} s"]
    return []


def data_estimate(datas: list[IOData], bcfg: BodeConfig, grid: np.ndarray) -> FrequencyResponse:
    """The configured non-parametric estimate from the datasets (averaged together)."""
    if bcfg.method == "periodic":
        if bcfg.period_samples is None:
            raise ConfigError(
                "bode.period_samples: the periodic method needs the period length in samples",
                hint="give --period N or --set bode.period_samples=N",
            )
        if len(datas) != 1:
            raise ConfigError(
                f"the periodic method averages the periods of one dataset, got {len(datas)}",
                hint="give one --data, or use h1 to average several records",
            )
        return periodic_estimate(
            datas[0], bcfg.period_samples, bcfg.drop_periods, confidence=bcfg.confidence
        )
    nyq = 0.5 / min(d.ts for d in datas)
    return spectral_estimate(
        datas,
        method=bcfg.method,
        window=bcfg.window,
        nperseg=bcfg.nperseg,
        noverlap=bcfg.noverlap,
        smoothing=bcfg.smoothing,
        lag=bcfg.lag,
        freq_hz=grid[grid <= nyq] if bcfg.method == "spa" else None,
        confidence=bcfg.confidence,
    )


def plot_paths(plot_path, model: Model) -> list[tuple[int, int, Path]]:
    """``(i, j, path)`` of every plot: the given path for one pair, one file per pair else."""
    p = Path(plot_path)
    if p.suffix.lower() not in PLOT_SUFFIXES:
        raise OutputPathError(f"{p}: a plot is written as .png or .svg")
    if model.n_inputs == 1 and model.n_outputs == 1:
        return [(0, 0, p)]
    out = []
    for i, oc in enumerate(model.outputs):
        for j, ic in enumerate(model.inputs):
            tag = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{oc.name}-{ic.name}")
            out.append((i, j, p.with_name(f"{p.stem}_{tag}{p.suffix}")))
    return out


def data_path_for(out_path) -> Path:
    """``FRF.csv`` -> ``FRF_data.csv``: where the data estimate is written."""
    p = Path(out_path)
    return p.with_name(f"{p.stem}{DATA_SUFFIX}{p.suffix}")


def _bands(fr: FrequencyResponse | None, bcfg: BodeConfig, i: int) -> tuple[list, str | None]:
    if fr is None:
        return [], None
    try:
        bands = coherent_band(fr, bcfg.coherence_threshold, i, bcfg.coherence_min_points)
        return [list(b) for b in bands], None
    except EstimationError as exc:
        return [], exc.one_line()


def _pair_summary(model, fr, dfr, i, j, bands, reason) -> dict:
    # At z = 1 the response of a real-coefficient model is real: the DC gain keeps its sign.
    dc = complex(_response_at(model, 0.0)[0, i, j])
    dc_gain = dc.real
    peak_f, peak_db = model_peak(model, fr, i, j)
    with np.errstate(divide="ignore"):
        dc_db = float(20 * np.log10(abs(dc))) if np.isfinite(dc) else float("inf")
    summary = {
        "output": fr.outputs[i],
        "input": fr.inputs[j],
        "model": {
            "peak_hz": peak_f,
            "peak_db": peak_db,
            "dc_gain": dc_gain,
            "dc_gain_db": dc_db,
            "band_method": fr.band_method or "none",
            "confidence": fr.confidence,
            "modes": [m.to_dict() for m in model_modes(model, i, j)],
        },
    }
    if dfr is not None:
        f_d, db_d = data_peak(dfr, i, j, bands)
        summary["data"] = {
            "method": dfr.method,
            "peak_hz": f_d,
            "peak_db": db_d,
            "coherent_bands": bands,
            "no_coherent_band": reason,
            "band_method": dfr.band_method or "none",
            "confidence": dfr.confidence,
            "n_averages": dfr.n_averages,
            "resolution_hz": dfr.info.get("resolution_hz"),
        }
    return summary


def _checked_outputs(out_path, data_given: bool, plot_path) -> None:
    check_output_path(out_path)
    if Path(out_path).suffix.lower() != ".csv":
        raise OutputPathError(f"{out_path}: a frequency response is written as .csv")
    if data_given:
        check_output_path(data_path_for(out_path))
    if plot_path is not None:
        check_output_path(plot_path)
        if Path(plot_path).suffix.lower() not in PLOT_SUFFIXES:
            raise OutputPathError(f"{plot_path}: a plot is written as .png or .svg")


def run_bode(
    cfg: SysdiagConfig,
    model_path: str | os.PathLike,
    out_path: str | os.PathLike,
    data_paths: list[str | os.PathLike] | tuple = (),
    plot_path: str | os.PathLike | None = None,
    require_coherence: bool = False,
) -> dict:
    """Compute the model's (and the data's) frequency response and write the artifacts.

    Parameters
    ----------
    cfg : SysdiagConfig
        Validated config; its ``bode`` section is used.
    model_path : path-like
        Model artifact (.json).
    out_path : path-like
        frf artifact of the model (.csv); the data estimate goes to :func:`data_path_for`.
    data_paths : list of path-like, optional
        Dataset artifacts with the model's channels, averaged into one estimate.
    plot_path : path-like, optional
        Bode plot (.png or .svg); one file per channel pair for several pairs
        (:func:`plot_paths`).
    require_coherence : bool
        Raise instead of warning when a pair's output has no coherent band.

    Returns
    -------
    dict
        ``model``, ``model_fr``, ``data_fr`` (or None), ``summary`` (JSON-ready: ``pairs`` keyed
        by ``"output/input"`` column names, ``files``, ``grid``), ``warnings``.

    Raises
    ------
    InputDataError
        Not a model, not a dataset, channels that differ from the model's (exit 2).
    OutputPathError, ConfigError
        Unwritable outputs, bad settings (exit 2).
    EstimationError
        No coherent band with ``require_coherence``, or a failed estimate (exit 3).
    """
    bcfg = cfg.bode
    _checked_outputs(out_path, bool(data_paths), plot_path)
    model, _ = read_model(model_path)
    plots = plot_paths(plot_path, model) if plot_path is not None else []
    for _, _, p in plots:
        check_output_path(p)
    warnings: list[str] = []
    datas = [read_dataset(p) for p in data_paths]
    for p, d in zip(data_paths, datas, strict=True):
        warnings += check_channels(model, d, p)
    grid = frequency_grid(model.ts, bcfg.n_points, bcfg.scale, bcfg.f_min, bcfg.f_max)
    band = None if bcfg.band == "none" else bcfg.band
    fr = model_frequency_response(model, grid, band, bcfg.n_mc, bcfg.seed, bcfg.confidence)
    dfr = data_estimate(datas, bcfg, grid) if datas else None
    pairs: dict[str, dict] = {}
    bands_of: dict[int, list] = {}
    for i in range(model.n_outputs):
        bands, reason = _bands(dfr, bcfg, i)
        bands_of[i] = bands
        if reason is not None:
            if require_coherence:
                raise EstimationError(f"output {fr.outputs[i]}: {reason}")
            warnings.append(f"output {fr.outputs[i]}: {reason}")
        for j in range(model.n_inputs):
            key = f"{fr.outputs[i]}/{fr.inputs[j]}"
            pairs[key] = _pair_summary(model, fr, dfr, i, j, bands, reason)
    inputs = [model_path, *data_paths]
    envelope = make_envelope("frf", inputs, {"bode": dump_section(bcfg)}, seed=bcfg.seed)
    files = _write_outputs(out_path, fr, dfr, envelope, plots, model, bands_of, bcfg)
    summary = {
        "model": Path(model_path).as_posix(),
        "structure": model.structure,
        "ts": model.ts,
        "data": [Path(p).as_posix() for p in data_paths],
        "grid": {
            "n_points": int(grid.size),
            "scale": bcfg.scale,
            "f_min_hz": float(grid[0]),
            "f_max_hz": float(grid[-1]),
        },
        "coherence_threshold": bcfg.coherence_threshold,
        "files": files,
        "pairs": pairs,
        "warnings": warnings,
    }
    return {
        "model": model,
        "model_fr": fr,
        "data_fr": dfr,
        "summary": summary,
        "warnings": warnings,
    }


def _write_outputs(out_path, fr, dfr, envelope, plots, model, bands_of, bcfg) -> dict:
    """Write every output to a temporary file first; rename them all only if all succeed."""
    data_path = data_path_for(out_path) if dfr is not None else None
    texts = [(Path(out_path), format_frf_csv(fr, envelope, "model", _name(data_path)))]
    if dfr is not None:
        texts.append((data_path, format_frf_csv(dfr, envelope, "data", _name(out_path))))
    with contextlib.ExitStack() as stack:
        for path, text in texts:
            tmp = stack.enter_context(atomic_output(path))
            with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
                fh.write(text)
        for i, j, path in plots:
            tmp = stack.enter_context(atomic_output(path))
            _render(tmp, PLOT_SUFFIXES[path.suffix.lower()], fr, dfr, model, i, j, bands_of, bcfg)
    return {
        "frf": Path(out_path).as_posix(),
        "frf_data": None if data_path is None else data_path.as_posix(),
        "plots": [p.as_posix() for _, _, p in plots],
    }


def _render(tmp, fmt, fr, dfr, model, i, j, bands_of, bcfg) -> None:
    from sysdiag.plotting.bode import bode_figure, save_figure

    oc, ic = model.outputs[i], model.inputs[j]
    fig = bode_figure(
        fr,
        i,
        j,
        data=dfr,
        modes=[(m.fn_hz, m.zeta) for m in model_modes(model, i, j)],
        coherent_bands=bands_of.get(i, []),
        threshold=bcfg.coherence_threshold if dfr is not None else None,
        output_channel=(oc.name, oc.unit),
        input_channel=(ic.name, ic.unit),
        xscale=bcfg.scale,
    )
    save_figure(fig, tmp, fmt)


def _name(path) -> str | None:
    return None if path is None else Path(path).name
