"""The report's sections of the experiment and the model: datasets, models, physical
parameters, Bode plots, and the envelope every artifact carries.

Each reader takes one artifact (path, label relative to the run folder, the PNGs found) and
returns a plain dict for the template; numbers stay numbers (the template formats them).
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np

from sysdiag.artifacts.dataset import DatasetReader
from sysdiag.artifacts.frf_io import read_frf
from sysdiag.artifacts.model_io import read_artifact_json, read_model
from sysdiag.data import column_name
from sysdiag.model.poles import pole_modes
from sysdiag.report import figures

#: A zero within this relative distance of the unit circle is reported as on it (a sampling or
#: differentiating zero, whose estimate scatters to either side), not as non-minimum-phase.
UNIT_CIRCLE_RTOL = 0.01


def envelope_summary(envelope: dict) -> dict:
    """The envelope as the folded-away table shows it (config as indented JSON text)."""
    return {
        "kind": envelope.get("kind"),
        "sysdiag_version": envelope.get("sysdiag_version"),
        "schema_version": envelope.get("schema_version"),
        "seed": envelope.get("seed"),
        "inputs": list(envelope.get("inputs") or []),
        "config": json.dumps(envelope.get("config") or {}, indent=2, sort_keys=True),
        "config_raw": envelope.get("config") or {},
    }


def fid(label: str, suffix: str) -> str:
    """A figure id from an artifact's label (unique per label and suffix)."""
    safe = "".join(c if c.isalnum() else "-" for c in label)
    return f"fig-{safe}-{suffix}"


def inline_png(pngs: dict, label: str) -> dict | None:
    """``{"label", "src"}`` (a data URL) of one PNG within the budget, else None (noted)."""
    path = pngs["files"].get(label)
    if path is None:
        return None
    size = path.stat().st_size
    if size > pngs["left"]:
        pngs["skipped"].append(label)
        return None
    pngs["left"] -= size
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return {"label": label, "src": f"data:image/png;base64,{data}"}


def plots_named(pngs: dict, names) -> list[dict]:
    """The inlined PNGs an artifact lists (``files.plots``), matched by folder and file name
    (the artifact records them relative to where the command ran)."""
    out = []
    for name in names or []:
        want = Path(name)
        candidates = [label for label in pngs["files"] if Path(label).name == want.name]
        best = [c for c in candidates if Path(c).parent.name == want.parent.name] or candidates
        if best:
            img = inline_png(pngs, best[0])
            if img is not None:
                out.append(img)
    return out


def dataset_section(path: Path, label: str, pngs: dict) -> dict:
    """A dataset: channels, length, sample time, excitation summary and a time plot."""
    reader = DatasetReader(path)
    data = reader.read()
    t = data.time
    signals = list((data.meta or {}).get("signals") or [])
    sim = (data.meta or {}).get("simulation") or {}
    channels = [c.to_dict() for c in data.inputs + data.outputs]
    figs = []
    for role, chans, values in (("input", data.inputs, data.u), ("output", data.outputs, data.y)):
        if not chans:
            continue
        series = [
            (f"{c.name} ({c.unit})" if c.unit else c.name, values[:, k])
            for k, c in enumerate(chans)
        ]
        units = sorted({c.unit for c in chans})
        ylabel = f"{role} ({', '.join(u for u in units if u)})" if any(units) else role
        figs.append(figures.time_figure(fid(label, role), f"{label}: {role}s", t, series, ylabel))
    return {
        "path": label,
        "format": reader.format,
        "n_samples": data.n_samples,
        "ts": data.ts,
        "duration": data.n_samples * data.ts,
        "t0": float(t[0]),
        "channels": channels,
        "signals": signals,
        "faults": list(sim.get("faults") or []),
        "snr_db": (sim.get("noise") or {}).get("snr_db"),
        "figures": figs,
        "envelope": envelope_summary(reader.envelope or {}),
    }


def orders_label(structure: str, orders) -> str:
    """``"OE nb=3 nf=2 nk=0"``: nb and nk always, na/nc/nd/nf when nonzero, per output."""
    name = structure.upper()
    if isinstance(orders, dict):
        return f"{name} " + " ".join(f"{k}={v}" for k, v in sorted(orders.items()))
    parts = []
    for block in orders:
        keys = []
        for key in ("na", "nb", "nc", "nd", "nf", "nk"):
            value = block.get(key, 0)
            values = value if isinstance(value, list) else [value]
            if key in ("nb", "nk") or any(values):
                keys.append(f"{key}={','.join(str(int(v)) for v in values)}")
        parts.append(" ".join(keys))
    return f"{name} " + "; ".join(parts)


def model_section(path: Path, label: str, pngs: dict) -> dict:
    """A model: structure, orders, fit, and per channel pair its poles (fn, zeta) and zeros."""
    read_model(path)  # the same checks as every command that reads a model
    payload = read_artifact_json(path, "model")
    ts = float(payload["ts"])
    fit = payload.get("fit") or {}
    pairs = []
    for pair, pz in sorted((payload.get("channel_pairs") or {}).items()):
        z = np.array([complex(re, im) for re, im in pz.get("poles", [])], dtype=complex)
        modes = pole_modes(z, ts)
        poles = [
            {
                "re": p.real,
                "im": p.imag,
                "radius": abs(p),
                "fn_hz": float(fn),
                "zeta": float(zt),
                "stable": bool(abs(p) < 1.0),
            }
            for p, fn, zt in zip(z, modes.fn_hz, modes.zeta, strict=True)
            if p.imag >= 0  # one of each conjugate pair
        ]
        zeros = []
        for re, im in pz.get("zeros", []):
            r = abs(complex(re, im))
            if im >= 0:
                zeros.append(
                    {
                        "re": re,
                        "im": im,
                        "radius": r,
                        "on_circle": abs(r - 1.0) <= UNIT_CIRCLE_RTOL,
                        "nmp": r > 1.0 + UNIT_CIRCLE_RTOL,
                    }
                )
        pairs.append(
            {"pair": pair, "poles": poles, "zeros": zeros, "n_nmp": sum(zz["nmp"] for zz in zeros)}
        )
    return {
        "path": label,
        "structure": payload["structure"],
        "orders": orders_label(payload["structure"], payload["orders"]),
        "ts": ts,
        "inputs": payload.get("inputs", []),
        "outputs": payload.get("outputs", []),
        "fit_percent": fit.get("fit_percent"),
        "fit_basis": fit.get("fit_percent_basis"),
        "n_params": fit.get("n_params", len(payload["parameters"].get("names", []))),
        "n_samples": fit.get("n_samples"),
        "noise_variance": payload.get("noise_variance"),
        "aic": fit.get("aic"),
        "converged": payload.get("converged"),
        "iterations": payload.get("iterations"),
        "pairs": pairs,
        "envelope": envelope_summary(payload["envelope"]),
    }


def params_section(path: Path, label: str, pngs: dict) -> dict:
    """Physical parameters with 95 % intervals, beside the truth when the run knows it."""
    payload = read_artifact_json(path, "params")
    truth = payload.get("truth") or {}
    tables = [("model", payload.get("parameters") or {}, "parameters")]
    reading = (payload.get("frf_reading") or {}).get("parameters")
    if reading:
        tables.append(("FRF reading", reading, "frf_reading"))
    out = []
    for title, params, key in tables:
        errors = (truth.get("error_percent") or {}).get(key) or {}
        rows = []
        for name, p in params.items():
            ci = p.get("ci95") or [None, None]
            rows.append(
                {
                    "name": name,
                    "value": p.get("value"),
                    "unit": p.get("unit", ""),
                    "low": ci[0],
                    "high": ci[1],
                    "std": p.get("std"),
                    "truth": (truth.get("values") or {}).get(name),
                    "error_percent": errors.get(name),
                    "method": p.get("method", ""),
                }
            )
        out.append({"title": title, "rows": rows})
    return {
        "path": label,
        "template": payload.get("template"),
        "quantity": payload.get("quantity"),
        "tables": out,
        "has_truth": bool(truth.get("values")),
        "truth_source": truth.get("source"),
        "checks": list(payload.get("checks") or []),
        "images": plots_named(pngs, payload.get("plots")),
        "envelope": envelope_summary(payload["envelope"]),
    }


def other_section(path: Path, label: str, pngs: dict) -> dict:
    """An artifact of another kind (the fleet summary): its verdict and top-level numbers."""
    payload = json.loads(path.read_text(encoding="utf-8"))
    kind = payload["envelope"].get("kind", "artifact")
    scalars = {
        k: v
        for k, v in sorted(payload.items())
        if isinstance(v, (int, float, str, bool)) and k != "verdict"
    }
    verdict = None
    if isinstance(payload.get("verdict"), str):
        ok = payload["verdict"] in ("pass", "healthy", "ok")
        verdict = {
            "kind": kind,
            "path": label,
            "ok": ok,
            "status": payload["verdict"],
            "text": f"{kind}: {payload['verdict']}",
            "details": [],
            "exit_code": 0 if ok else 1,
        }
    return {
        "path": label,
        "kind": kind,
        "scalars": scalars,
        "verdict": verdict,
        "envelope": envelope_summary(payload["envelope"]),
    }


def _units(channels: dict, column: str) -> str:
    return channels.get(column, ("", ""))[1]


def channel_columns(ctx: dict) -> dict:
    """``{column name: (name, unit)}`` of every channel the datasets and models name."""
    out = {}
    for entry in ctx["datasets"]:
        for c in entry["channels"]:
            out[column_name(c["name"], c.get("unit", ""))] = (c["name"], c.get("unit", ""))
    for m in ctx["models"]:
        for c in m["inputs"] + m["outputs"]:
            out[column_name(c["name"], c.get("unit", ""))] = (c["name"], c.get("unit", ""))
    return out


def _pair_arrays(fr, i: int, j: int) -> dict:
    d = {"freq": fr.freq_hz, "mag_db": fr.magnitude_db()[:, i, j], "phase": fr.phase_deg()[:, i, j]}
    if fr.has_band:
        d["low"], d["high"] = fr.mag_db_low[:, i, j], fr.mag_db_high[:, i, j]
        level = f"{100 * fr.confidence:g} %" if fr.confidence else "confidence"
        d["band_label"] = f"{level} band ({fr.band_method})" if fr.band_method else f"{level} band"
    if fr.coherence is not None:
        d["coherence"] = fr.coherence[:, i, j]
    return d


def _same_branch(model: dict, data: dict) -> None:
    """Shift the data phase by whole turns onto the model's branch (both are unwrapped from
    their own first point), so the curves are drawn together."""
    fm, pm, pd = model["freq"], model["phase"], data["phase"]
    ok = (data["freq"] >= fm[0]) & (data["freq"] <= fm[-1]) & np.isfinite(pd)
    if not ok.any():
        return
    turns = np.round(np.nanmedian(pd[ok] - np.interp(data["freq"][ok], fm, pm)) / 360.0)
    data["phase"] = pd - 360.0 * turns


def bode_sections(items: list[tuple[Path, str]], channels: dict) -> tuple[list, list]:
    """The Bode figures of the frf artifacts: a model response with its data companion (the
    file its header names) together, any other one alone.

    Returns
    -------
    (list of dict, list of dict)
        One entry per drawn response and the envelopes of the files read.
    """
    read = {}
    for p, label in items:
        fr, env = read_frf(p)
        read[label] = (p, fr, env)
    companions, out, envelopes = set(), [], []
    by_path = {p.resolve(): label for label, (p, _, _) in read.items()}
    for label, (p, fr, env) in read.items():
        envelopes.append({"path": label, **envelope_summary(env)})
        comp = fr.info.get("companion")
        if fr.info.get("role") == "model" and comp and (p.parent / comp).resolve() in by_path:
            companions.add(by_path[(p.parent / comp).resolve()])
    for label, (p, fr, env) in read.items():
        if label in companions:
            continue
        model = fr if fr.info.get("role") == "model" else None
        data, data_label = (None, None) if model is not None else (fr, label)
        comp = fr.info.get("companion")
        if model is not None and comp and (p.parent / comp).resolve() in by_path:
            data_label = by_path[(p.parent / comp).resolve()]
            data = read[data_label][1]
        threshold = ((env.get("config") or {}).get("bode") or {}).get("coherence_threshold")
        base = model or data
        figs = []
        for i, out_col in enumerate(base.outputs):
            for j, in_col in enumerate(base.inputs):
                m = _pair_arrays(model, i, j) if model is not None else None
                d = None
                if data is not None and out_col in data.outputs and in_col in data.inputs:
                    d = _pair_arrays(data, data.outputs.index(out_col), data.inputs.index(in_col))
                    if m is not None:
                        _same_branch(m, d)
                out_name, out_unit = channels.get(out_col, (out_col, ""))
                in_name, in_unit = channels.get(in_col, (in_col, ""))
                units = f"{out_unit}/{in_unit}" if out_unit and in_unit else "1"
                figs += figures.bode_figures(
                    fid(label, f"{i}-{j}"), f"{out_name}/{in_name}", units, m, d, threshold
                )
        out.append(
            {
                "path": label,
                "data_path": data_label,
                "method": base.method,
                "band_method": base.band_method,
                "n_points": len(base.freq_hz),
                "figures": figs,
            }
        )
    return out, envelopes


def system_summary(ctx: dict) -> dict:
    """System name, sample times and channels, from the artifacts' envelopes and datasets."""
    names, ts = set(), set()
    for env in ctx["envelopes"]:
        system = (env.get("config_raw") or {}).get("system") or {}
        if system.get("name"):
            names.add(system["name"])
    for entry in ctx["datasets"] + ctx["models"]:
        ts.add(entry["ts"])
    channels = {}
    for entry in ctx["datasets"]:
        for c in entry["channels"]:
            channels.setdefault((c["role"], c["name"]), c)
    return {
        "names": sorted(names),
        "ts": sorted(ts),
        "channels": [channels[k] for k in sorted(channels)],
    }
