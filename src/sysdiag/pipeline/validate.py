"""``validate`` as a pure function of files and config: a model and datasets in, the validation
artifact (and plots) out.

* The estimation data: ``estimation_path`` when given; otherwise a DATA file whose samples are
  those the model was estimated from (the model records the sha256 of every estimation
  record's arrays, ``info.data_sha256``) is recognised as such and used in that role (its
  residuals for the residual tests, its fit reported but not counted as cross-validation).
  At least one dataset must remain for validation.
* The preprocessing the model records in its envelope (``identify.preprocess``: decimation,
  prefilter, trend) is applied to every dataset, and their levels are handled by
  ``validate.offsets`` (:func:`sysdiag.identify.preprocess.prepare_record`): by default the
  model's own offsets (the estimation data's means), or each record's own means (``record``,
  as MATLAB users do with ``detrend`` before ``compare``), or none. The artifact lists the
  preprocessing and the offsets applied.
* A dataset longer than :data:`~sysdiag.artifacts.stream.LONG_RECORD_SAMPLES` is not read into
  memory: it is validated in one pass over its blocks (:mod:`sysdiag.validation.streamed`),
  recognised as the estimation data by its streamed digest.
* The artifact: the envelope (kind ``validation``, the config, model and data files with their
  sha256, the resolved ``validate`` section) and :meth:`ValidationReport.to_dict`, as
  deterministic JSON written atomically. Plots (PNG) go to ``plot_dir``, written atomically.
"""

from __future__ import annotations

import os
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
from sysdiag.artifacts.model_io import read_model
from sysdiag.artifacts.stream import RecordStream, is_long
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.data import data_digest
from sysdiag.errors import InputDataError
from sysdiag.validation.streamed import BLOCK_SAMPLES, prepare_stream
from sysdiag.validation.validate import ValidationReport, validate

#: BLAS threads while validating: the linear algebra is on matrices of a few dozen rows, where
#: threads cost more than they give.
BLAS_THREADS = 1


def run_validate(
    cfg: SysdiagConfig,
    model_path: str | os.PathLike,
    data_paths: list[str | os.PathLike],
    out_path: str | os.PathLike,
    config_path: str | os.PathLike | None = None,
    estimation_path: str | os.PathLike | None = None,
    plot_dir: str | os.PathLike | None = None,
) -> dict:
    """Validate the model on the datasets and write the validation artifact.

    Parameters
    ----------
    cfg : SysdiagConfig
        Validated config; its ``validate`` section is used.
    model_path : path-like
        Model artifact.
    data_paths : list of path-like
        Dataset artifacts (validation records; the estimation record is recognised).
    out_path : path-like
        Validation artifact (.json).
    config_path : path-like, optional
        Recorded in the envelope.
    estimation_path : path-like, optional
        The estimation dataset.
    plot_dir : path-like, optional
        Folder for the PNG plots (created when its parent exists).

    Returns
    -------
    dict
        ``report`` (:class:`ValidationReport`), ``payload`` (the artifact's content), ``path``,
        ``plots`` (written files), ``names`` of the validation datasets.
    """
    out = check_output_file(out_path, JSON_SUFFIXES, "a validation artifact")
    plot_folder = _plot_folder(plot_dir) if plot_dir is not None else None
    model, model_envelope = read_model(model_path)
    datas = [open_record(p) for p in data_paths]
    names = [Path(p).stem for p in data_paths]
    est, est_name, datas, names = _split_estimation(model, datas, names, estimation_path)
    steps = _preprocess_config(model_envelope)
    vcfg = cfg.validate_
    view, datas, est, offsets = _prepare(model, datas, names, est, est_name, steps, vcfg.offsets)
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=BLAS_THREADS, user_api="blas"):  # small matrices only
        report = validate(view, datas, vcfg, est, names, est_name or "estimation")
    if offsets["note"]:
        report.notes.append(offsets["note"])
    section = {"validate": dump_section(vcfg)}
    inputs = [config_path, model_path, *data_paths, estimation_path]
    payload = {
        "envelope": make_envelope("validation", inputs, section),
        "model_path": Path(model_path).as_posix(),
        "preprocessing": dump_section(steps),
        "offsets": offsets,
        **report.to_dict(),
    }
    write_text_atomic(out, dumps(payload))
    plots = []
    if plot_folder is not None:
        from sysdiag.plotting.validation import write_validation_plots

        plots = write_validation_plots(report, plot_folder)
    return {
        "report": report,
        "payload": payload,
        "path": out.as_posix(),
        "plots": [p.as_posix() for p in plots],
        "names": names,
    }


def _plot_folder(plot_dir) -> Path:
    p = check_plot_folder(plot_dir)
    p.mkdir(exist_ok=True)
    return p


def _split_estimation(model, datas, names, estimation_path):
    if estimation_path is not None:
        return open_record(estimation_path), Path(estimation_path).stem, datas, names
    known = set(model.info.get("data_sha256") or [])
    est, est_name, keep, keep_names = None, None, [], []
    for d, n in zip(datas, names, strict=True):
        if est is None and known and _digest(d) in known:
            est, est_name = d, n
        else:
            keep.append(d)
            keep_names.append(n)
    if not keep:
        if est is None:  # pragma: no cover - click requires DATA
            raise InputDataError("validate: no dataset given")
        raise InputDataError(
            f"validate: {est_name} is the model's estimation data and no other dataset is given",
            hint="add a validation dataset, or pass the estimation data with --estimation",
        )
    return est, est_name, keep, keep_names


def open_record(path):
    """A dataset in memory, or a :class:`RecordStream` (blocks of
    :data:`~sysdiag.validation.streamed.BLOCK_SAMPLES`) when it is long
    (:func:`~sysdiag.artifacts.stream.is_long`)."""
    return RecordStream(path, BLOCK_SAMPLES) if is_long(path) else read_dataset(path)


def _digest(data) -> str:
    """sha256 of a record's arrays (:func:`sysdiag.data.data_digest`), in memory or streamed."""
    if isinstance(data, RecordStream):
        return data.digest()
    return data_digest(data)


def _preprocess_config(envelope: dict):
    """The model's ``identify.preprocess`` (none recorded: no preprocessing)."""
    from sysdiag.identify.config import PreprocessConfig
    from sysdiag.identify.preprocess import NO_PREPROCESSING

    raw = ((envelope.get("config") or {}).get("identify") or {}).get("preprocess")
    return PreprocessConfig.model_validate(raw) if raw else NO_PREPROCESSING


def _prepare(model, datas, names, est, est_name, steps, mode):
    """The records prepared for the model (:func:`~sysdiag.identify.preprocess.prepare_record`),
    the model to use on them, and the ``offsets`` block of the artifact."""
    from sysdiag.identify.preprocess import prepare_record

    view, removed, info = model, {}, {"mode": mode, "note": None}
    ready = []
    for name, d in [*zip(names, datas, strict=True), (est_name, est)]:
        if d is None:
            continue
        if isinstance(d, RecordStream):  # a long record: its levels removed block by block
            view, d, info = prepare_stream(model, d, steps, mode)
        else:
            view, d, info = prepare_record(model, d, steps, mode)
        ready.append(d)
        if info["mode"] == "record":
            removed[name] = {"u": info["u"], "y": info["y"]}
    est = ready.pop() if est is not None else None
    block = {
        "mode": info["mode"],
        "requested": mode,
        "model": model.offsets,
        "record_means_removed": removed or None,
        "note": info["note"],
    }
    return view, ready, est, block


__all__ = ["ValidationReport", "run_validate"]
