"""``bode --method impact`` without a model: a hammer-test record in, the impact FRF out.

The dataset's first input is the hammer force and its outputs the responses
(:func:`sysdiag.frequency.impact.impact_response`). The FRF (in its native form, or in
``--form``) is written as a frf artifact (``.csv``, role ``data``) or as UFF58 (``.uff``: the
FRF, the coherence and the force and response auto spectra). Rejected hits are warnings.
"""

from __future__ import annotations

import os
from pathlib import Path

from sysdiag.artifacts.atomic import text_writer, write_all
from sysdiag.artifacts.dataset import read_dataset
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.frf_io import check_frf_path, format_frf_csv
from sysdiag.artifacts.uff_io import check_uff_path, frf_datasets, is_uff_path, uff_writer
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.errors import ConfigError, EstimationError
from sysdiag.frequency.report import coherent_band


def check_frf_output(out_path) -> Path:
    """A frf output as ``.csv`` (frf artifact) or ``.uff``/``.unv`` (UFF58)."""
    return check_uff_path(out_path) if is_uff_path(out_path) else check_frf_path(out_path)


def frf_writer(fr, envelope: dict, out_path, role: str, companion=None, auto_spectra=None):
    """The writer of a frf output in the format its suffix names."""
    if is_uff_path(out_path):
        return uff_writer(frf_datasets(fr, auto_spectra))
    return text_writer(format_frf_csv(fr, envelope, role, companion))


def run_impact(
    cfg: SysdiagConfig,
    data_paths,
    out_path: str | os.PathLike,
    form: str | None = None,
) -> dict:
    """Hits found, windowed and averaged into an FRF; the FRF written.

    Parameters
    ----------
    cfg : SysdiagConfig
        Its ``bode.impact`` settings and ``bode.impact_estimator``.
    data_paths : list of path-like
        One dataset of hits.
    out_path : path-like
        ``.csv`` (frf artifact) or ``.uff``.
    form : str, optional
        Receptance, mobility or accelerance (default: the outputs' own).

    Returns
    -------
    dict
        ``data_fr``, ``summary`` (JSON-ready) and ``warnings``.

    Raises
    ------
    ConfigError
        Not exactly one dataset.
    EstimationError
        No usable hit.
    """
    from sysdiag.frequency.forms import convert_form
    from sysdiag.frequency.impact import impact_response

    if len(data_paths) != 1:
        raise ConfigError(
            f"the impact method reads the hits of one dataset, got {len(data_paths)}",
            hint="give one --data with all the hits",
        )
    check_frf_output(out_path)
    bcfg = cfg.bode
    data = read_dataset(data_paths[0])
    fr, result, spectra = impact_response(data, bcfg.impact, bcfg.impact_estimator)
    if form is not None:
        fr = convert_form(fr, form)
    envelope = make_envelope("frf", [*data_paths], {"bode": dump_section(bcfg)}, seed=bcfg.seed)
    write_all([(out_path, frf_writer(fr, envelope, out_path, "data", None, spectra))])
    warnings = list(result.notes)
    bands = []
    for i, out in enumerate(fr.outputs):
        try:
            bands.append(
                [
                    list(b)
                    for b in coherent_band(
                        fr, bcfg.coherence_threshold, i, bcfg.coherence_min_points
                    )
                ]
            )
        except EstimationError as exc:
            bands.append([])
            warnings.append(f"output {out}: {exc.one_line()}")
    summary = {
        "data": Path(data_paths[0]).as_posix(),
        "method": "impact",
        "estimator": bcfg.impact_estimator,
        "form": fr.info.get("form"),
        "ts": data.ts,
        "hits": [h.to_dict(data.ts) for h in result.hits],
        "hits_used": result.spectra.n_hits,
        "record_samples": fr.info["record_samples"],
        "resolution_hz": float(fr.freq_hz[1] - fr.freq_hz[0]),
        "exp_window_tau_s": result.spectra.tau,
        "coherent_bands": dict(zip(fr.outputs, bands, strict=True)),
        "coherence_threshold": bcfg.coherence_threshold,
        "files": {"frf": Path(out_path).as_posix()},
        "warnings": warnings,
    }
    return {"data_fr": fr, "summary": summary, "warnings": warnings}
