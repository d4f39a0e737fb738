"""``extract-params`` as a pure function of files and config: read, extract, write the params.

The input's artifact kind decides what can be extracted (``TEMPLATES_BY_KIND``):

* a model (``.json``): ``sdof`` -- m, k, c, fn, zeta by the exact pole/gain map and/or the paper's
  FRF reading (:func:`sysdiag.params.sdof.sdof_from_model`) -- or ``modal`` (modes, time constants,
  zeros, delay); the modal analysis (:func:`sysdiag.modal.analysis.modal_analysis`) is always
  stored;
* a frf (``.csv``): ``lscf`` (PolyMAX stabilization chart,
  :func:`sysdiag.modal.analysis.lscf_fit`) or
  ``sdof`` by reading the measured curve (:func:`read_frf_sdof`);
* a dataset (``.h5``/``.csv``): ``rigid_stage`` or ``linear`` time-domain templates.

Choices written down here: a frf's band is ``extract_params.band_hz``, else the span of the
coherent runs of a data estimate (the incoherent H1 dip at a lightly damped resonance stays
inside; none is exit 3), else all of a model's response. LSCF intervals are ``value +/- 1.96
spread`` over the stable orders (a stability measure, not a sampling interval); a frf reading's
are the 2.5 / 97.5 percentiles of ``n_boot`` readings of the frf redrawn from its random-error
band. The truth (``acquire.plant``) is the SDOF plant's m, k, c with fn, zeta derived, or the
modal analysis of the plant discretised at the model's sample time.

The artifact: ``envelope`` (kind ``params``; the input and config files with sha256; the
resolved ``extract_params`` section), ``input``, ``template``, ``parameters`` (``name -> {value,
unit, ci95, std, method}``), ``checks``, ``info`` and, as they apply, ``frf_reading``
(``parameters``, ``readings``, ``checks``), ``modal``, ``lscf``, ``band``, ``truth``, ``plots``.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
from functools import partial
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from sysdiag.artifacts.atomic import atomic_output, check_output_path, check_plot_folder
from sysdiag.artifacts.envelope import make_envelope
from sysdiag.artifacts.jsonio import dumps
from sysdiag.config.schema import SysdiagConfig, dump_section
from sysdiag.data import Channel
from sysdiag.errors import (
    ConfigError,
    EstimationError,
    InputDataError,
    OutputPathError,
    SysdiagError,
    UsageError,
)
from sysdiag.model.delta import delta_method
from sysdiag.params.frf_measured import (
    SDOF_NAMES,
    frf_band,
    frf_quantity,
    frf_sdof_parameters,
    with_path,
)
from sysdiag.params.result import PhysicalParameters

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
    if p.suffix.lower() == ".json":
        from sysdiag.artifacts.model_io import read_model

        return "model", *read_model(p)  # refuses other kinds by their envelope
    if p.suffix.lower() == ".csv":
        with open(p, "rb") as fh:
            first = fh.readline().decode("utf-8", "replace").strip()
        if first == "# sysdiag-frf":
            from sysdiag.artifacts.frf_io import read_frf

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


# --- truth --------------------------------------------------------------------------------------


def sdof_truth(cfg: SysdiagConfig) -> dict | None:
    """m, k, c of the config's SDOF plant with fn, zeta, wn and the compliance derived."""
    plant = cfg.acquire.plant
    if plant is None or getattr(plant, "type", None) != "sdof":
        return None
    m, k, c = float(plant.m), float(plant.k), float(plant.c)
    wn = math.sqrt(k / m)
    fn, zeta = wn / (2 * math.pi), c / (2 * math.sqrt(k * m))
    values = dict(zip(SDOF_NAMES, (m, k, c, fn, zeta, wn, 1 / k), strict=True))
    return {"source": "acquire.plant (sdof)", "output": plant.output, "values": values}


def plant_modal(cfg: SysdiagConfig, like, ts: float) -> dict | None:
    """Modal analysis of the config's plant discretised at ``ts`` (channels of ``like``)."""
    if cfg.acquire.plant is None:
        return None
    from sysdiag.modal.analysis import modal_analysis
    from sysdiag.model.types import Model, StateSpaceBlock
    from sysdiag.plants.simulate import discretize

    try:
        d = discretize(cfg.acquire.plant, ts)
        truth = Model("ss", ts, like.inputs, like.outputs, ss=StateSpaceBlock(d.A, d.B, d.C, d.D))
        return modal_analysis(truth, uncertainty=False).to_dict()
    except (SysdiagError, ValueError, IndexError):
        return None  # a plant of other channels or sample time: no truth to compare with


def _error_percent(params: dict, values: dict) -> dict:
    return {
        n: 100.0 * (p["value"] - values[n]) / values[n]
        for n, p in params.items()
        if n in values and values[n] and p["value"] is not None
    }


# --- model inputs -------------------------------------------------------------------------------


def pole_zero_data(report) -> dict:
    """Poles, zeros and non-minimum-phase flags per channel pair of a modal report."""
    pairs = {}
    for name, ch in report.channels.items():
        poles = []
        for m in ch.modes:
            z = complex(*m["pole_z"])
            poles += [z, z.conjugate()]
        poles += [complex(p["pole_z"]) for p in ch.real_poles] + [0j] * ch.poles_at_origin
        zeros = [complex(*z["zero_z"]) for z in ch.zeros]
        nmp = [any(f.startswith("non-minimum") for f in z["flags"]) for z in ch.zeros]
        pairs[name] = {
            "poles": [[p.real, p.imag] for p in poles],
            "zeros": [[z.real, z.imag] for z in zeros],
            "non_minimum_phase": nmp,
        }
    return {"ts": report.ts, "pairs": pairs}


def modal_parameters(model, report, i: int = 0, j: int = 0) -> PhysicalParameters:
    """Modes (fn, zeta), real-pole time constants (delta-method std) and delay of one pair."""
    ch = report.channels[f"{model.outputs[i].name}/{model.inputs[j].name}"]
    out = PhysicalParameters(template="modal", checks=list(ch.flags))
    label = "pole map s = ln(z) / ts"
    for k, m in enumerate(ch.modes, 1):
        out.add(f"mode{k}_fn_hz", m["freq_hz"], "Hz", m["freq_std_hz"], label)
        out.add(f"mode{k}_zeta", m["damping_ratio"], "", m["damping_std"], label)
    lags = [p for p in ch.real_poles if p["tau_s"] is not None]
    nominal = np.array([p["pole_z"] for p in lags])

    def taus(mdl) -> np.ndarray:
        roots = np.roots(np.asarray(mdl.transfer(i, j)[1], dtype=float))
        near = [roots[np.argmin(np.abs(roots - z))].real for z in nominal]
        return np.array([model.ts / abs(math.log(abs(z))) for z in near])

    if lags:
        values, cov = delta_method(model, taus)
        std = np.sqrt(np.clip(np.diag(cov), 0, None)) if cov is not None else [None] * len(lags)
        for k, (v, s) in enumerate(zip(values, std, strict=True), 1):
            out.add(f"pole{k}_tau_s", v, "s", s, "tau = ts / |ln z|")
    out.add("delay_s", ch.delay_s, "s", None, "leading zero Markov parameters")
    out.info = {"pair": ch.pair, "delay_samples": ch.delay_samples}
    return out


def _require_mode(model, report, ep, path) -> None:
    name = f"{model.outputs[ep.output].name}/{model.inputs[ep.input].name}"
    ch = report.channels.get(name)
    if ch is not None and not ch.modes:
        real = ", ".join(f"{p['pole_z']:.4g}" for p in ch.real_poles) or "none"
        raise EstimationError(
            f"{path}: no oscillatory pole pair in {name}: the model is not a spring-mass-damper "
            f"(real poles: {real}), so m, k and c are undefined",
            hint="identify a model with a complex pole pair (e.g. nf = 2) or use --template modal",
        )


def _model_result(model, ep, path, cfg) -> dict:
    from sysdiag.modal.analysis import modal_analysis
    from sysdiag.params.sdof import sdof_from_model

    if not (ep.output < model.n_outputs and ep.input < model.n_inputs):
        raise InputDataError(f"{path}: channel pair y{ep.output + 1}/u{ep.input + 1} not in model")
    report = modal_analysis(model)
    res = {"modal": report.to_dict(), "pole_zero": pole_zero_data(report)}
    if ep.template == "modal":
        res["primary"] = modal_parameters(model, report, ep.output, ep.input)
        res["truth_modal"] = plant_modal(cfg, model, model.ts)
        return res
    _require_mode(model, report, ep, path)
    methods = ["model", "frf-reading"] if ep.method == "both" else [ep.method]
    found = {}
    for method in methods:
        try:
            found[method] = sdof_from_model(
                model, ep.quantity, method, ep.input, ep.output, ep.peak_relation
            )
        except SysdiagError as exc:
            raise with_path(exc, path) from exc
    res["primary"] = found[methods[0]]
    res["frf_reading"] = found.get("frf-reading")
    res["quantity"] = res["primary"].info["quantity"]
    return res


# --- frf inputs ---------------------------------------------------------------------------------


def _frf_result(fr, ep, path, cfg) -> dict:
    from sysdiag.modal.analysis import lscf_fit, stabilization_chart_data

    if not (ep.output < fr.n_outputs and ep.input < fr.n_inputs):
        raise InputDataError(f"{path}: channel pair y{ep.output + 1}/u{ep.input + 1} not in frf")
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
        res["frf_reading"] = res["primary"]
        return res
    try:
        lscf = lscf_fit(
            fr.freq_hz, fr.response, band=band, orders=range(ep.orders[0], ep.orders[1] + 1)
        )
    except SysdiagError as exc:
        raise with_path(exc, path) from exc
    if not lscf.selected:
        raise EstimationError(
            f"{path}: LSCF found no pole stable over {lscf.min_orders} or more orders in "
            f"{band[0]:g}-{band[1]:g} Hz",
            hint="widen the band, raise extract_params.orders, or check the frf's coherence",
        )
    out = PhysicalParameters(template="lscf")
    label = "lscf (interval from the spread over the stable orders)"
    for k, m in enumerate(lscf.selected, 1):
        out.add(f"mode{k}_fn_hz", m["freq_hz"], "Hz", m["freq_spread_hz"], label)
        out.add(f"mode{k}_zeta", m["damping_ratio"], "", m["damping_spread"], label)
    res["primary"] = out
    res["lscf"] = {k: v for k, v in lscf.to_dict().items() if k != "poles"}
    res["chart"] = stabilization_chart_data(lscf)
    if fr.ts:
        res["truth_modal"] = plant_modal(
            cfg,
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


def _check_plot_dir(plot_dir) -> Path | None:
    return None if plot_dir is None else check_plot_folder(plot_dir)


def _plots(res: dict, plot_dir: Path | None, stem: str) -> list[tuple[Path, object]]:
    """``(path, render(tmp_path))`` of each plot that applies."""
    if plot_dir is None:
        return []
    from sysdiag.plotting import modal as pm

    specs = (
        ("pole_zero", "pole_zero", pm.plot_pole_zero),
        ("chart", "stabilization", pm.plot_stabilization),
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
    for key in ("quantity", "modal", "lscf", "band"):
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
    truth = sdof_truth(cfg) if ep.template in ("sdof", "linear", "rigid_stage") else None
    if truth is not None and any(n in primary.parameters for n in truth["values"]):
        truth["error_percent"] = {"parameters": _error_percent(primary.parameters, truth["values"])}
        if fr is not None and fr is not primary:
            truth["error_percent"]["frf_reading"] = _error_percent(fr.parameters, truth["values"])
        if res.get("quantity") and truth["output"] != res["quantity"]:
            payload["checks"].append(
                f"truth from acquire.plant measured {truth['output']}, the "
                f"template read {res['quantity']}"
            )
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
        Wrong artifact kind, a template that does not fit the input, a quantity that
        contradicts the input's output channel, bad output paths (exit 2).
    EstimationError
        No oscillatory mode for m, k, c, no coherent band or no stable LSCF mode (exit 3).
    """
    out = check_output_path(out_path)
    if out.suffix.lower() != ".json":
        raise OutputPathError(f"{out}: a params artifact is written as .json")
    pdir = _check_plot_dir(plot_dir)
    ep = cfg.extract_params
    kind, obj, _ = read_input(input_path)
    _check_template(kind, ep.template, input_path)
    compute = {"model": _model_result, "frf": _frf_result, "dataset": _dataset_result}[kind]
    res = compute(obj, ep, input_path, cfg)
    resolved = ep.model_copy(update={"quantity": res.get("quantity", ep.quantity)})
    inputs = [input_path, *([config_path] if config_path else [])]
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
    _write_all(out, dumps(payload), plots, pdir)
    return {"payload": payload, "kind": kind, "plots": [p for p, _ in plots], "warnings": warnings}


def _write_all(out: Path, text: str, plots, pdir: Path | None) -> None:
    """Write the plots and the artifact; on any failure none of them (nor a new folder) stays."""
    created = pdir is not None and bool(plots) and not pdir.exists()
    if created:
        pdir.mkdir()
    try:
        with contextlib.ExitStack() as stack:
            temps = [(stack.enter_context(atomic_output(p)), render) for p, render in plots]
            tmp_out = stack.enter_context(atomic_output(out))
            for tmp, render in temps:
                render(tmp)
            with open(tmp_out, "w", encoding="utf-8", newline="\n") as fh:
                fh.write(text)
    except BaseException:
        if created:
            shutil.rmtree(pdir, ignore_errors=True)
        raise
