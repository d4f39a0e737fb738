"""Produce a dataset artifact from a config: generate a signal, simulate a plant, import or stream.

Pure core: no click, no printing. Progress is reported through an optional callback
``progress(done, total)``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sysdiag.acquire.config import AcquireConfig
from sysdiag.artifacts.atomic import check_output_path
from sysdiag.artifacts.dataset import DatasetWriter, dataset_format, write_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.data import Channel, IOData, format_ts_pair, same_ts
from sysdiag.errors import ConfigError

ProgressFn = Callable[[int, int | None], None]

_SDOF_UNITS = {"displacement": "m", "velocity": "m/s", "acceleration": "m/s^2"}
_SDOF_NAMES = {"displacement": "disp", "velocity": "vel", "acceleration": "accel"}


@dataclass
class AcquireResult:
    """What ``acquire`` produced: the file, its size and a summary for the report."""

    path: Path
    source: str
    n_samples: int
    ts: float
    inputs: list[Channel]
    outputs: list[Channel]
    summary: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """Plain-dict form for ``--json``."""
        return {
            "path": self.path.as_posix(),
            "source": self.source,
            "n_samples": self.n_samples,
            "ts": self.ts,
            "duration": self.n_samples * self.ts,
            "inputs": [c.to_dict() for c in self.inputs],
            "outputs": [c.to_dict() for c in self.outputs],
            "summary": self.summary,
        }


def run_acquire(
    cfg: SysdiagConfig,
    output: str | os.PathLike,
    experiment: str | None = None,
    config_path: str | os.PathLike | None = None,
    progress: ProgressFn | None = None,
) -> AcquireResult:
    """Build the dataset the config's ``acquire`` section describes and write it to ``output``.

    Parameters
    ----------
    cfg : SysdiagConfig
        Validated config.
    output : path-like
        Dataset file (``.h5``/``.hdf5`` or ``.csv``); written atomically.
    experiment : str, optional
        Name of an entry of ``acquire.experiments`` to lay over the section.
    config_path : path-like, optional
        The config file, recorded in the envelope with its sha256.
    progress : callable, optional
        ``progress(done, total)`` in samples.

    Returns
    -------
    AcquireResult
    """
    check_output_path(output)
    dataset_format(output)
    acq = cfg.acquire.for_experiment(experiment)
    section = {"system": dump_section(cfg.system), "acquire": dump_section(acq)}
    if experiment:
        section["experiment"] = experiment
    section["acquire"].pop("experiments", None)
    inputs = [config_path]
    if acq.source in ("simulate", "signal"):
        data = _generate(cfg, acq)
        env = make_envelope("dataset", inputs, section, acq.seed)
        write_dataset(output, data, env)
        if progress:
            progress(data.n_samples, data.n_samples)
        return AcquireResult(
            Path(output), acq.source, data.n_samples, data.ts, data.inputs, data.outputs, data.meta
        )
    source = _open_stream(cfg, acq)
    if acq.source == "import":
        inputs.append(acq.import_.path)
    return _stream_to_file(source, acq, output, make_envelope("dataset", inputs, section), progress)


# -- signals and simulation ----------------------------------------------------------------------


def _sample_time(cfg: SysdiagConfig, acq: AcquireConfig) -> float:
    plant_ts = getattr(acq.plant, "ts", None) if acq.plant is not None else None
    ts = cfg.system.ts
    if ts is None and plant_ts is not None:
        ts = plant_ts
    if ts is None:
        raise ConfigError("system.ts: a sample time is needed to generate or simulate data")
    if plant_ts is not None and not same_ts(plant_ts, ts):
        plant_text, system_text = format_ts_pair(plant_ts, ts)
        raise ConfigError(
            f"acquire.plant.ts: {plant_text} differs from system.ts {system_text}",
            hint="a discrete plant is simulated at its own sample time",
        )
    return float(ts)


def _generate(cfg: SysdiagConfig, acq: AcquireConfig) -> IOData:
    from sysdiag.signals.generate import generate, summarize

    ts = _sample_time(cfg, acq)
    if not acq.excitation:
        raise ConfigError("acquire.excitation: no excitation signal configured")
    n_inputs = _n_inputs(acq)
    signals = list(acq.excitation)
    if len(signals) == 1 and n_inputs > 1:
        signals = signals * n_inputs
    if len(signals) != n_inputs:
        raise ConfigError(
            f"acquire.excitation: {len(signals)} signals for a plant with {n_inputs} inputs"
        )
    columns = [
        generate(
            sig,
            ts,
            acq.duration,
            stream_seed(acq.seed, "excitation", i) if sig.seed is None else sig.seed,
        )
        for i, sig in enumerate(signals)
    ]
    n = min(len(c) for c in columns)
    u = np.column_stack([c[:n] for c in columns]) if columns else np.zeros((0, 0))
    inputs = _channels(cfg.system.inputs, "input", n_inputs, _default_inputs(acq))
    meta: dict = {"signals": [summarize(u[:, i], ts).to_dict() for i in range(n_inputs)]}
    for i, sig in enumerate(signals):
        meta["signals"][i]["type"] = sig.type
    if acq.source == "signal":
        return IOData(u, np.zeros((n, 0)), ts, inputs, [], 0.0, meta)
    if acq.plant is None:
        raise ConfigError("acquire.plant: source 'simulate' needs a plant")
    from sysdiag.plants.simulate import simulate

    sim = simulate(
        acq.plant,
        u,
        ts,
        noise=acq.noise,
        faults=list(acq.faults),
        seed=stream_seed(acq.seed, "noise", 0),
    )
    outputs = _channels(cfg.system.outputs, "output", sim.y.shape[1], _default_outputs(acq))
    meta["simulation"] = _jsonable_info(sim.info)
    # The dataset records the commanded input: an actuator fault acts between it and the plant,
    # which is what makes the fault observable.
    return IOData(u, sim.y, ts, inputs, outputs, 0.0, meta)


def stream_seed(seed: int, stream: str, index: int) -> int:
    """An independent seed for one random stream (an input's excitation, the noise) of a run.

    The streams of one run must not share a seed: a noise sequence seeded like the excitation
    would be a scaled copy of the input. ``numpy.random.SeedSequence`` mixes the run's seed with
    the stream's name and index into well-separated states.
    """
    key = [int(seed) & 0xFFFFFFFF, sum(stream.encode()), int(index)]
    return int(np.random.SeedSequence(key).generate_state(1)[0])


def _n_inputs(acq: AcquireConfig) -> int:
    if acq.plant is None:
        return len(acq.excitation)
    from sysdiag.plants.simulate import plant_n_inputs

    return plant_n_inputs(acq.plant)


def _default_inputs(acq: AcquireConfig) -> list[Channel]:
    if acq.plant is not None and acq.plant.type == "sdof":
        return [Channel("force", "N", "force", "input")]
    return []


def _default_outputs(acq: AcquireConfig) -> list[Channel]:
    if acq.plant is not None and acq.plant.type == "sdof":
        q = acq.plant.output
        return [Channel(_SDOF_NAMES[q], _SDOF_UNITS[q], q, "output")]
    return []


def _channels(specs, role: str, n: int, defaults: list[Channel]) -> list[Channel]:
    if specs:
        if len(specs) != n:
            raise ConfigError(
                f"system.{role}s: {len(specs)} channels declared but the data has {n} {role}s"
            )
        return [s.to_channel(role) for s in specs]
    if len(defaults) == n:
        return defaults
    prefix = "u" if role == "input" else "y"
    return [Channel(f"{prefix}{i + 1}", role=role) for i in range(n)]


def _jsonable_info(info: dict) -> dict:
    from sysdiag.artifacts.jsonio import to_jsonable

    return to_jsonable(info)


# -- import and serial streaming ------------------------------------------------------------------


def _channel_map(cfg: SysdiagConfig) -> dict[str, Channel]:
    mapping: dict[str, Channel] = {}
    for role, specs in (("input", cfg.system.inputs), ("output", cfg.system.outputs)):
        for s in specs:
            ch = s.to_channel(role)
            mapping[s.name] = ch
            mapping[ch.column] = ch
    return mapping


def _open_stream(cfg: SysdiagConfig, acq: AcquireConfig):
    if acq.source == "import":
        if acq.import_ is None:
            raise ConfigError("acquire.import: source 'import' needs an import section or --from")
        from sysdiag.acquire.importers import open_source

        return open_source(acq.import_, _channel_map(cfg))
    if acq.serial is None:
        raise ConfigError("acquire.serial: source 'serial' needs a serial section or --serial")
    from sysdiag.acquire.serial_stream import open_serial_source

    n_in = max(len(cfg.system.inputs), acq.serial.n_inputs)
    n_out = acq.serial.columns - 1 - n_in
    inputs = _channels(cfg.system.inputs, "input", n_in, [])
    outputs = _channels(cfg.system.outputs, "output", n_out, [])
    return open_serial_source(acq.serial, inputs, outputs)


def _stream_to_file(source, acq: AcquireConfig, output, envelope: dict, progress) -> AcquireResult:
    from sysdiag.acquire.checks import check_and_repair

    checked, report = check_and_repair(source, acq.checks, acq.repair)
    ts = checked.ts
    if ts is None:
        raise ConfigError("acquire.import.ts: the sample time is unknown", hint="pass --ts")
    done = 0
    with DatasetWriter(output, checked.inputs, checked.outputs, ts, envelope) as writer:
        for i, chunk in enumerate(checked.iter_chunks()):
            if i == 0:
                writer.t0 = float(chunk.t[0]) if len(chunk.t) else 0.0
            writer.append(chunk.t, chunk.u, chunk.y)
            done += len(chunk.t)
            if progress:
                progress(done, checked.n_samples)
        writer.meta = {"quality": report.to_dict()}
        if "import_channels" in checked.meta:
            writer.meta["import_channels"] = checked.meta["import_channels"]
    return AcquireResult(
        Path(output),
        acq.source,
        writer.n_samples,
        ts,
        checked.inputs,
        checked.outputs,
        writer.meta,
    )
