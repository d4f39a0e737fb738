"""``shape`` as a pure function of files and config: a model and a command in, the shaped
command dataset (and optionally a JSON report and plots) out.

The model's first input -> first output channel is used, with its modes
(:func:`sysdiag.shaping.simulation.model_plant`). The command is a doublet, a 3211 or a step
(``shape.command``, type from ``--command``) or the first input channel of a dataset file at
the model's sample time. It is simulated for ``shape.duration`` or, by default, long enough
for the slowest pole of the model and of every shaper to decay
(:func:`sysdiag.shaping.simulation.simulation_tail`); a file command is held at its last value
that long.

The dataset written (``SHAPED.csv`` or ``.h5``) holds the primary shaper's command under the
model's input channel name and the model's response to it under the output channel name, so
it feeds the rest of the pipeline; its ``meta`` holds the summary. The report
(:func:`sysdiag.shaping.evaluate.evaluate`) is returned and, with ``report_path``, written as a
JSON artifact of kind ``shaping``.
"""

from __future__ import annotations

from pathlib import Path

from sysdiag.artifacts.atomic import (
    JSON_SUFFIXES,
    check_output_file,
    check_output_path,
    check_plot_folder,
    write_text_atomic,
)
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.data import format_ts_pair, same_ts
from sysdiag.errors import InputDataError
from sysdiag.shaping.design import design
from sysdiag.shaping.evaluate import Plant, evaluate, response_spectra
from sysdiag.shaping.simulation import (
    COMMAND_TYPES,
    command_signal,
    held_command,
    model_plant,
    simulation_tail,
)

REPORT_KIND = "shaping"


def command_from_file(path, plant: Plant, cfg: SysdiagConfig, tail: float) -> tuple:
    """The first input channel of a dataset at the model's sample time, held at its last value
    for the tail (:func:`sysdiag.shaping.simulation.held_command`), and its description."""
    from sysdiag.artifacts.dataset import read_dataset

    data = read_dataset(path)
    if data.u.shape[1] < 1 or data.n_samples < 2:
        raise InputDataError(f"{path}: the command file needs an input channel and 2 samples")
    if not same_ts(data.ts, plant.ts):
        mine, theirs = format_ts_pair(data.ts, plant.ts)
        raise InputDataError(
            f"{path}: sample time {mine} s differs from the model's {theirs} s",
            hint="resample the command or identify the model at the command's rate",
        )
    u = held_command(data.u[:, 0], plant.ts, cfg.shape.duration, tail)
    return u, {"file": Path(path).as_posix(), "channel": data.inputs[0].name}


def run_shape(
    cfg: SysdiagConfig,
    model_path,
    command: str,
    out_path,
    config_path=None,
    plot_dir=None,
    report_path=None,
) -> dict:
    """Design, simulate and judge the configured shapers; write the shaped dataset.

    Parameters
    ----------
    cfg : SysdiagConfig
        Validated config; its ``shape`` section is used.
    model_path : path-like
        Model artifact.
    command : str
        ``doublet``, ``3211``, ``step`` or a dataset file.
    out_path : path-like
        Dataset to write (``.csv``, ``.h5``).
    config_path, plot_dir, report_path : path-like, optional
        Recorded in the envelope; folder for the plots; JSON report to write.

    Returns
    -------
    dict
        ``summary`` (JSON-ready report), ``report`` (with the runs), ``warnings``.
    """
    from sysdiag.artifacts.dataset import dataset_format, write_dataset
    from sysdiag.artifacts.jsonio import dumps
    from sysdiag.artifacts.model_io import read_model
    from sysdiag.data import IOData

    check_output_path(out_path)
    dataset_format(out_path)
    if report_path is not None:
        check_output_file(report_path, JSON_SUFFIXES, "the shaping report")
    if plot_dir is not None:
        check_plot_folder(plot_dir)
    model, _ = read_model(model_path)
    plant = model_plant(model)
    warnings = []
    if model.n_inputs > 1 or model.n_outputs > 1:
        warnings.append(
            f"{model_path}: MIMO model, only {model.outputs[0].name}/{model.inputs[0].name} is used"
        )
    scfg = cfg.shape
    shapers = [
        design(s, plant.modes, plant.ts, scfg.mode_tol, f"shape.shapers[{i}]")
        for i, s in enumerate(scfg.shapers)
    ]
    tail = simulation_tail(plant, shapers)
    inputs = [config_path, model_path]
    if command in COMMAND_TYPES:
        u, cmd = command_signal(scfg, command, plant, tail)
    else:
        u, cmd = command_from_file(command, plant, cfg, tail)
        inputs.append(command)
    report = evaluate(plant, u, shapers, scfg)
    primary = scfg.primary or shapers[0].label
    run = next(r for r in report["runs"] if r.label == primary)
    summary = {k: v for k, v in report.items() if k != "runs"}
    summary.update(
        model=Path(model_path).as_posix(),
        ts=plant.ts,
        command=cmd,
        primary=primary,
        modes=[m.to_dict() for m in plant.modes],
        n_samples=int(u.size),
    )
    section = {"system": dump_section(cfg.system), "shape": dump_section(scfg)}
    data = IOData(
        run.u[:, None],
        run.y[:, None],
        plant.ts,
        [model.inputs[0]],
        [model.outputs[0]],
        0.0,
        {"shaped_by": primary, "shape": _meta(summary)},
    )
    write_dataset(out_path, data, make_envelope("dataset", inputs, section))
    files = {"dataset": Path(out_path).as_posix(), "report": None, "plots": []}
    if plot_dir is not None:
        from sysdiag.plotting.control import save_shape_plots

        Path(plot_dir).mkdir(exist_ok=True)
        spectra = response_spectra(report["runs"], plant.ts)
        files["plots"] = save_shape_plots(report, plant, spectra, plot_dir)
    if report_path is not None:
        files["report"] = Path(report_path).as_posix()
    summary["files"] = files
    if report_path is not None:
        env = make_envelope(REPORT_KIND, inputs, section)
        write_text_atomic(report_path, dumps({"envelope": env, **summary}))
    return {"summary": summary, "report": report, "warnings": warnings}


def _meta(summary: dict) -> dict:
    """The dataset's meta: per shaper the attenuations, residuals, move and settling times."""
    keys = (
        "label",
        "type",
        "move_time_s",
        "added_move_time_s",
        "settling_time_s",
        "added_settling_time_s",
        "attenuation_db",
        "residual_pct",
    )
    return {
        "model": summary["model"],
        "primary": summary["primary"],
        "shapers": [{k: s[k] for k in keys} for s in summary["shapers"]],
    }
