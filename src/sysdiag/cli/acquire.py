"""``sysdiag acquire``: excitation signals, simulated plants, imported or streamed recordings."""

from __future__ import annotations

import click

from sysdiag.cli.options import (
    Output,
    config_options,
    file_option,
    flag_overrides,
    out_option,
    output_options,
    schema_choice,
)
from sysdiag.cli.views.format import count, duration, number


@click.command("acquire")
@config_options
@out_option("Dataset to write (.h5/.hdf5 or .csv).")
@click.option("--experiment", "-e", help="Use the named entry of acquire.experiments.")
@file_option(
    "--from",
    "from_path",
    help="Import a recording (CSV or headerless text, HDF5, MAT, TDMS, LVM, NPY).",
)
@click.option(
    "--input",
    "input_cols",
    multiple=True,
    metavar="NAME[:QUANTITY[:UNIT]]",
    help="Input column/dataset/variable/channel of the imported file (repeatable); a quantity "
    "and unit may follow (force_V:force:N). Without them, a unit suffix of the name is read "
    "(force_N, disp_m, accel_m_s2, u_V, pitch_rad: see sysdiag.acquire.units).",
)
@click.option(
    "--output",
    "output_cols",
    multiple=True,
    metavar="NAME[:QUANTITY[:UNIT]]",
    help="Output column/dataset/variable/channel of the imported file (repeatable), as --input.",
)
@click.option(
    "--scale",
    "scale_specs",
    multiple=True,
    metavar="NAME:SPEC",
    help="Scale an imported channel into SI units (repeatable): a sensor sensitivity, the "
    "column in volts (accel_raw:100mV/g), a gain (force:2.5N/V), the column's unit "
    "(disp:mm, accel:g, f:lbf) or a plain factor (u:2.5). The dataset records the scale "
    "(see sysdiag.acquire.scaling).",
)
@click.option("--time", "time_col", metavar="NAME", help="Time column of the imported file.")
@click.option("--ts", type=float, help="Sample time in s (import, or the system's).")
@click.option(
    "--format",
    "file_format",
    type=schema_choice("acquire.import.format"),
    help="Format of the imported file (default: from its suffix).",
)
@click.option(
    "--serial", "serial_port", metavar="PORT", help="Stream lines 't,u,y' from a serial port."
)
@click.option("--baud", type=int, help="Serial baud rate.")
@click.option("--samples", type=int, help="Serial: number of samples to record.")
@click.option(
    "--signal",
    "signal_type",
    metavar="TYPE",
    help="Generate only an excitation of this type (prbs, multisine, chirp, ...).",
)
@click.option("--duration", type=float, help="Duration in s (signal, simulation, serial).")
@click.option("--seed", type=int, help="Random seed.")
@click.option("--interpolate-nan", is_flag=True, help="Repair NaN samples by interpolation.")
@click.option("--remove-mean", is_flag=True, help="Remove each channel's mean.")
@click.option("--detrend", is_flag=True, help="Remove each channel's linear trend.")
@click.option("--decimate", type=int, help="Decimate by this factor (anti-alias filtered).")
@click.option(
    "--resample",
    "resample_ts",
    type=float,
    help="Resample to this uniform sample time (anti-alias filtered).",
)
@output_options
def acquire(config_path, overrides, out_path, experiment, out: Output, **flag_values):
    """Produce a dataset: generate an excitation, simulate a plant, or import a recording.

    The source is the config's acquire.source (simulate, signal, import, serial), or --from,
    --serial, --signal on the command line. Recordings are checked for non-uniform or decreasing
    time stamps, NaN, clipping and constant channels; repairs are applied only when asked.

    \b
    Simulate the nozzle (spring-mass-damper, accelerometer) from its config:
    $ sysdiag acquire -c configs/nozzle.yaml -o runs/nozzle/data.h5
    A validation record from a named experiment:
    $ sysdiag acquire -c configs/trms.yaml -e validation_3211 -o runs/trms/valid_3211.h5
    Import a CSV with flags alone (units from the column names), a headerless text file by
    column index (the DaISy dryer), a row of a 2-D MATLAB variable:
    $ sysdiag acquire --from examples/rig_raw.csv --input force_N --output disp_mm \\
          -o rig/disp.h5
    $ sysdiag acquire --from examples/dryer.dat --input 0 --output 1 --ts 0.08 -o dryer.h5
    $ sysdiag acquire --from examples/shaker.mat --input Force --output Acceleration:0 \\
          --ts 0.0025 -o shaker.h5
    An accelerometer recorded in volts (100 mV/g) and a displacement in mm, stored in SI:
    $ sysdiag acquire --from examples/rig_raw.csv --input force_N --output accel_raw \\
          --output disp_mm --scale accel_raw:100mV/g --scale disp_mm:mm -o rig/data.h5
    An excitation only, for a signal generator:
    $ sysdiag acquire --signal prbs --ts 0.01 --duration 20 -o prbs.csv
    Stream a microcontroller's 't,u,y' lines for 10 s (needs the device):
    $ sysdiag acquire --serial /dev/ttyACM0 --baud 115200 --duration 10 -o live.h5
    """
    from sysdiag.config.loader import load_config
    from sysdiag.pipeline.acquire import run_acquire

    flags = _flag_overrides(**flag_values)
    # --signal replaces the excitation section, so it goes first and --set can refine it.
    first = [f for f in flags if f.startswith(("acquire.source=", "acquire.excitation="))]
    rest = [f for f in flags if f not in first]
    cfg = load_config(config_path, [*first, *overrides, *rest], experiment=experiment)
    with out.progress("acquire", None) as bar:
        result = run_acquire(cfg, out_path, experiment, config_path, progress=bar.update)
    out.warn_all((result.summary.get("quality") or {}).get("warnings", []))
    out.result(result.to_dict(), lambda: [_summary_table(result)])


def _channel_specs(specs) -> list[tuple[str, str | None, str | None]]:
    """``NAME[:QUANTITY[:UNIT]]`` items as ``(name, quantity, unit)``.

    ``NAME`` may be one signal of a 2-D array, ``var:i`` (a field of digits is an index).
    """
    out = []
    for spec in specs:
        fields = str(spec).split(":")
        if len(fields) > 1 and fields[1].isdigit():
            fields[:2] = [f"{fields[0]}:{fields[1]}"]
        name, quantity, unit = ([*fields[:2], ":".join(fields[2:])] + [None, None])[:3]
        if not name:
            from sysdiag.errors import UsageError

            raise UsageError(f"--input/--output {spec!r}: expected NAME[:QUANTITY[:UNIT]]")
        out.append((name, quantity or None, unit or None))
    return out


def _scale_specs(specs) -> dict[str, str]:
    """``NAME:SPEC`` items of ``--scale`` as ``{name: spec}``, each spec checked."""
    from sysdiag.acquire.scaling import parse_scale
    from sysdiag.errors import UsageError

    out = {}
    for item in specs:
        name, _, spec = str(item).rpartition(":")
        if not name.strip() or not spec.strip():
            raise UsageError(f"--scale {item!r}: expected NAME:SPEC (e.g. accel:100mV/g)")
        try:
            parse_scale(spec)
        except ValueError as exc:
            raise UsageError(f"--scale {name}:{spec}: {exc}") from None
        out[name.strip()] = spec.strip()
    return out


def _flag_overrides(
    *,
    from_path,
    input_cols,
    output_cols,
    scale_specs,
    time_col,
    ts,
    file_format,
    serial_port,
    baud,
    samples,
    signal_type,
    duration,
    seed,
    interpolate_nan,
    remove_mean,
    detrend,
    decimate,
    resample_ts,
) -> list[str]:
    """Turn explicit flags into ``--set`` items, applied after the config and its overrides.

    A flag given as 0 or an empty name counts as not given. The last source flag wins
    (``--signal`` over ``--serial`` over ``--from``).
    """
    if not from_path and (input_cols or output_cols or scale_specs or time_col or file_format):
        from sysdiag.errors import UsageError

        raise UsageError(
            "--input/--output/--scale/--time/--format name columns of a file given by --from"
        )
    flags: dict[str, object] = {}
    if from_path:
        inputs, outputs = _channel_specs(input_cols), _channel_specs(output_cols)
        specs = [*inputs, *outputs]
        flags |= {
            "acquire.source": "import",
            "acquire.import.path": from_path,
            "acquire.import.inputs": [name for name, _, _ in inputs] or None,
            "acquire.import.outputs": [name for name, _, _ in outputs] or None,
            "acquire.import.quantities": {n: q for n, q, _ in specs if q} or None,
            "acquire.import.units": {n: u for n, _, u in specs if u} or None,
            "acquire.import.scale": _scale_specs(scale_specs) or None,
            "acquire.import.time": time_col or None,
            "acquire.import.ts": ts,
            "acquire.import.format": file_format or None,
        }
    else:
        flags["system.ts"] = ts
    if serial_port:
        flags |= {
            "acquire.source": "serial",
            "acquire.serial.port": serial_port,
            "acquire.serial.baudrate": baud or None,
            "acquire.serial.samples": samples or None,
            "acquire.serial.duration": duration or None,
        }
    if signal_type:
        flags |= {"acquire.source": "signal", "acquire.excitation": [{"type": signal_type}]}
    flags |= {
        "acquire.duration": None if serial_port else duration,
        "acquire.seed": seed,
        "acquire.checks.nan": "interpolate" if interpolate_nan else None,
        "acquire.checks.nonuniform": "resample" if resample_ts else None,
        "acquire.repair.resample_ts": resample_ts or None,
        "acquire.repair.remove_mean": remove_mean,
        "acquire.repair.detrend": detrend,
        "acquire.repair.decimate": decimate or None,
    }
    return flag_overrides(flags)


def _summary_table(result):
    from rich.table import Table

    title = (
        f"{result.path}: {count(result.n_samples)} samples, ts {result.ts:g} s, "
        f"{duration(result.n_samples * result.ts)} s ({result.source})"
    )
    table = Table(title=title, title_justify="left")
    signals = result.summary.get("signals")
    quality = result.summary.get("quality")
    if signals:
        for col in ("input", "signal", "band (Hz)", "crest", "rms", "PE order"):
            table.add_column(col, justify="right" if col not in ("input", "signal") else "left")
        for ch, s in zip(result.inputs, signals, strict=False):
            band = s.get("band_hz") or [None, None]
            table.add_row(
                _label(ch.name, ch.unit),
                str(s.get("type", "")),
                f"{number(band[0])} - {number(band[1])}",
                number(s.get("crest_factor"), ".3f"),
                number(s.get("rms")),
                str(s.get("pe_order", "")),
            )
        sim = result.summary.get("simulation") or {}
        snr = (sim.get("noise") or {}).get("snr_db")
        if snr is not None:
            table.caption = f"realised SNR (dB): {snr}"
    elif quality:
        table.add_column("channel")
        table.add_column("min", justify="right")
        table.add_column("max", justify="right")
        table.add_column("rms", justify="right")
        # the checks name a channel by its column in the file; the table by name and unit
        columns = {c["column"]: c for c in result.summary.get("import_channels") or []}
        for column, st in (quality.get("channels") or {}).items():
            ch = columns.get(column)
            label = column if ch is None else _label(ch["name"], ch["unit"])
            table.add_row(label, *(number(st.get(key)) for key in ("min", "max", "rms")))
        notes = quality.get("repairs", [])
        if notes:
            table.caption = "; ".join(str(n) for n in notes)
    return table


def _label(name: str, unit: str) -> str:
    """A channel as the tables show it: ``accel (m/s^2)`` (its name, and its unit if any)."""
    return f"{name} ({unit})" if unit else name
