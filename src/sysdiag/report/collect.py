"""Find a run's artifacts and read them into the plain context the report template renders.

Every file is read with its artifact reader, so a report shows what the commands would read;
a file that is no sysdiag artifact is listed under the notes and otherwise skipped. PNG plots
the commands wrote (``--plot``) are inlined where no line plot can be drawn from an artifact
(the diagnosis statistics over time, the PID and shaping runs).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from sysdiag import __version__
from sysdiag.artifacts.envelope import sha256_file
from sysdiag.errors import InputDataError
from sysdiag.report import sections, verdicts

#: Suffixes of the files a run folder is searched for.
ARTIFACT_SUFFIXES = (".json", ".csv", ".h5", ".hdf5")
#: Most bytes of PNG inlined into one page (the rest are listed, not shown).
PNG_BUDGET = 1_500_000
#: Order of the verdict kinds in the banner after the failures.
ORDER = ("validation", "diagnosis", "fleet")


def find_artifacts(run_dir: str | os.PathLike, exclude=()) -> list[Path]:
    """The artifact candidates under ``run_dir`` (recursively), sorted by path.

    Raises
    ------
    InputDataError
        ``run_dir`` is not a folder.
    """
    root = Path(run_dir)
    if not root.is_dir():
        raise InputDataError(f"{root}: no such folder")
    skip = {Path(p).resolve() for p in exclude}
    found = [
        p
        for p in root.rglob("*")
        if p.is_file()
        and p.suffix.lower() in ARTIFACT_SUFFIXES
        and not p.name.startswith(".")
        and p.resolve() not in skip
    ]
    return sorted(found, key=lambda p: p.relative_to(root).as_posix())


def artifact_kind(path: Path) -> str | None:
    """The kind of a sysdiag artifact from its first bytes, or None for another file."""
    suffix = path.suffix.lower()
    if suffix in (".h5", ".hdf5"):
        return "dataset"
    try:
        with open(path, encoding="utf-8") as fh:
            head = fh.read(1 << 16) if suffix == ".json" else fh.readline()
            if suffix == ".json":
                head += fh.read()
    except (OSError, UnicodeDecodeError):
        return None
    if suffix == ".csv":
        first = head.strip()
        return first[len("# sysdiag-") :] if first.startswith("# sysdiag-") else None
    try:
        return str(json.loads(head)["envelope"]["kind"])
    except (ValueError, KeyError, TypeError):
        return None


def collect_run(run_dir=None, artifacts=None, exclude=()) -> dict:
    """Read a run's artifacts into the report's context.

    Parameters
    ----------
    run_dir : path-like, optional
        Folder searched recursively (:func:`find_artifacts`); names the report.
    artifacts : sequence of path-like, optional
        Explicit files (with ``run_dir`` too: added to those found).
    exclude : sequence of path-like
        Files never read (the report being written).

    Returns
    -------
    dict
        Plain data: ``title``, ``verdicts`` (failures first), ``files``, ``system``,
        ``datasets``, ``models``, ``bode``, ``params``, ``validations``, ``diagnoses``,
        ``shapings``, ``pids``, ``fleets``, ``envelopes``, ``figures``, ``notes``.

    Raises
    ------
    InputDataError
        No folder or file given, a named file missing, or nothing readable found.
    """
    paths = list(find_artifacts(run_dir, exclude)) if run_dir is not None else []
    for p in artifacts or []:
        p = Path(p)
        if not p.is_file():
            raise InputDataError(f"{p}: no such file")
        if p.resolve() not in {q.resolve() for q in paths}:
            paths.append(p)
    if not paths:
        where = run_dir if run_dir is not None else "--artifacts"
        raise InputDataError(f"{where}: no sysdiag artifact found", hint="run the pipeline first")
    root = (
        Path(run_dir)
        if run_dir is not None
        else Path(os.path.commonpath([str(p.resolve().parent) for p in paths]))
    )
    ctx = _empty(root)
    by_kind: dict[str, list[tuple[Path, str]]] = {}
    for p in paths:
        kind = artifact_kind(p)
        label = _label(p, root)
        if kind is None:
            ctx["notes"].append(f"{label}: not a sysdiag artifact, skipped")
            continue
        by_kind.setdefault(kind, []).append((p, label))
        ctx["files"].append(
            {"path": label, "kind": kind, "bytes": p.stat().st_size, "sha256": sha256_file(p)}
        )
    pngs = _pngs(root, paths)
    readers = {
        "dataset": sections.dataset_section,
        "model": sections.model_section,
        "params": sections.params_section,
        "validation": verdicts.validation_section,
        "diagnosis": verdicts.diagnosis_section,
        "shaping": verdicts.shaping_section,
        "pid": verdicts.pid_section,
    }
    for kind, items in by_kind.items():
        for p, label in items:
            if kind == "frf":
                continue  # read in pairs below
            reader = readers.get(kind, sections.other_section)
            entry = reader(p, label, pngs)
            ctx[_SECTION.get(kind, "fleets")].append(entry)
            ctx["envelopes"].append({"path": label, **entry.pop("envelope", {})})
    bode, envelopes = sections.bode_sections(by_kind.get("frf", []), sections.channel_columns(ctx))
    ctx["bode"] = bode
    ctx["envelopes"] += envelopes
    ctx["envelopes"].sort(key=lambda e: e["path"])
    _finish(ctx, pngs)
    return ctx


_SECTION = {
    "dataset": "datasets",
    "model": "models",
    "params": "params",
    "validation": "validations",
    "diagnosis": "diagnoses",
    "shaping": "shapings",
    "pid": "pids",
}


def _empty(root: Path) -> dict:
    return {
        "title": f"sysdiag report: {root.resolve().name}",
        "run_dir": root.as_posix(),
        "sysdiag_version": __version__,
        "verdicts": [],
        "exit_code": 0,
        "files": [],
        "system": {},
        **{key: [] for key in (*_SECTION.values(), "fleets", "bode", "envelopes", "notes")},
        "figures": [],
    }


def _label(p: Path, root: Path) -> str:
    try:
        return p.resolve().relative_to(root.resolve()).as_posix()
    except ValueError:
        return p.as_posix()


def _pngs(root: Path, paths: list[Path]) -> dict:
    """The PNGs beside the artifacts: ``{name relative to root: path}``, with a byte budget
    the section readers draw from (:func:`inline_png`)."""
    folders = {root, *(p.parent for p in paths)}
    found = {}
    for folder in folders:
        for png in folder.rglob("*.png"):
            found[_label(png, root)] = png
    return {"files": dict(sorted(found.items())), "left": PNG_BUDGET, "skipped": []}


def _finish(ctx: dict, pngs: dict) -> None:
    """Banner, system and figure list from the sections read."""
    verdicts = []
    for v in ctx["validations"]:
        verdicts.append(v["verdict"])
    for d in ctx["diagnoses"]:
        verdicts.append(d["verdict"])
    for f in ctx["fleets"]:
        if f.get("verdict"):
            verdicts.append(f["verdict"])
    verdicts.sort(key=lambda v: (v["ok"], ORDER.index(v["kind"]) if v["kind"] in ORDER else 9))
    ctx["verdicts"] = verdicts
    ctx["exit_code"] = max((v["exit_code"] for v in verdicts), default=0)
    ctx["validations"].sort(key=lambda v: (v["verdict"]["ok"], v["path"]))
    ctx["diagnoses"].sort(key=lambda d: (d["verdict"]["ok"], d["path"]))
    ctx["system"] = sections.system_summary(ctx)
    if ctx["system"]["names"]:
        ctx["title"] = f"sysdiag report: {', '.join(ctx['system']['names'])}"
    for key in ("datasets", "validations", "bode"):
        for entry in ctx[key]:
            ctx["figures"] += entry.get("figures", [])
    if pngs["skipped"]:
        ctx["notes"].append(
            f"{len(pngs['skipped'])} plot(s) not inlined to keep the page small: "
            + ", ".join(pngs["skipped"])
        )
