"""The report's verdict sections: validation (tests, ACF/CCF) and diagnosis (per record, the
detectors, faults and alarm time), and the shaping and PID summaries.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sysdiag.artifacts.model_io import read_artifact_json
from sysdiag.report import figures
from sysdiag.report.sections import envelope_summary, fid, inline_png, plots_named

#: Exit code of the command whose verdict failed (validate, diagnose), as in cli/main.py.
EXIT_VERDICT = 1


def _fmt(x) -> str:
    """A statistic or threshold as the banner prints it (4 significant digits)."""
    if isinstance(x, list):
        return " to ".join(_fmt(v) for v in x)
    if isinstance(x, bool) or x is None:
        return str(x)
    if isinstance(x, (int, float)):
        return f"{x:.4g}"
    return str(x)


def validation_section(path: Path, label: str, pngs: dict) -> dict:
    """Validation tests (failed ones first), per-record fits and the residual correlations."""
    payload = read_artifact_json(path, "validation")
    tests = payload.get("tests") or {}
    rows = [
        {
            "name": name,
            "statistic": t.get("statistic"),
            "threshold": t.get("threshold"),
            "passed": bool(t.get("passed")),
            "required": bool(t.get("required")),
            "failed_by": t.get("failed_by") or [],
        }
        for name, t in tests.items()
    ]
    rows.sort(key=lambda r: (r["passed"], not r["required"], r["name"]))
    ok = payload.get("verdict") == "pass"
    failed = [r for r in rows if not r["passed"] and r["required"]]
    details = [
        f"{r['name']}: statistic {_fmt(r['statistic'])}, threshold {_fmt(r['threshold'])}"
        for r in failed
    ]
    model = Path(str(payload.get("model_path", ""))).name
    verdict = {
        "kind": "validation",
        "path": label,
        "ok": ok,
        "status": "pass" if ok else "fail",
        "text": f"validation {'passed' if ok else 'failed'}" + (f": {model}" if model else ""),
        "details": details,
        "exit_code": 0 if ok else EXIT_VERDICT,
    }
    fits = []
    for ds in payload.get("datasets") or []:
        fit = ds.get("fit") or {}
        fits.append(
            {
                "name": ds.get("name"),
                "role": ds.get("role"),
                "n_samples": ds.get("n_samples"),
                "simulation": fit.get("simulation_percent"),
                "prediction": fit.get("prediction_percent"),
                "horizon": fit.get("horizon"),
                "diverged": ds.get("predictor_diverged"),
            }
        )
    return {
        "path": label,
        "model": payload.get("model_path"),
        "structure": (payload.get("model") or {}).get("structure"),
        "verdict": verdict,
        "tests": rows,
        "fits": fits,
        "notes": list(payload.get("notes") or []),
        "figures": _correlation_figures(label, tests),
        "envelope": envelope_summary(payload["envelope"]),
    }


def _correlation_figures(label: str, tests: dict) -> list[dict]:
    figs = []
    white = tests.get("whiteness") or {}
    for name, w in sorted((white.get("per_output") or {}).items()):
        acf = w.get("acf") or []
        lags = np.arange(1, len(acf) + 1)
        verdict = "pass" if w.get("passed") else "fail"
        figs.append(
            figures.correlation_figure(
                fid(label, f"acf-{name}"),
                f"Residual autocorrelation, {name} ({verdict})",
                lags,
                acf,
                w.get("band"),
            )
        )
    indep = tests.get("independence") or {}
    for pair, c in sorted((indep.get("per_pair") or {}).items()):
        verdict = "pass" if c.get("passed") else "fail"
        figs.append(
            figures.correlation_figure(
                fid(label, f"ccf-{pair}"),
                f"Residual-input cross-correlation, {pair} ({verdict})",
                c.get("lags") or [],
                c.get("ccf") or [],
                c.get("band"),
            )
        )
    return figs


def diagnosis_section(path: Path, label: str, pngs: dict) -> dict:
    """Diagnosis: the verdict with the named fault and its interval, then per record the
    detector table, faults, alarm time and the plots ``diagnose --plot`` wrote."""
    payload = read_artifact_json(path, "diagnosis")
    faults = list(payload.get("faults") or [])
    ok = payload.get("verdict") == "healthy"
    records = []
    for ds in payload.get("datasets") or []:
        detectors = [
            {
                "name": n,
                **{
                    k: d.get(k)
                    for k in (
                        "statistic",
                        "threshold",
                        "alarm",
                        "alarm_time",
                        "change_time",
                        "p_value",
                        "method",
                        "votes",
                    )
                },
            }
            for n, d in (ds.get("detectors") or {}).items()
        ]
        detectors.sort(key=lambda d: (not d["alarm"], d["name"]))
        stem = Path(str(ds.get("dataset", ""))).stem
        images = [
            img
            for lbl in pngs["files"]
            if Path(lbl).name.startswith(f"{stem}_")
            and Path(lbl).parent.name not in ("validation", "shaping", "pid")
            if (img := inline_png(pngs, lbl)) is not None
        ]
        records.append(
            {
                "dataset": ds.get("dataset"),
                "verdict": ds.get("verdict"),
                "alarm_time": ds.get("alarm_time"),
                "alarms": ds.get("alarms") or [],
                "n_samples": ds.get("n_samples"),
                "detectors": detectors,
                "faults": list(ds.get("faults") or []),
                "images": images,
            }
        )
    details = []
    for f in faults:
        record = next((r for r in records if r["dataset"] == f.get("dataset")), None)
        if record is not None and record["alarm_time"] is not None:
            details.append(
                f"{f.get('kind')}: alarm at {record['alarm_time']:.4g} s in "
                f"{Path(str(record['dataset'])).name} by {f.get('detector')}"
            )
    if ok:
        head = "diagnosis: healthy"
    elif faults:
        head = "; ".join(f"fault: {f.get('label') or f.get('kind')}" for f in faults)
    else:
        head = "diagnosis: fault (not isolated)"
    verdict = {
        "kind": "diagnosis",
        "path": label,
        "ok": ok,
        "status": payload.get("verdict"),
        "text": head,
        "details": details,
        "exit_code": 0 if ok else EXIT_VERDICT,
    }
    return {
        "path": label,
        "verdict": verdict,
        "faults": faults,
        "baseline": payload.get("baseline") or {},
        "false_alarm_rate": payload.get("false_alarm_rate"),
        "records": records,
        "envelope": envelope_summary(payload["envelope"]),
    }


def shaping_section(path: Path, label: str, pngs: dict) -> dict:
    """Command shaping: the modes, each shaper's cost and attenuation, the plots."""
    payload = read_artifact_json(path, "shaping")
    shapers = []
    for s in payload.get("shapers") or []:
        shapers.append(
            {
                "name": s.get("label") or s.get("type"),
                "settling_time_s": s.get("settling_time_s"),
                "residual_pct": s.get("residual_pct") or [],
                "duration_s": s.get("duration_s"),
                "added_move_time_s": s.get("added_move_time_s"),
                "added_settling_time_s": s.get("added_settling_time_s"),
                "n_impulses": len(s.get("impulses") or []),
                "attenuation": s.get("attenuation_db") or [],
            }
        )
    return {
        "path": label,
        "primary": payload.get("primary"),
        "command": payload.get("command") or {},
        "modes": payload.get("modes") or [],
        "shapers": shapers,
        "unshaped": payload.get("unshaped") or {},
        "images": plots_named(pngs, (payload.get("files") or {}).get("plots")),
        "envelope": envelope_summary(payload["envelope"]),
    }


def pid_section(path: Path, label: str, pngs: dict) -> dict:
    """PID: the chosen tuning's gains, margins and responses, the comparison, the plots."""
    payload = read_artifact_json(path, "pid")
    return {
        "path": label,
        "method": payload.get("method"),
        "plant": payload.get("plant") or {},
        "gains": payload.get("gains") or {},
        "margins": payload.get("margins") or {},
        "step": payload.get("step") or {},
        "disturbance": payload.get("disturbance") or {},
        "actuator": payload.get("actuator") or {},
        "comparison": payload.get("comparison") or [],
        "errors": payload.get("errors") or {},
        "images": plots_named(pngs, (payload.get("files") or {}).get("plots")),
        "envelope": envelope_summary(payload["envelope"]),
    }
