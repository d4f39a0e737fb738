"""``diagnose`` as a pure function of files and config: read, check, diagnose or calibrate, write.

Every input is read and checked (kinds, channels, sample times, record lengths, the baseline's
covariance) before anything is computed, and the outputs are written only once everything
succeeded, each atomically: a run that fails (exit 2 or 3) leaves no file behind. The plots are
written before the artifact, so the artifact's presence means the run completed.

A record of more than one diagnosis window (:func:`sysdiag.diagnosis.windowed.is_windowed`:
from 1.25 :data:`~sysdiag.diagnosis.windowed.WINDOW_SAMPLES` on) is not loaded: it is checked
in one streamed pass (every block, as a whole read checks the file) and diagnosed a window at a
time from the file through :class:`~sysdiag.artifacts.stream.RecordStream`, so the memory stays
that of one window. Calibration reads its healthy records whole.

Calibration (``calibrate=True``) writes a copy of the baseline model artifact with the
``diagnosis_calibration`` block in its ``info`` (see :mod:`sysdiag.diagnosis.calibration`) and
an envelope listing the baseline and the healthy records; diagnosing against that copy uses it.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from sysdiag.artifacts.atomic import (
    JSON_SUFFIXES,
    check_output_file,
    check_plot_folder,
    write_text_atomic,
)
from sysdiag.artifacts.dataset import read_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.jsonio import dumps
from sysdiag.artifacts.model_io import read_model, write_model
from sysdiag.artifacts.stream import RecordStream
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.diagnosis.config import DiagnoseConfig
from sysdiag.diagnosis.diagnose import check_baseline, check_compatible
from sysdiag.diagnosis.param_change import refit_config
from sysdiag.diagnosis.windowed import WINDOW_SAMPLES, diagnose_records, is_windowed, window_plan
from sysdiag.errors import UsageError


def _stem(path: str | os.PathLike, taken: set[str]) -> str:
    stem = Path(path).stem
    out, k = stem, 2
    while out in taken:
        out, k = f"{stem}_{k}", k + 1
    taken.add(out)
    return out


def _checked_outputs(out_path, plot_dir, calibrate: bool) -> None:
    kind = "a calibrated model" if calibrate else "a diagnosis"
    check_output_file(out_path, JSON_SUFFIXES, kind)
    if plot_dir is not None:
        check_plot_folder(plot_dir)


def _open_record(path, model, icfg, window: int = WINDOW_SAMPLES):
    """A record read whole, or, longer than one window, a checked :class:`RecordStream`."""
    stream = RecordStream(path, block_samples=window)  # the check pass holds one window
    if not is_windowed(stream.n_samples, window):
        data = read_dataset(path)
        check_compatible(model, data, icfg, Path(path).as_posix())
        return data
    first = window_plan(stream.n_samples, window)[0]
    check_compatible(model, stream.read(first.start, first.stop), icfg, Path(path).as_posix())
    for _ in stream.blocks():  # every block checked (values, time steps) before any work
        pass
    return stream


def run_diagnose(
    cfg: SysdiagConfig,
    baseline_path: str | os.PathLike,
    data_paths: list[str | os.PathLike],
    out_path: str | os.PathLike,
    config_path: str | os.PathLike | None = None,
    plot_dir: str | os.PathLike | None = None,
    calibrate: bool = False,
    progress: Callable | None = None,
) -> dict:
    """Diagnose datasets against a baseline model (or calibrate it) and write the artifact.

    Parameters
    ----------
    cfg : SysdiagConfig
        Validated config; its ``diagnose`` section is used.
    baseline_path : path-like
        Baseline model artifact (.json) with covariance.
    data_paths : list of path-like
        Datasets to diagnose (with ``calibrate``: healthy records).
    out_path : path-like
        Diagnosis artifact (.json); with ``calibrate``, the calibrated model (.json).
    config_path : path-like, optional
        Recorded in the envelope.
    plot_dir : path-like, optional
        Folder for the plots (created when missing; its parent must exist).
    calibrate : bool
        Calibrate instead of diagnosing.
    progress : callable, optional
        ``progress(done, total)`` in datasets.

    Returns
    -------
    dict
        ``diagnosis`` (the :class:`~sysdiag.diagnosis.types.Diagnosis`) or ``calibration``,
        ``summary`` (JSON-ready), ``paths`` written, ``warnings``.
    """
    if not data_paths:
        raise UsageError("no dataset given", hint="give the datasets to diagnose after --baseline")
    _checked_outputs(out_path, plot_dir, calibrate)
    dcfg: DiagnoseConfig = cfg.diagnose
    model, envelope = read_model(baseline_path)
    check_baseline(model, str(baseline_path))
    icfg = refit_config(model, envelope)
    inputs = [config_path, baseline_path, *data_paths]
    if calibrate:
        records = [(Path(p).as_posix(), read_dataset(p)) for p in data_paths]
        for name, data in records:
            check_compatible(model, data, icfg, name)
        return _calibrate(model, envelope, records, dcfg, cfg, out_path, inputs)
    records = [(Path(p).as_posix(), _open_record(p, model, icfg)) for p in data_paths]
    diag = diagnose_records(model, records, dcfg, envelope, WINDOW_SAMPLES)
    if progress is not None:
        progress(len(records), len(records))
    section = {"system": dump_section(cfg.system), "diagnose": dump_section(dcfg)}
    payload = {"envelope": make_envelope("diagnosis", inputs, section), **diag.to_dict()}
    paths: list[Path] = []
    if plot_dir is not None:
        from sysdiag.plotting.diagnosis import save_diagnosis_plots

        Path(plot_dir).mkdir(exist_ok=True)
        unit = model.outputs[0].unit if model.outputs else ""
        taken: set[str] = set()
        for (name, _), dd in zip(records, diag.datasets, strict=True):
            paths += save_diagnosis_plots(dd, plot_dir, _stem(name, taken), unit)
    write_text_atomic(out_path, dumps(payload))
    warnings = [
        f"{d.source}: the variance test is advisory until calibrated (see --calibrate)"
        for d in diag.datasets[:1]
        if "variance" in d.detectors and not d.detectors["variance"].votes
    ]
    summary = {"path": Path(out_path).as_posix(), **diag.to_dict()}
    return {"diagnosis": diag, "summary": summary, "paths": [Path(out_path), *paths],
            "warnings": warnings}  # fmt: skip


def _calibrate(model, envelope, records, dcfg, cfg, out_path, inputs) -> dict:
    from sysdiag.diagnosis.calibration import calibrate, calibrated_model

    block = calibrate(model, records, dcfg, envelope)
    block["baseline_envelope"] = envelope
    out = calibrated_model(model, block)
    section = dict(envelope.get("config") or {})
    section["diagnose"] = dump_section(dcfg)
    section.setdefault("system", dump_section(cfg.system))
    write_model(out_path, out, make_envelope("model", inputs, section))
    warnings = [
        f"{r['dataset']}: alarmed before calibration ({', '.join(r['alarms'])}); is it healthy?"
        for r in block["records"]
        if r["uncalibrated_verdict"] == "fault"
    ]
    summary = {"path": Path(out_path).as_posix(), "calibration": block}
    return {"calibration": block, "summary": summary, "paths": [Path(out_path)],
            "warnings": warnings}  # fmt: skip
