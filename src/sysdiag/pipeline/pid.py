"""``pid`` as a pure function of files and config: the plant of a model (or of ``pid.plant``)
in, the tunings tuned, verified and compared (:func:`sysdiag.pid.design.tune_and_verify`), the
pid artifact and plots out.
"""

from __future__ import annotations

from pathlib import Path

from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.data import format_ts_pair, same_ts
from sysdiag.pid.design import tune_and_verify

REPORT_KIND = "pid"


def run_pid(cfg: SysdiagConfig, model_path, out_path, config_path=None, plot_dir=None) -> dict:
    """Tune and verify the loop of the model (or ``pid.plant``); write the pid artifact.

    Returns
    -------
    dict
        ``summary`` (JSON-ready), ``result`` (with runs), ``warnings``.
    """
    from sysdiag.artifacts.atomic import (
        JSON_SUFFIXES,
        check_output_file,
        check_plot_folder,
        write_text_atomic,
    )
    from sysdiag.artifacts.envelope import make_envelope
    from sysdiag.artifacts.jsonio import dumps
    from sysdiag.pid.plant import plant_from_config, plant_from_model

    check_output_file(out_path, JSON_SUFFIXES, "the pid result")
    if plot_dir is not None:
        check_plot_folder(plot_dir)
    warnings = []
    if model_path is not None:
        from sysdiag.artifacts.model_io import read_model

        model, _ = read_model(model_path)
        plant = plant_from_model(model, cfg.pid, str(model_path))
        if cfg.pid.ts is not None and not same_ts(cfg.pid.ts, plant.ts):
            theirs, mine = format_ts_pair(cfg.pid.ts, plant.ts)
            warnings.append(f"pid.ts = {theirs} s ignored: the model's ts is {mine} s")
    else:
        plant = plant_from_config(cfg.pid)
    result = tune_and_verify(plant, cfg.pid, cfg.shape)
    warnings += [f"pid.compare '{m}': {msg}" for m, msg in result["errors"].items()]
    chosen = result["tunings"][result["method"]]
    summary = {
        "plant": {
            "source": "model" if model_path else "config",
            "ts": plant.ts,
            "kind": plant.kind(),
            "n_states": plant.n_states,
            "poles": plant.poles(),
            "input": plant.input_name,
            "output": plant.output_name,
            **plant.info,
        },
        "method": result["method"],
        "gains": chosen["gains"],
        "margins": chosen["margins"],
        "step": chosen.get("step"),
        "linear_step": chosen.get("linear_step"),
        "disturbance": chosen.get("disturbance"),
        "actuator": chosen["actuator"],
        "comparison": result["comparison"],
        "tunings": result["tunings"],
        "errors": result["errors"],
        "shaped": result["shaped"],
        "horizon_s": result["horizon_s"],
    }
    inputs = [config_path, model_path]
    section = {"system": dump_section(cfg.system), "pid": dump_section(cfg.pid)}
    if cfg.pid.shaped_setpoint:
        section["shape"] = dump_section(cfg.shape)
    files = {"pid": Path(out_path).as_posix(), "plots": []}
    if plot_dir is not None:
        from sysdiag.plotting.control import save_pid_plots

        Path(plot_dir).mkdir(exist_ok=True)
        files["plots"] = save_pid_plots(result, plot_dir)
    summary["files"] = files
    env = make_envelope(REPORT_KIND, inputs, section)
    write_text_atomic(out_path, dumps({"envelope": env, **summary}))
    return {"summary": summary, "result": result, "warnings": warnings}
