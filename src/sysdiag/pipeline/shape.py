"""``shape`` as a pure function of files and config: a model and a command in, the shaped
command dataset (and optionally a JSON report and plots) out.

The model's first input -> first output channel is used. Its modes are the complex pole pairs
of :func:`sysdiag.modal.analysis.channel_modal`. The command is a doublet, a 3211 or a step
(``shape.command``, type from ``--command``) or the first input channel of a dataset file at
the model's sample time. It is simulated for ``shape.duration`` or, by default, long enough
for the slowest pole of the model and of every shaper to decay (``TAIL_TIME_CONSTANTS``);
a file command is held at its last value that long.

The dataset written (``SHAPED.csv`` or ``.h5``) holds the primary shaper's command under the
model's input channel name and the model's response to it under the output channel name, so
it feeds the rest of the pipeline; its ``meta`` holds the summary. The report
(:func:`sysdiag.shaping.evaluate.evaluate`) is returned and, with ``report_path``, written as a
JSON artifact of kind ``shaping``.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from sysdiag.artifacts.atomic import check_output_path, check_plot_folder, write_text_atomic
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.errors import InputDataError, OutputPathError
from sysdiag.shaping.design import Shaper, TargetMode, design
from sysdiag.shaping.evaluate import Plant, evaluate

#: Simulated tail: this many time constants of the slowest pole of the model and shapers.
TAIL_TIME_CONSTANTS = 10.0
#: A doublet of half-width w has its spectral peak at DOUBLET_PEAK / w: the default width
#: puts it on the lowest mode; the 3211's clock uses the same rule.
DOUBLET_PEAK = 0.371
MAX_SAMPLES = 2_000_000
TS_RTOL = 1e-9
COMMAND_TYPES = ("doublet", "3211", "step")
REPORT_KIND = "shaping"


def model_plant(model) -> Plant:
    """The model's first channel pair with its modes (1-based indices by frequency)."""
    from sysdiag.modal.analysis import channel_modal

    num, den = model.transfer(0, 0)
    num, den = np.asarray(num, float), np.asarray(den, float)
    modes = [
        TargetMode(m["freq_hz"], m["damping_ratio"], i + 1)
        for i, m in enumerate(channel_modal(model, 0, 0).modes)
    ]
    return Plant(num / den[0], den / den[0], float(model.ts), modes)


def _shaper_slow_time(sh: Shaper) -> float:
    if sh.is_fir:
        return sh.duration_s
    poles = np.concatenate([np.roots(s[3:]) for s in sh.sos])
    mags = np.abs(poles[np.abs(poles) > 0])
    return float(-sh.ts / np.log(mags.max())) if mags.size and mags.max() < 1 else sh.ts


def _tail(plant: Plant, shapers: list[Shaper]) -> float:
    slow = plant.slow_time() + max(_shaper_slow_time(s) for s in shapers)
    return TAIL_TIME_CONSTANTS * slow


def command_signal(cfg: SysdiagConfig, kind: str, plant: Plant, tail: float) -> tuple:
    """The configured doublet / 3211 / step at the model's sample time, with its spec."""
    from sysdiag.signals.generate import generate

    spec = cfg.shape.command
    ts = plant.ts
    f0 = plant.modes[0].freq_hz if plant.modes else 0.1 / ts
    rule = max(ts, round(DOUBLET_PEAK / f0 / ts) * ts)
    sig = {"type": kind, "amplitude": spec.amplitude, "start": spec.start}
    active = 0.0
    if kind == "doublet":
        sig["width"] = spec.width if spec.width is not None else rule
        active = 2 * sig["width"]
    elif kind == "3211":
        sig["clock_period"] = spec.clock_period if spec.clock_period is not None else rule
        active = 7 * sig["clock_period"]
    duration = cfg.shape.duration or spec.start + active + tail
    _check_length(duration, ts)
    sig["duration"] = duration
    return generate(sig, ts), sig


def _check_length(duration: float, ts: float) -> None:
    if duration / ts > MAX_SAMPLES:
        raise InputDataError(
            f"shape: {duration:.6g} s at ts = {ts:g} s is over {MAX_SAMPLES} samples",
            hint="set shape.duration; a mode with almost no damping never decays",
        )


def command_from_file(path, plant: Plant, cfg: SysdiagConfig, tail: float) -> tuple:
    """The first input channel of a dataset, held at its last value for the tail."""
    from sysdiag.artifacts.dataset import read_dataset

    data = read_dataset(path)
    if data.u.shape[1] < 1 or data.n_samples < 2:
        raise InputDataError(f"{path}: the command file needs an input channel and 2 samples")
    if not math.isclose(data.ts, plant.ts, rel_tol=TS_RTOL):
        raise InputDataError(
            f"{path}: sample time {data.ts:g} s differs from the model's {plant.ts:g} s",
            hint="resample the command or identify the model at the command's rate",
        )
    u = np.asarray(data.u[:, 0], dtype=float)
    extra = cfg.shape.duration - u.size * plant.ts if cfg.shape.duration else tail
    n_extra = max(0, int(round(extra / plant.ts)))
    _check_length((u.size + n_extra) * plant.ts, plant.ts)
    return np.concatenate([u, np.full(n_extra, u[-1])]), {
        "file": Path(path).as_posix(),
        "channel": data.inputs[0].name,
    }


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
        check_output_path(report_path)
        if Path(report_path).suffix.lower() != ".json":
            raise OutputPathError(f"{report_path}: the shaping report is written as .json")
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
    tail = _tail(plant, shapers)
    inputs = [*([config_path] if config_path else []), model_path]
    if command in COMMAND_TYPES:
        u, cmd = command_signal(cfg, command, plant, tail)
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
        files["plots"] = save_shape_plots(report, plant, plot_dir)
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


def dataset_path_kind(path: str | os.PathLike) -> bool:
    """Whether ``--command`` names a file rather than a command type."""
    return str(path) not in COMMAND_TYPES
