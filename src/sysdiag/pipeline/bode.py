"""``bode`` as a pure function of files and config: a model's frequency response, optionally a
non-parametric estimate from data, the frf artifact(s), the plots and a summary.

Outputs of one run (all written atomically and together: a failure leaves none of them):

* ``FRF.csv`` -- the model's response on the ``bode`` grid with its confidence band
  (frf artifact, ``role: model``);
* ``FRF_data.csv`` (with ``--data``) -- the estimate from the datasets on its own frequencies
  (the Welch bins for h1/h2/hv, the FFT bins for etfe, the model grid for spa, the excited bins
  for periodic), with coherence and random-error band (frf artifact, ``role: data``). Each
  file names the other in its ``companion`` header field;
* the Bode plot(s) in the ``--plot`` folder (created when they are written): ``bode.png``
  (or ``.svg``) for one channel pair, one file ``bode_<output>-<input>.png`` per pair otherwise.

Per channel pair the summary reports the model's peak (refined between grid points by bounded
minimisation on the model itself), its DC gain (the response at 0 Hz), its modes (complex pole
pairs ``z``, ``s = ln(z) / ts``, ``fn = |s| / 2 pi``, ``zeta = -Re(s) / |s|``) and band method;
for the data estimate its peak where one is resolved (:func:`sysdiag.frequency.peaks.data_peak`;
otherwise ``peak_note`` says why, and a warning), the coherent bands of the pair's output
(multiple coherence above ``bode.coherence_threshold`` over at least
``bode.coherence_min_points`` consecutive frequencies), its band method, resolution, segment
length or lag (``setting_from``: given, record or modes) and per mode the predicted leakage
bias of its peak (:mod:`sysdiag.frequency.resolution`). The model's modes between the frequency
of one record and Nyquist set the default segment length or lag; a mode whose peak the
estimate smooths down by more than ``PEAK_BIAS_WARN_DB`` is a warning.
"""

from __future__ import annotations

import os
import re
from functools import partial
from pathlib import Path

import numpy as np

from sysdiag.artifacts.atomic import (
    check_output_path,
    check_plot_folder,
    write_all,
)
from sysdiag.artifacts.dataset import read_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.model_io import read_model
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.data import IOData, check_channels, format_ts_pair, same_ts
from sysdiag.errors import ConfigError, EstimationError, OutputPathError
from sysdiag.frequency import (
    FrequencyResponse,
    coherent_band,
    frequency_grid,
    model_frequency_response,
    periodic_estimate,
    spectral_estimate,
)
from sysdiag.frequency.config import BodeConfig
from sysdiag.frequency.peaks import data_peak, model_dc_gain, model_modes, model_peak
from sysdiag.frequency.resolution import PEAK_BIAS_WARN_DB, mode_resolution
from sysdiag.model.types import Model
from sysdiag.plotting.common import FORMATS as PLOT_FORMATS

#: File name (without suffix) of the Bode plot in the ``--plot`` folder; a MIMO model gets
#: ``<stem>_<output>-<input>`` per channel pair.
PLOT_STEM = "bode"
DATA_SUFFIX = "_data"


def check_dataset(model: Model, data, path) -> list[str]:
    """Refuse a dataset whose channels differ from the model's; warn on another sample time.

    The sample times are compared with :func:`sysdiag.data.same_ts`; a dataset at another rate
    is still estimated (on its own frequencies), so it is a warning, not an error.
    """
    have, want = (data.inputs, data.outputs), (model.inputs, model.outputs)
    check_channels(have, want, path, "the model's")
    if not same_ts(data.ts, model.ts):
        mine, theirs = format_ts_pair(data.ts, model.ts)
        return [f"{path}: sample time {mine} s differs from the model's {theirs} s"]
    return []


def open_datasets(paths) -> list:
    """The datasets in memory (:class:`IOData`), or every one as a
    :class:`~sysdiag.artifacts.stream.RecordStream` when one of them is long
    (:func:`~sysdiag.artifacts.stream.is_long`): their estimate is then accumulated block by
    block (:mod:`sysdiag.frequency.streamed`)."""
    from sysdiag.artifacts.stream import RecordStream, is_long

    if any(is_long(p) for p in paths):
        from sysdiag.frequency.streamed import SPECTRA_BLOCK_SAMPLES

        return [RecordStream(p, SPECTRA_BLOCK_SAMPLES) for p in paths]
    return [read_dataset(p) for p in paths]


def data_estimate(
    datas: list, bcfg: BodeConfig, grid: np.ndarray, bandwidths_hz=()
) -> FrequencyResponse:
    """The configured non-parametric estimate from the datasets (averaged together); the
    default segment length or lag resolves the half-power bandwidths ``bandwidths_hz``.
    Records opened as streams (:func:`open_datasets`) get the streamed Welch estimate."""
    if datas and not isinstance(datas[0], IOData):
        from sysdiag.frequency.streamed import streamed_spectral_estimate

        return streamed_spectral_estimate(
            datas,
            method=bcfg.method,
            window=bcfg.window,
            nperseg=bcfg.nperseg,
            noverlap=bcfg.noverlap,
            confidence=bcfg.confidence,
            bandwidths_hz=bandwidths_hz,
        )
    if bcfg.method == "impact":
        from sysdiag.frequency.impact import impact_response

        if len(datas) != 1:
            raise ConfigError(
                f"the impact method reads the hits of one dataset, got {len(datas)}",
                hint="give one --data with all the hits",
            )
        return impact_response(datas[0], bcfg.impact, bcfg.impact_estimator)[0]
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
        bandwidths_hz=bandwidths_hz,
    )


def model_mode_list(model: Model) -> list[tuple[float, float]]:
    """``(fn_hz, zeta)`` of the modes of every channel pair, each once, by frequency."""
    modes = {
        (round(m.fn_hz, 12), round(m.zeta, 12))
        for i in range(model.n_outputs)
        for j in range(model.n_inputs)
        for m in model_modes(model, i, j)
    }
    return sorted(modes)


def resolution_warnings(dfr: FrequencyResponse, modes) -> list[str]:
    """A warning per mode whose peak the estimate smooths down by more than
    :data:`PEAK_BIAS_WARN_DB` (:func:`sysdiag.frequency.resolution.mode_resolution`)."""
    setting = {"spa": "bode.lag", "etfe": "bode.smoothing"}.get(dfr.method, "bode.nperseg")
    if dfr.info.get("setting_from") == "given":
        fix = f"leave {setting} to its default (chosen from the modes) or record longer"
    else:
        fix = "record longer or average more records"
    res = dfr.info.get("resolution_hz")
    out = []
    for r in mode_resolution(dfr.method, dfr.info, dfr.ts, dfr.freq_hz, modes):
        bias = r["peak_bias_db"]
        if bias is None or abs(bias) <= PEAK_BIAS_WARN_DB:
            continue
        out.append(
            f"the {dfr.method} estimate's resolution ({res:.3g} Hz) is too coarse for the mode at "
            f"{r['fn_hz']:.4g} Hz (half-power bandwidth {r['half_power_bandwidth_hz']:.3g} Hz): "
            f"its peak is smoothed down by about {-bias:.1f} dB; {fix}"
        )
    return out


def plot_paths(plot_dir, model: Model, fmt: str = "png") -> list[tuple[int, int, Path]]:
    """Where the Bode plots of ``model`` go in the folder ``plot_dir``.

    Parameters
    ----------
    plot_dir : path-like
        The ``--plot`` folder.
    model : Model
        The model; one plot per channel pair.
    fmt : str
        File format, one of :data:`PLOT_FORMATS`; also the file suffix.

    Returns
    -------
    list of (int, int, Path)
        ``(output index, input index, path)``: ``bode.<fmt>`` for one channel pair,
        ``bode_<output>-<input>.<fmt>`` per pair otherwise.

    Raises
    ------
    OutputPathError
        If ``fmt`` is not a plot format.
    """
    _check_plot_format(fmt)
    folder = Path(plot_dir)
    if model.n_inputs == 1 and model.n_outputs == 1:
        return [(0, 0, folder / f"{PLOT_STEM}.{fmt}")]
    out = []
    for i, oc in enumerate(model.outputs):
        for j, ic in enumerate(model.inputs):
            tag = re.sub(r"[^A-Za-z0-9_.-]+", "_", f"{oc.name}-{ic.name}")
            out.append((i, j, folder / f"{PLOT_STEM}_{tag}.{fmt}"))
    return out


def _check_plot_format(fmt: str) -> None:
    if fmt not in PLOT_FORMATS:
        formats = ", ".join(PLOT_FORMATS)
        raise OutputPathError(f"plot format '{fmt}': a plot is written as {formats}")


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
    dc_gain, dc_db = model_dc_gain(model, i, j)
    peak_f, peak_db = model_peak(model, fr, i, j)
    oc, ic = model.outputs[i], model.inputs[j]
    summary = {
        "output": oc.name,
        "input": ic.name,
        "unit": f"{oc.unit or '-'}/{ic.unit or '-'}",
        "columns": f"{fr.outputs[i]}/{fr.inputs[j]}",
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
        has_coherence = dfr.coherence is not None or dfr.multiple_coherence is not None
        f_d, db_d, note = data_peak(dfr, i, j, bands if has_coherence else None)
        modes = [(m.fn_hz, m.zeta) for m in model_modes(model, i, j)]
        summary["data"] = {
            "method": dfr.method,
            "peak_hz": f_d,
            "peak_db": db_d,
            "peak_note": note,
            "coherent_bands": bands,
            "no_coherent_band": reason,
            "band_method": dfr.band_method or "none",
            "confidence": dfr.confidence,
            "n_averages": dfr.n_averages,
            "resolution_hz": dfr.info.get("resolution_hz"),
            "nperseg": dfr.info.get("nperseg"),
            "lag": dfr.info.get("lag"),
            "setting_from": dfr.info.get("setting_from"),
            "modes": mode_resolution(dfr.method, dfr.info, dfr.ts, dfr.freq_hz, modes),
        }
    return summary


def _checked_outputs(out_path, data_given: bool, plot_dir, plot_format: str) -> None:
    from sysdiag.pipeline.impact import check_frf_output

    check_frf_output(out_path)
    if data_given:
        check_output_path(data_path_for(out_path))
    if plot_dir is not None:
        check_plot_folder(plot_dir)
        _check_plot_format(plot_format)


def _checked_plots(plot_dir, plot_format: str, model: Model) -> list[tuple[int, int, Path]]:
    """The plots to write; in a folder that exists already, none of them may be a folder."""
    if plot_dir is None:
        return []
    plots = plot_paths(plot_dir, model, plot_format)
    if Path(plot_dir).is_dir():
        for _, _, path in plots:
            check_output_path(path)
    return plots


def run_bode(
    cfg: SysdiagConfig,
    model_path: str | os.PathLike,
    out_path: str | os.PathLike,
    data_paths: list[str | os.PathLike] | tuple = (),
    plot_dir: str | os.PathLike | None = None,
    plot_format: str = "png",
    require_coherence: bool = False,
    form: str | None = None,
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
    plot_dir : path-like, optional
        Folder for the Bode plots (:func:`plot_paths`), created when they are written.
    plot_format : str
        File format of the plots, one of :data:`PLOT_FORMATS`.
    require_coherence : bool
        Raise instead of warning when a pair's output has no coherent band.
    form : str, optional
        Receptance, mobility or accelerance for the files and plots
        (:func:`sysdiag.frequency.forms.convert_form`); the summary stays in the model's form.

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
    _checked_outputs(out_path, bool(data_paths), plot_dir, plot_format)
    model, _ = read_model(model_path)
    plots = _checked_plots(plot_dir, plot_format, model)
    warnings: list[str] = []
    datas = open_datasets(data_paths)
    for p, d in zip(data_paths, datas, strict=True):
        warnings += check_dataset(model, d, p)
    grid = frequency_grid(model.ts, bcfg.n_points, bcfg.scale, bcfg.f_min, bcfg.f_max)
    band = None if bcfg.band == "none" else bcfg.band
    fr = model_frequency_response(model, grid, band, bcfg.n_mc, bcfg.seed, bcfg.confidence)
    modes = model_mode_list(model)
    dfr = None
    if datas:
        # Modes between the frequency of one whole record and Nyquist set the default resolution.
        ts_d = min(d.ts for d in datas)
        f_lo = 1.0 / (min(d.n_samples for d in datas) * ts_d)
        bw = [2 * zeta * fn for fn, zeta in modes if f_lo <= fn <= 0.5 / ts_d]
        dfr = data_estimate(datas, bcfg, grid, bw)
        # Simulated datasets hold their input (ZOH); extract-params reads the frf by it.
        dfr.info["zoh_inputs"] = all("simulation" in d.meta for d in datas)
        warnings += resolution_warnings(dfr, modes)
    pairs: dict[str, dict] = {}
    bands_of: dict[int, list] = {}
    for i in range(model.n_outputs):
        bands, reason = _bands(dfr, bcfg, i)
        bands_of[i] = bands
        if reason is not None:
            if require_coherence:
                raise EstimationError(f"output {model.outputs[i].name}: {reason}")
            warnings.append(f"output {model.outputs[i].name}: {reason}")
        for j in range(model.n_inputs):
            key = model.pair_name(i, j)
            pairs[key] = _pair_summary(model, fr, dfr, i, j, bands, reason)
            note = pairs[key].get("data", {}).get("peak_note")
            if note is not None and reason is None:
                warnings.append(f"{key}: {note}")
    inputs = [model_path, *data_paths]
    envelope = make_envelope("frf", inputs, {"bode": dump_section(bcfg)}, seed=bcfg.seed)
    files = _write_outputs(
        out_path, *_in_form(form, fr, dfr), envelope, plots, model, bands_of, bcfg
    )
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


def _in_form(form, fr, dfr):
    """The model's and the data's responses in ``form`` (unchanged for None)."""
    if form is None:
        return fr, dfr
    from sysdiag.frequency.forms import convert_form

    return convert_form(fr, form), None if dfr is None else convert_form(dfr, form)


def _write_outputs(out_path, fr, dfr, envelope, plots, model, bands_of, bcfg) -> dict:
    """Write the frf artifact(s) and the plots, all of them or none (:func:`write_all`)."""
    data_path = data_path_for(out_path) if dfr is not None else None
    outputs = [(out_path, _frf_writer(fr, envelope, out_path, "model", _name(data_path)))]
    if dfr is not None:
        outputs.append((data_path, _frf_writer(dfr, envelope, data_path, "data", _name(out_path))))
    for i, j, path in plots:
        fmt = path.suffix.removeprefix(".")
        render = partial(
            _render, fmt=fmt, fr=fr, dfr=dfr, model=model, i=i, j=j, bands_of=bands_of, bcfg=bcfg
        )
        outputs.append((path, render))
    plot_folder = plots[0][2].parent if plots else None
    write_all(outputs, folder=plot_folder)
    return {
        "frf": Path(out_path).as_posix(),
        "frf_data": None if data_path is None else data_path.as_posix(),
        "plots": [p.as_posix() for _, _, p in plots],
    }


def _frf_writer(fr, envelope, path, role, companion):
    """A frf CSV written piece by piece (a long record's estimate is never one string); UFF
    as :func:`sysdiag.pipeline.impact.frf_writer` writes it."""
    from sysdiag.artifacts.frf_io import frf_csv_writer
    from sysdiag.artifacts.uff_io import is_uff_path
    from sysdiag.pipeline.impact import frf_writer

    if is_uff_path(path):
        return frf_writer(fr, envelope, path, role, companion)
    return frf_csv_writer(fr, envelope, role, companion)


def _render(tmp, fmt, fr, dfr, model, i, j, bands_of, bcfg) -> None:
    from sysdiag.plotting.bode import bode_figure
    from sysdiag.plotting.common import save_figure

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
