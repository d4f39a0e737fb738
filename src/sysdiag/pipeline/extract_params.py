"""``extract-params`` as a pure function of files and config: read, extract, write the params.

The input's artifact kind decides what can be extracted (``TEMPLATES_BY_KIND``):

* a model (``.json``): ``sdof`` -- m, k, c, fn, zeta by the exact pole/gain map and/or the paper's
  FRF reading (:func:`sysdiag.params.sdof.sdof_from_model`) -- or ``modal`` (modes, time constants,
  zeros, delay); the modal analysis (:func:`sysdiag.modal.analysis.modal_analysis`) is always
  stored;
* a frf (``.csv``): ``lscf`` (PolyMAX stabilization chart,
  :func:`sysdiag.modal.analysis.lscf_fit`) or
  ``sdof`` by reading the measured curve (:func:`sysdiag.params.frf_measured.read_frf_sdof`);
* a dataset (``.h5``/``.csv``): ``rigid_stage`` or ``linear`` time-domain templates.

Choices written down here: a frf's band is ``extract_params.band_hz``, else the span of the
coherent runs of a data estimate (the incoherent H1 dip at a lightly damped resonance stays
inside; none is exit 3), else all of a model's response. LSCF intervals are ``value +/- 1.96
spread`` over the stable orders (a stability measure, not a sampling interval); a frf reading's
are the 2.5 / 97.5 percentiles of ``n_boot`` readings drawn from the random error of its
resonance fit and static level or mass line (:mod:`sysdiag.params.frf_measured`). The truth
(``acquire.plant``) is the SDOF plant's m, k, c with fn, zeta derived, or the modal analysis
of the plant discretised at the model's sample time (:mod:`sysdiag.params.truth`); the modal
results are :mod:`sysdiag.params.modal`'s.

The artifact: ``envelope`` (kind ``params``; the input and config files with sha256; the
resolved ``extract_params`` section), ``input``, ``template``, ``parameters`` (``name -> {value,
unit, ci95, std, method}``), ``checks``, ``info`` and, as they apply, ``frf_reading``
(``parameters``, ``readings``, ``checks``), ``modal``, ``lscf``, ``band``, ``truth``, ``plots``.
"""

from __future__ import annotations

import os
from dataclasses import replace
from functools import partial
from pathlib import Path
from types import SimpleNamespace

from sysdiag.artifacts.atomic import (
    CSV_SUFFIXES,
    JSON_SUFFIXES,
    check_output_file,
    check_plot_folder,
    text_writer,
    write_all,
)
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.jsonio import dumps
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.data import Channel
from sysdiag.errors import ConfigError, EstimationError, InputDataError, SysdiagError, UsageError
from sysdiag.params.frf_measured import frf_band, frf_quantity, frf_sdof_parameters, with_path
from sysdiag.params.result import PhysicalParameters
from sysdiag.params.sdof import nonphysical, withhold_nonphysical
from sysdiag.params.truth import plant_modal, sdof_comparison

TEMPLATES_BY_KIND = {
    "model": ("sdof", "modal"),
    "frf": ("sdof", "lscf"),
    "dataset": ("rigid_stage", "linear"),
}
# --- inputs -------------------------------------------------------------------------------------


def read_input(path: str | os.PathLike) -> tuple[str, object, dict]:
    """Read a model, frf or dataset artifact; returns ``(kind, object, envelope)``.

    Raises
    ------
    InputDataError
        A missing file or an artifact of another kind (one line naming the file).
    """
    p = Path(path)
    if not p.is_file():
        raise InputDataError(f"{p}: no such file")
    if p.suffix.lower() in JSON_SUFFIXES:
        from sysdiag.artifacts.model_io import read_model

        return "model", *read_model(p)  # refuses other kinds by their envelope
    from sysdiag.artifacts.uff_io import is_uff_path, read_frf_uff

    if is_uff_path(p):
        fr, _ = read_frf_uff(p)
        return "frf", fr, {}
    if p.suffix.lower() in CSV_SUFFIXES:
        from sysdiag.artifacts.frf_io import CSV_MAGIC, read_frf

        with open(p, "rb") as fh:
            first = fh.readline().decode("utf-8", "replace").strip()
        if first == CSV_MAGIC:
            return "frf", *read_frf(p)
    from sysdiag.artifacts.dataset import DatasetReader

    reader = DatasetReader(p)
    return "dataset", reader.read(), getattr(reader, "envelope", {})


def _check_template(kind: str, template: str, path) -> None:
    if template not in TEMPLATES_BY_KIND[kind]:
        fits = [k for k, v in TEMPLATES_BY_KIND.items() if template in v]
        raise UsageError(
            f"{path}: is a {kind}; template '{template}' needs a {' or '.join(fits)}",
            hint=f"templates for a {kind}: {', '.join(TEMPLATES_BY_KIND[kind])}",
        )


# --- model inputs -------------------------------------------------------------------------------


def _model_result(model, ep, path, cfg) -> dict:
    from sysdiag.modal.analysis import modal_analysis
    from sysdiag.params.modal import modal_parameters, pole_zero_data, require_mode
    from sysdiag.params.sdof import sdof_from_model

    if not (ep.output < model.n_outputs and ep.input < model.n_inputs):
        raise InputDataError(f"{path}: channel pair y{ep.output + 1}/u{ep.input + 1} not in model")
    report = modal_analysis(model)
    res = {"modal": report.to_dict(), "pole_zero": pole_zero_data(report)}
    if ep.template == "modal":
        res["primary"] = modal_parameters(model, report, ep.output, ep.input)
        res["truth_modal"] = plant_modal(cfg.acquire.plant, model, model.ts)
        return res
    require_mode(report, f"{model.outputs[ep.output].name}/{model.inputs[ep.input].name}", path)
    model = _with_config_quantity(model, ep.output, cfg, path)
    methods = ["model", "frf-reading"] if ep.method == "both" else [ep.method]
    found = {}
    for method in methods:
        try:
            found[method] = sdof_from_model(
                model, ep.quantity, method, ep.input, ep.output, ep.peak_relation
            )
        except SysdiagError as exc:
            raise with_path(exc, path) from exc
    _require_physical(found[methods[0]], path)
    for method in methods[1:]:
        withhold_nonphysical(found[method])
    res["primary"] = found[methods[0]]
    res["frf_reading"] = found.get("frf-reading")
    res["quantity"] = res["primary"].info["quantity"]
    return res


def _with_config_quantity(model, i: int, cfg, path):
    """The model with its output's quantity from the config's ``system.outputs`` when the
    model does not say (a channel of the same name); a contradiction is exit 2."""
    ch = model.outputs[i]
    spec = next((c for c in cfg.system.outputs if c.name == ch.name), None)
    if spec is None or spec.quantity == "other" or spec.quantity == ch.quantity:
        return model
    if ch.quantity != "other":
        raise InputDataError(
            f"{path}: the model's output '{ch.name}' measures {ch.quantity}, the config's "
            f"system.outputs says {spec.quantity}",
            hint=f"correct the quantity of output '{ch.name}' in the config's system.outputs",
        )
    outputs = list(model.outputs)
    outputs[i] = replace(ch, quantity=spec.quantity)
    return replace(model, outputs=outputs)


def _require_physical(params: PhysicalParameters, path) -> None:
    """Exit 3 when the result's m, k, c, fn or zeta is not finite or not positive."""
    bad = nonphysical(params)
    if bad:
        method = params.parameters[next(iter(bad))]["method"]
        raise EstimationError(
            f"{path}: not a physical spring-mass-damper by the {method}: {', '.join(bad.values())}",
            hint=f"check that the output measures {params.info.get('quantity')} (--quantity) "
            "and that the channel pair has a stable, underdamped mode",
        )


# --- frf inputs ---------------------------------------------------------------------------------


def _smoothing(fr):
    """The smoothing of a data estimate (its lag kernel from the frf's settings) for LSCF to
    undo; None for a model's response or an estimate without one (periodic)."""
    from sysdiag.frequency.resolution import estimate_lag_kernel
    from sysdiag.modal.lsfd import Smoothing

    kernel = estimate_lag_kernel(fr.method, fr.info) if fr.ts else None
    return None if kernel is None else Smoothing(kernel, float(fr.ts))


def _frf_result(fr, ep, path, cfg) -> dict:
    from sysdiag.modal.analysis import lscf_fit, stabilization_chart_data
    from sysdiag.params.modal import lscf_parameters

    if not (ep.output < fr.n_outputs and ep.input < fr.n_inputs):
        raise InputDataError(f"{path}: channel pair y{ep.output + 1}/u{ep.input + 1} not in frf")
    from sysdiag.frequency.forms import FORM_QUANTITY

    form = fr.info.get("form")
    if ep.template == "sdof" and ep.quantity is None and form in FORM_QUANTITY:
        # a converted or UFF frf says its form; its output names may not
        ep = ep.model_copy(update={"quantity": FORM_QUANTITY[form]})
    band, band_from = frf_band(fr, ep, path)
    sel = (fr.freq_hz >= band[0]) & (fr.freq_hz <= band[1])
    res: dict = {"band": {"band_hz": list(band), "from": band_from}}
    if ep.template == "sdof":
        if ep.method == "model":
            raise UsageError(
                f"{path}: is a frf; the 'model' method needs a model artifact",
                hint="use --method frf-reading for a frf",
            )
        res["quantity"] = frf_quantity(fr, ep, cfg, path)
        res["primary"] = frf_sdof_parameters(fr, ep, sel, res["quantity"])
        _require_physical(res["primary"], path)
        res["frf_reading"] = res["primary"]
        return res
    try:
        lscf = lscf_fit(
            fr.freq_hz,
            fr.response,
            band=band,
            orders=range(ep.orders[0], ep.orders[1] + 1),
            smoothing=_smoothing(fr),
        )
    except SysdiagError as exc:
        raise with_path(exc, path) from exc
    if not lscf.selected:
        raise EstimationError(
            f"{path}: LSCF found no pole stable over {lscf.min_orders} or more orders in "
            f"{band[0]:g}-{band[1]:g} Hz",
            hint="widen the band, raise extract_params.orders, or check the frf's coherence",
        )
    from sysdiag.frequency.impact import correct_selected_modes
    from sysdiag.modal.mac import auto_mac, mac_table, shapes_from_lscf

    # an impact estimate's exponential window added damping: take it off the modes
    lscf.selected = correct_selected_modes(lscf.selected, fr.info.get("exp_window_tau_s"))
    res["primary"] = lscf_parameters(lscf)
    res["lscf"] = {k: v for k, v in lscf.to_dict().items() if k != "poles"}
    if fr.n_outputs * fr.n_inputs > 1:
        labels = [f"{m['freq_hz']:.4g} Hz" for m in lscf.selected]
        table = mac_table(auto_mac(shapes_from_lscf(lscf.selected)), labels, labels)
        res["mac"] = {**table, "title": "AutoMAC of the LSCF mode shapes"}
    res["chart"] = stabilization_chart_data(lscf)
    if fr.ts:
        res["truth_modal"] = plant_modal(
            cfg.acquire.plant,
            SimpleNamespace(
                inputs=[Channel(n, role="input") for n in fr.inputs],
                outputs=[Channel(n) for n in fr.outputs],
            ),
            float(fr.ts),
        )
    return res


# --- dataset inputs -----------------------------------------------------------------------------


def _dataset_result(data, ep, path, cfg) -> dict:
    from sysdiag.params.sdof import (
        bootstrap_intervals,
        linear_template_from_data,
        rigid_stage_from_data,
    )

    zoh = ep.zoh_inputs if ep.zoh_inputs is not None else "simulation" in data.meta
    if ep.quantity and not any(c.quantity == ep.quantity for c in data.outputs):
        have = ", ".join(f"{c.name} ({c.quantity})" for c in data.outputs)
        raise InputDataError(
            f"{path}: no output channel measures {ep.quantity} (outputs: {have})",
            hint="set --quantity to what the dataset measures",
        )
    if ep.template == "rigid_stage":
        fit = partial(rigid_stage_from_data, cutoff_hz=ep.cutoff_hz, zoh_inputs=zoh)
    elif ep.equation:
        fit = partial(
            linear_template_from_data,
            regressors=ep.equation,
            cutoff_hz=ep.cutoff_hz,
            zoh_inputs=zoh,
        )
    else:
        raise ConfigError(
            "extract_params.equation: the linear template needs an equation",
            hint="e.g. --set 'extract_params.equation=force = m*d2(x)/dt2 + c*d(x)/dt + k*x'",
        )
    try:
        if ep.interval == "bootstrap":
            primary = bootstrap_intervals(fit, data, ep.n_boot, ep.segments, ep.seed)
        else:
            primary = fit(data)
    except SysdiagError as exc:
        raise with_path(exc, path) from exc
    return {"primary": primary}


# --- the command --------------------------------------------------------------------------------


def _plots(res: dict, plot_dir: Path | None, stem: str) -> list[tuple[Path, object]]:
    """``(path, render(tmp_path))`` of each plot that applies."""
    if plot_dir is None:
        return []
    from sysdiag.plotting import modal as pm
    from sysdiag.plotting.mac import plot_mac

    specs = (
        ("pole_zero", "pole_zero", pm.plot_pole_zero),
        ("chart", "stabilization", pm.plot_stabilization),
        ("mac", "mac", plot_mac),
    )
    return [
        (plot_dir / f"{stem}_{name}.png", partial(draw, res[key], fmt="png"))
        for key, name, draw in specs
        if key in res
    ]


def _payload(res: dict, kind: str, path, ep, cfg) -> dict:
    primary: PhysicalParameters = res["primary"]
    payload = {
        "input": {"path": Path(path).as_posix(), "kind": kind},
        "template": ep.template,
        **{k: v for k, v in primary.to_dict().items() if k != "template"},
    }
    for key in ("quantity", "modal", "lscf", "band", "mac"):
        if key in res:
            payload[key] = res[key]
    if ep.template == "sdof":
        payload["method"] = ep.method if kind == "model" else "frf-reading"
    fr = res.get("frf_reading")
    if fr is not None:
        readings = fr.info.get("readings", {})
        payload["frf_reading"] = {
            "parameters": fr.parameters,
            "readings": readings,
            "checks": fr.checks,
        }
    truth = None
    if ep.template in ("sdof", "linear", "rigid_stage"):
        truth, checks = sdof_comparison(cfg.acquire.plant, primary, fr, res.get("quantity"))
        payload["checks"] += checks
    if truth is not None:
        payload["truth"] = truth
    elif res.get("truth_modal") is not None:
        payload["truth"] = {
            "source": "modal analysis of acquire.plant discretised at ts",
            "modal": res["truth_modal"],
        }
    if kind != "dataset" and ep.interval == "bootstrap":
        payload["checks"].append("interval 'bootstrap' applies to datasets: not used here")
    if kind == "model" and ep.band_hz is not None:
        payload["checks"].append("extract_params.band_hz applies to a frf: ignored for a model")
    return payload


def run_extract_params(
    cfg: SysdiagConfig,
    input_path: str | os.PathLike,
    out_path: str | os.PathLike,
    config_path: str | os.PathLike | None = None,
    plot_dir: str | os.PathLike | None = None,
) -> dict:
    """Extract physical or modal parameters from one artifact and write the params artifact.

    Parameters
    ----------
    cfg : SysdiagConfig
        Validated config; its ``extract_params`` section (and ``acquire.plant`` as the truth,
        ``system`` for the channels' quantities) is used.
    input_path : path-like
        A model, frf or dataset artifact.
    out_path : path-like
        The params artifact (.json).
    config_path : path-like, optional
        Recorded in the envelope.
    plot_dir : path-like, optional
        Folder for the PNGs: ``<stem>_pole_zero.png`` (a model), ``<stem>_stabilization.png``
        (lscf); created if missing (its parent must exist).

    Returns
    -------
    dict
        ``payload`` (the artifact's content, envelope included), ``kind`` of the input,
        ``plots`` (paths written) and ``warnings``.

    Raises
    ------
    UsageError
        Wrong artifact kind, a template that does not fit the input, a quantity that is
        unknown or contradicts the input's output channel (its quantity or unit, or the
        config's ``system.outputs``), bad output paths (exit 2).
    EstimationError
        No oscillatory mode for m, k, c, no coherent band or no stable LSCF mode, or an SDOF
        result (the first method asked for) with m, k, c, fn or zeta not positive and finite
        (exit 3; a side-by-side frf reading withholds such values, with a note).
    """
    out = check_output_file(out_path, JSON_SUFFIXES, "a params artifact")
    pdir = None if plot_dir is None else check_plot_folder(plot_dir)
    ep = cfg.extract_params
    kind, obj, _ = read_input(input_path)
    _check_template(kind, ep.template, input_path)
    compute = {"model": _model_result, "frf": _frf_result, "dataset": _dataset_result}[kind]
    res = compute(obj, ep, input_path, cfg)
    resolved = ep.model_copy(update={"quantity": res.get("quantity", ep.quantity)})
    inputs = [input_path, config_path]
    payload = {
        "envelope": make_envelope(
            "params", inputs, {"extract_params": dump_section(resolved)}, ep.seed
        ),
        **_payload(res, kind, input_path, ep, cfg),
    }
    warnings = []
    plots = _plots(res, pdir, out.stem)
    if pdir is not None and not plots:
        warnings.append(f"--plot: no plot for the {ep.template} template of a {kind}")
    if plots:
        payload["plots"] = [p.as_posix() for p, _ in plots]
    # The plots and the artifact, all or none; a plot folder made for them goes on failure.
    write_all([*plots, (out, text_writer(dumps(payload)))], folder=pdir if plots else None)
    return {"payload": payload, "kind": kind, "plots": [p for p, _ in plots], "warnings": warnings}
