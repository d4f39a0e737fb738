"""``identify`` as a pure function of files and config: read datasets, fit, write the model."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from sysdiag.artifacts.atomic import (
    JSON_SUFFIXES,
    MAT_SUFFIXES,
    check_output_file,
    check_output_path,
)
from sysdiag.artifacts.dataset import read_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.model_io import export_mat, write_model
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.errors import EstimationError


def __getattr__(name: str):
    # DEFAULT_GRID on first use: the estimators (and scipy.signal) load only when a fit needs them
    if name == "DEFAULT_GRID":
        from sysdiag.identify.order import CLI_ARX_GRID

        return CLI_ARX_GRID
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def run_identify(
    cfg: SysdiagConfig,
    data_paths: list[str | os.PathLike],
    out_path: str | os.PathLike,
    config_path: str | os.PathLike | None = None,
    export_path: str | os.PathLike | None = None,
    trajectory_path: str | os.PathLike | None = None,
    threads: int = 1,
    grid: bool = False,
    estimate_delays: bool = False,
    progress: Callable | None = None,
) -> dict:
    """Identify the configured model from the datasets and write the model artifact.

    Parameters
    ----------
    cfg : SysdiagConfig
        Validated config; its ``identify`` section is used.
    data_paths : list of path-like
        Dataset artifacts (several = multi-experiment).
    out_path : path-like
        Model artifact (.json).
    config_path : path-like, optional
        Recorded in the envelope.
    export_path : path-like, optional
        Also write a MATLAB .mat export.
    trajectory_path : path-like, optional
        Recursive estimation: write the parameter trajectory as a dataset.
    threads : int
        BLAS threads of the estimation (every structure, PEM included); recorded as
        ``model.info["blas_threads"]``.
    grid : bool
        Search orders (``identify.grid``, defaulting to
        :func:`sysdiag.identify.order.default_grid` of the structure; with the automatic
        structure, the ARX search ``DEFAULT_GRID`` as before the automatic mode existed).
    estimate_delays : bool
        Estimate each input's delay from the impulse response first and use it as ``nk``.
    progress : callable, optional
        ``progress(done, total)``.

    Returns
    -------
    dict
        ``model``, ``summary`` (JSON-ready), ``grid`` rows, ``warnings``.

    Raises
    ------
    EstimationError
        The estimator failed, or a PEM estimate stopped without converging and
        ``identify.allow_unconverged`` is false (exit 3; no file is written).
    """
    check_output_file(out_path, JSON_SUFFIXES, "a model")
    if export_path is not None:
        check_output_file(export_path, MAT_SUFFIXES, "the MATLAB export")
    if trajectory_path is not None:
        check_output_path(trajectory_path)
    icfg = cfg.identify
    if grid and icfg.structure == "auto":
        icfg = icfg.model_copy(update={"structure": "arx"})
    if grid and icfg.grid is None:
        from sysdiag.identify.order import default_grid

        icfg = icfg.model_copy(update={"grid": default_grid(icfg.structure)})
    threads = max(1, int(threads))
    from sysdiag.artifacts.frf_table import frf_kind

    if any(frf_kind(p) is not None for p in data_paths):
        result, delays = _fit_frf(cfg, icfg, data_paths), None
    else:
        result, delays, icfg = _fit_records(icfg, data_paths, estimate_delays, progress, threads)
    model = result.model
    _check_converged(model, icfg.allow_unconverged)
    model.info["blas_threads"] = threads  # what every structure's estimator ran with
    if delays is not None:
        model.info["estimated_delays"] = delays
    section = {"system": dump_section(cfg.system), "identify": dump_section(icfg)}
    return _write_all(
        model, result, section, config_path, data_paths, out_path, export_path, trajectory_path
    )


def _fit_records(icfg, data_paths, estimate_delays, progress, threads):
    from sysdiag.artifacts.stream import LONG_RECORD_SAMPLES, RecordStream, is_long

    if any(is_long(p) for p in data_paths):  # long records: streamed when the structure can
        from sysdiag.identify.streamed import BLOCK_SAMPLES, fit_streamed, route

        streams = [RecordStream(p, BLOCK_SAMPLES) for p in data_paths]
        total = sum(s.n_samples for s in streams)
        how = route(icfg, len(streams[0].inputs), total, LONG_RECORD_SAMPLES, estimate_delays)
        if how == "stream":
            return fit_streamed(streams, icfg, progress=progress, threads=threads), None, icfg
    from sysdiag.identify.registry import fit

    datas = [read_dataset(p) for p in data_paths]
    delays = None
    if estimate_delays:
        from sysdiag.identify.order import estimate_delay

        delays = [estimate_delay(datas, input=j) for j in range(datas[0].u.shape[1])]
        icfg = icfg.model_copy(update={"nk": delays[0] if len(delays) == 1 else delays})
    return fit(datas, icfg, progress=progress, threads=threads), delays, icfg


def _fit_frf(cfg, icfg, data_paths):
    """A model fitted to a frequency response (frf CSV, UFF58 or a plain table)."""
    from sysdiag.artifacts.frf_table import read_any_frf
    from sysdiag.errors import InputDataError
    from sysdiag.identify.frf_fit import fit_frf
    from sysdiag.identify.registry import FitResult

    if len(data_paths) != 1:
        raise InputDataError(
            f"identify fits one frequency response at a time, got {len(data_paths)} files"
        )
    system = cfg.system
    names = None
    if len(system.inputs) == 1 and len(system.outputs) == 1:
        names = (
            [system.inputs[0].to_channel("input").column],
            [system.outputs[0].to_channel("output").column],
        )
    fr = read_any_frf(data_paths[0], *(names or (None, None)))
    inputs = _channels(fr.inputs, system.inputs, "input")
    outputs = _channels(fr.outputs, system.outputs, "output")
    model = fit_frf(fr, icfg, inputs, outputs, ts=fr.ts or system.ts)
    model.preprocessing = {"steps": []}
    model.info["source"] = "frf"
    return FitResult(model)


def _channels(columns, specs, role):
    from sysdiag.data import Channel

    by_column = {s.to_channel(role).column: s.to_channel(role) for s in specs}
    if len(specs) == len(columns) and not all(c in by_column for c in columns):
        return [s.to_channel(role) for s in specs]
    return [by_column.get(c, Channel(c, "", "other", role)) for c in columns]


def _write_all(
    model, result, section, config_path, data_paths, out_path, export_path, trajectory_path
) -> dict:
    inputs = [config_path, *data_paths]
    envelope = make_envelope("model", inputs, section)
    written: list = []
    try:  # the model, its export and its trajectory: all of them or none
        write_model(out_path, model, envelope)
        written.append(out_path)
        if export_path is not None:
            export_mat(export_path, model, envelope)
            written.append(export_path)
        if trajectory_path is not None and result.trajectory is not None:
            _write_trajectory(trajectory_path, result.trajectory, model, inputs, section)
    except BaseException:
        for path in written:
            Path(path).unlink(missing_ok=True)
        raise
    warnings = list(model.info.get("warnings", []))
    summary = {"path": Path(out_path).as_posix(), **model.to_dict()}
    if result.grid is not None:
        summary["grid"] = result.grid
    return {"model": model, "summary": summary, "grid": result.grid, "warnings": warnings}


def _check_converged(model, allow: bool) -> None:
    """Exit 3 for an iterative estimate that stopped without converging, unless allowed.

    Closed-form estimators (ARX, IV, subspace, recursive) have nothing to converge. With
    ``allow`` the model is kept and ``info["allowed_unconverged"]`` says so.
    """
    if model.info.get("converged", True):
        return
    if allow:
        model.info["allowed_unconverged"] = True
        return
    fits = model.fit.get("fit_percent") or []
    per = model.info.get("per_output") or [model.info]
    where = "; ".join(
        f"output {model.outputs[i].name}: {p.get('stop_reason')}, "
        f"{p.get('iterations')} iteration(s)"
        + (f", fit {fits[i]:.1f} %" if i < len(fits) and fits[i] is not None else "")
        for i, p in enumerate(per)
        if not p.get("converged", True)
    )
    raise EstimationError(
        f"{str(model.info.get('method', model.structure)).upper()} did not converge ({where})",
        hint="raise identify.max_iter, try another identify.init or lower orders; "
        "--allow-unconverged keeps the estimate",
    )


def _write_trajectory(path, trajectory, model, inputs, section) -> None:
    import numpy as np

    from sysdiag.artifacts.dataset import write_dataset
    from sysdiag.data import Channel, IOData

    t, columns = trajectory.to_arrays()
    names = list(columns)
    values = np.column_stack([columns[n] for n in names]) if names else np.zeros((len(t), 0))
    outputs = [Channel(n, "", "other", "output") for n in names]
    ts = float(t[1] - t[0]) if len(t) > 1 else model.ts
    data = IOData(
        np.zeros((len(t), 0)),
        values,
        ts,
        [],
        outputs,
        float(t[0]) if len(t) else 0.0,
        {"trajectory_of": model.structure},
    )
    write_dataset(path, data, make_envelope("dataset", inputs, section))
