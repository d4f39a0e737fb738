"""``sysdiag bode``: a model (and datasets) in, the frf artifact(s) and Bode plot(s) out."""

from __future__ import annotations

import click

from sysdiag.cli.options import (
    DeferredChoice,
    Output,
    config_options,
    file_option,
    flag_overrides,
    out_option,
    output_options,
    plot_option,
    renamed,
    schema_choice,
)
from sysdiag.cli.views.format import number

MAX_BANDS_SHOWN = 3


def _plot_formats() -> tuple[str, ...]:
    from sysdiag.pipeline.bode import PLOT_FORMATS

    return PLOT_FORMATS


@click.command("bode")
@click.argument("model", required=False, type=click.Path(dir_okay=False))
@file_option(
    "--data",
    "data_paths",
    multiple=True,
    help="Dataset for the non-parametric estimate (repeatable: records are averaged).",
)
@config_options
@out_option("frf artifact of the model (.csv); with --data also <stem>_data.csv.")
@plot_option("bode.png, or bode_<output>-<input>.png per channel pair of a MIMO model")
@click.option(
    "--plot-format",
    type=DeferredChoice(_plot_formats),
    default="png",
    show_default=True,
    help="File format of the plots.",
)
@click.option("--points", type=int, help="Number of grid frequencies (bode.n_points).")
@click.option(
    "--linear/--log", "linear", default=None, help="Linear or log frequency grid (bode.scale)."
)
@click.option("--fmin", type=float, help="Lowest grid frequency in Hz (bode.f_min).")
@click.option("--fmax", type=float, help="Highest grid frequency in Hz, at most Nyquist.")
@click.option(
    "--confidence-band",
    "band",
    type=schema_choice("bode.band"),
    help="How the model's confidence band is computed (bode.band).",
)
@click.option("--band", "band_alias", type=schema_choice("bode.band"), hidden=True)
@click.option("--method", type=schema_choice("bode.method"), help="Estimate from --data.")
@click.option(
    "--form",
    type=click.Choice(["receptance", "mobility", "accelerance"]),
    help="FRF form of the files and plots (a force-to-motion response): by (j w)^k.",
)
@click.option(
    "--exp-window",
    type=float,
    help="impact: exponential window's value at the record end (bode.impact.exp_end).",
)
@click.option("--trigger", type=float, help="impact: trigger level, fraction of the peak force.")
@click.option("--pretrigger", type=int, help="impact: samples kept before each trigger.")
@click.option(
    "--nperseg",
    type=int,
    help="Welch segment length in samples (h1, h2, hv); default from the record and modes.",
)
@click.option(
    "--overlap",
    type=int,
    help="Welch segment overlap in samples (bode.noverlap; default half a segment).",
)
@click.option("--window", help="Welch window, a scipy.signal window name (bode.window).")
@click.option("--lag", type=int, help="Lag window length of spa in samples (bode.lag).")
@click.option("--period", type=int, help="Period in samples (periodic; bode.period_samples).")
@click.option("--coherence-threshold", type=float, help="Coherence above which a band is coherent.")
@click.option(
    "--require-coherence",
    is_flag=True,
    help="Exit 3 (instead of a warning) when an output has no coherent band.",
)
@output_options
def bode(
    model,
    data_paths,
    config_path,
    overrides,
    out_path,
    plot_dir,
    plot_format,
    points,
    linear,
    fmin,
    fmax,
    band,
    band_alias,
    method,
    form,
    exp_window,
    trigger,
    pretrigger,
    nperseg,
    overlap,
    window,
    lag,
    period,
    coherence_threshold,
    require_coherence,
    out: Output,
):
    """Frequency response of a model with its confidence band, against the data's estimate.

    The model's response for every channel pair is evaluated on a log (or linear) grid in Hz up
    to Nyquist, with its 95 % band from the parameter covariance (delta method by default,
    --confidence-band montecarlo, or none). With --data, the H1 estimate (or h2, hv, etfe,
    spa, periodic)
    and its coherence are computed from the datasets as well.

    \b
    Files written (all atomically, none on failure):
      FRF.csv       the model: freq_hz, then per pair "output/input" mag_db, phase_deg, real,
                    imag, coherence, mag_db_low/high, phase_deg_low/high, std_mag,
                    std_phase_deg, band_valid; the envelope in '#' header lines
                    (pandas.read_csv(path, comment="#") reads it)
      FRF_data.csv  with --data: the estimate on its own frequencies (Welch bins), same
                    columns with coherence and random-error band; each file names the other
                    in its 'companion' header field
      DIR/bode.png  with --plot DIR: magnitude, phase and coherence against Hz, the model
                    over the data with its band shaded and its modes marked; for MIMO one
                    file bode_<output>-<input>.png per pair (.svg with --plot-format svg)

    The default Welch segment (h1, h2, hv) and spa lag resolve the model's modes: they are
    lengthened from the record-based default (N/4.5 samples; spa: min(N/10, 30)) until the
    sharpest mode's peak is smoothed down by at most 0.5 dB, keeping at least 2.5 independent
    averages for the coherence (one more per further input); a resolution that smooths a
    mode's peak by more than 1 dB is a warning.

    The table (and --json) gives per pair the peak and its frequency, the DC gain, the modes,
    the coherent band(s) where the (multiple) coherence of the output exceeds
    bode.coherence_threshold, the resolution, the segment or lag, and the band methods. The
    data's peak is reported only where it is resolved: the largest magnitude in the coherent
    bands, a local maximum inside a band (not on its edge), interpolated between frequencies;
    otherwise "not resolved" and a warning. An output with no coherent band is a warning, or
    exit 3 with --require-coherence.

    \b
    $ sysdiag bode runs/nozzle/model.json --data runs/nozzle/data.h5 -o runs/nozzle/frf.csv \\
          --plot runs/nozzle
    $ sysdiag bode runs/nozzle/model.json -o runs/nozzle/frf_fine.csv --points 2000 \\
          --fmin 1 --fmax 100 --confidence-band montecarlo
    Two records averaged, a shorter segment, exit 3 without a coherent band:
    $ sysdiag bode runs/nozzle/model.json --data runs/nozzle/data.h5 \\
          --data runs/nozzle/valid.h5 --nperseg 1024 -o runs/nozzle/frf_avg.csv \\
          --require-coherence --json
    A multisine of 5 s periods (2500 samples), estimated period by period:
    $ sysdiag acquire -c configs/nozzle.yaml -o runs/nozzle/multisine.h5 --set \\
          'acquire.excitation={type: multisine, f_min: 0.2, f_max: 100, period: 5, periods: 4}'
    $ sysdiag bode runs/nozzle/model.json --data runs/nozzle/multisine.h5 --method periodic \\
          --period 2500 -o runs/nozzle/frf_periodic.csv
    The model's accelerance as mobility, written as UFF58 (dataset 58, binary):
    $ sysdiag bode runs/nozzle/model.json -o runs/nozzle/frf_mobility.uff --form mobility

    \b
    Impact-hammer test (--method impact, no MODEL needed): the dataset's input is the hammer
    force, its outputs the responses. Hits are cut where the force rises through --trigger
    (0.1 of the peak) with --pretrigger samples before it; a second pulse within
    bode.impact.min_spacing_s (a double hit), a clipped channel or a cut-off record rejects
    the hit (a warning). Each hit gets a force window and, with --exp-window, an exponential
    window whose added damping extract-params removes; the hits average into H1 (or
    bode.impact_estimator h2) with coherence. .uff also holds the auto spectra.
    $ sysdiag acquire --from examples/hammer.uff --input force_N --output accel_m_s2 \\
          -o runs/hammer/hits.h5
    $ sysdiag bode --data runs/hammer/hits.h5 --method impact --exp-window 0.5 \\
          -o runs/hammer/frf.uff
    """
    from sysdiag.config.loader import load_config
    from sysdiag.pipeline.bode import run_bode

    band = renamed(out, "--band", "--confidence-band", band, band_alias)
    flags = flag_overrides(
        {
            "bode.n_points": points,
            "bode.f_min": fmin,
            "bode.f_max": fmax,
            "bode.band": band,
            "bode.method": method,
            "bode.nperseg": nperseg,
            "bode.noverlap": overlap,
            "bode.window": window,
            "bode.lag": lag,
            "bode.period_samples": period,
            "bode.coherence_threshold": coherence_threshold,
            "bode.scale": None if linear is None else ("linear" if linear else "log"),
            "bode.impact.exp_end": exp_window,
            "bode.impact.trigger": trigger,
            "bode.impact.pretrigger": pretrigger,
        }
    )
    cfg = load_config(config_path, [*overrides, *flags])
    if model is None:
        from sysdiag.errors import UsageError

        if cfg.bode.method != "impact":
            raise UsageError(
                "bode needs a MODEL, except with --method impact",
                hint="give the model artifact, or --method impact --data HITS",
            )
        from sysdiag.pipeline.impact import run_impact

        result = run_impact(cfg, list(data_paths), out_path, form=form)
        if plot_dir is not None:
            result["warnings"].append("--plot: the impact method without a model draws no plot")
        out.warn_all(result["warnings"])
        out.result(result["summary"], lambda: impact_tables(result["summary"]))
        return
    result = run_bode(
        cfg,
        model,
        out_path,
        data_paths=list(data_paths),
        plot_dir=plot_dir,
        plot_format=plot_format,
        require_coherence=require_coherence,
        form=form,
    )
    out.warn_all(result["warnings"])
    out.result(result["summary"], lambda: summary_tables(result["summary"]))


def _bands_text(bands: list) -> str:
    if not bands:
        return "none"
    shown = [f"{number(lo)}-{number(hi)} Hz" for lo, hi in bands[:MAX_BANDS_SHOWN]]
    more = f" (+{len(bands) - MAX_BANDS_SHOWN} more)" if len(bands) > MAX_BANDS_SHOWN else ""
    return ", ".join(shown) + more


def _band_text(method: str, confidence) -> str:
    return method if confidence is None else f"{method} {100 * confidence:g} %"


def summary_tables(summary: dict) -> list:
    """The rich tables of a ``bode`` summary: one per channel pair, with a column for the model
    and one for the data estimate."""
    from rich.table import Table

    files = summary["files"]
    written = ", ".join(p for p in [files["frf"], files["frf_data"], *files["plots"]] if p)
    tables = []
    last = len(summary["pairs"]) - 1
    for k, (pair, s) in enumerate(summary["pairs"].items()):
        m, d = s["model"], s.get("data")
        title = (
            f"{pair} ({s['unit']}): {summary['structure']} model ({summary['model']}, "
            f"ts {summary['ts']:g} s)"
        )
        caption = f"written: {written}" if k == last else None
        table = Table(title=title, title_justify="left", caption=caption, caption_justify="left")
        table.add_column("")
        table.add_column("model")
        if d is not None:
            table.add_column(f"data ({d['method']})")
        modes = ", ".join(
            f"{number(x['fn_hz'])} Hz (zeta {number(x['zeta'], '.3g')})" for x in m["modes"]
        )
        rows = [
            ("peak", _peak(m), _peak(d)),
            ("DC gain", f"{number(m['dc_gain'])} ({number(m['dc_gain_db'], '.1f')} dB)", "-"),
            ("modes", modes or "none", "-"),
            (
                f"coherent band (> {summary['coherence_threshold']:g})",
                "-",
                None if d is None else _bands_text(d["coherent_bands"]),
            ),
            ("band", _band_text(m["band_method"], m["confidence"]), _band(d)),
        ]
        if d is not None and d.get("resolution_hz"):
            rows.append(("resolution", "-", f"{number(d['resolution_hz'])} Hz"))
        if d is not None and _setting(d):
            rows.append(("lag" if d.get("lag") else "segment", "-", _setting(d)))
        for row in rows:
            if d is not None:
                table.add_row(*row)
            elif not row[0].startswith("coherent"):
                table.add_row(*row[:2])
        tables.append(table)
    return tables


def _peak(part: dict | None) -> str:
    if part is None:
        return "-"
    if number(part["peak_hz"]) == "-":
        return "not resolved"
    return f"{number(part['peak_db'], '.2f')} dB at {number(part['peak_hz'])} Hz"


def _setting(d: dict) -> str | None:
    """``5000 samples (from the modes)`` for the segment length or lag of an estimate."""
    value = d.get("nperseg") or d.get("lag")
    if not value:
        return None
    how = {"given": "as given", "record": "from the record length"}.get(
        d.get("setting_from"), f"from the {d.get('setting_from')}"
    )
    return f"{value} samples ({how})"


def _band(part: dict | None) -> str:
    return "-" if part is None else _band_text(part["band_method"], part["confidence"])


def impact_tables(summary: dict) -> list:
    """The rich table of an impact-hammer ``bode`` summary: the hits and the estimate."""
    from rich.table import Table

    table = Table(
        title=f"impact test {summary['data']}: {summary['hits_used']} of "
        f"{len(summary['hits'])} hits used ({summary['estimator']}, {summary['form'] or '-'})",
        title_justify="left",
        caption=f"written: {summary['files']['frf']}",
        caption_justify="left",
    )
    for col in ("hit", "time", "peak force", "used"):
        table.add_column(col)
    for k, h in enumerate(summary["hits"], 1):
        used = "yes" if h["accepted"] else f"no: {h['note']}"
        table.add_row(str(k), f"{number(h['trigger_s'])} s", number(h["peak_force"]), used)
    bands = "; ".join(f"{o}: {_bands_text(b)}" for o, b in summary["coherent_bands"].items())
    tau = summary["exp_window_tau_s"]
    table.add_row("record", f"{summary['record_samples']} samples", "", "")
    table.add_row("resolution", f"{number(summary['resolution_hz'])} Hz", "", "")
    table.add_row("exp. window", "none" if tau is None else f"tau {number(tau)} s", "", "")
    table.add_row(f"coherent (> {summary['coherence_threshold']:g})", bands, "", "")
    return [table]
