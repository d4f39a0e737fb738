"""The fleet manifest: which units there are, their baseline records and their new records.

Two spellings of the same table, paths relative to the manifest's folder:

CSV (``#`` lines are comments; several records in one cell are separated by ``;``)::

    unit,baseline,new,config
    n001,n001/baseline.h5,n001/day1.h5;n001/day2.h5,
    n002,n002/baseline.h5,n002/day1.h5,special.yaml

YAML (``config`` at the top is the fleet's default config)::

    config: nozzle.yaml
    units:
      - {unit: n001, baseline: n001/baseline.h5, new: [n001/day1.h5, n001/day2.h5]}
      - {unit: n002, baseline: n002/baseline.h5, new: n002/day1.h5, config: special.yaml}

``unit`` names the unit's folder of artifacts, so it is letters, digits, ``.``, ``_`` and
``-`` (not starting with ``.``), and unique. A structural problem (a missing column, a
duplicate unit, an empty cell) is an :class:`~sysdiag.errors.InputDataError` naming the
manifest and its line; a record file that is missing or corrupt is not: it is that unit's
error, found by the unit's task, and the other units go on.
"""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from sysdiag.errors import InputDataError

#: Manifest columns (CSV) or keys (YAML); ``config`` may be left out.
COLUMNS = ("unit", "baseline", "new", "config")
REQUIRED = ("unit", "baseline", "new")
#: A unit id: it becomes a folder name.
UNIT_ID = re.compile(r"^[A-Za-z0-9_-][A-Za-z0-9._-]*$")
CSV_SUFFIXES = (".csv",)
YAML_SUFFIXES = (".yaml", ".yml")


@dataclass(frozen=True)
class UnitSpec:
    """One unit of the fleet.

    Attributes
    ----------
    unit : str
        The unit's id.
    baseline, new : tuple of str
        Absolute paths of the healthy baseline record(s) and of the records to diagnose.
    config : str or None
        Absolute path of the unit's own config (None: the fleet's).
    names : dict
        Each path as the manifest spells it (the name shown in tables and artifacts).
    line : int
        Line of the manifest the unit is defined on.
    """

    unit: str
    baseline: tuple[str, ...]
    new: tuple[str, ...]
    config: str | None = None
    names: dict = field(default_factory=dict, compare=False)
    line: int = field(default=0, compare=False)

    def name(self, path: str) -> str:
        """``path`` as the manifest spells it."""
        return self.names.get(path, Path(path).name)


@dataclass
class Manifest:
    """A read manifest: its path, the fleet's default config (YAML only) and the units."""

    path: str
    units: list[UnitSpec]
    config: str | None = None


def read_manifest(path: str | os.PathLike) -> Manifest:
    """Read a CSV or YAML fleet manifest.

    Parameters
    ----------
    path : path-like
        ``.csv``, ``.yaml`` or ``.yml`` manifest.

    Returns
    -------
    Manifest

    Raises
    ------
    InputDataError
        The file is missing, of another suffix, or a line of it is malformed (the message
        names the file and the line).
    """
    p = Path(path)
    if not p.is_file():
        raise InputDataError(f"{p}: manifest not found")
    suffix = p.suffix.lower()
    if suffix not in CSV_SUFFIXES + YAML_SUFFIXES:
        raise InputDataError(f"{p}: a fleet manifest is a .csv or .yaml file")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise InputDataError(f"{p}: not a UTF-8 text file") from exc
    if suffix in CSV_SUFFIXES:
        entries, default_config = _csv_entries(text, p), None
    else:
        entries, default_config = _yaml_entries(text, p)
    root = p.resolve().parent
    units: list[UnitSpec] = []
    seen: dict[str, int] = {}
    for line, entry in entries:
        spec = _unit(entry, line, p, root)
        if spec.unit in seen:
            raise InputDataError(
                f"{p}: line {line}: unit '{spec.unit}' is already defined on line {seen[spec.unit]}"
            )
        seen[spec.unit] = line
        units.append(spec)
    if not units:
        raise InputDataError(f"{p}: the manifest lists no unit")
    config = _resolve(default_config, root) if default_config else None
    return Manifest(path=p.as_posix(), units=units, config=config)


def _csv_entries(text: str, path: Path) -> list[tuple[int, dict]]:
    lines = [(n, s) for n, s in enumerate(text.splitlines(), 1) if not s.lstrip().startswith("#")]
    lines = [(n, s) for n, s in lines if s.strip()]
    if not lines:
        raise InputDataError(f"{path}: the manifest is empty (expected a header line)")
    header_line, header = lines[0]
    columns = [c.strip().lower() for c in next(csv.reader([header]))]
    for col in columns:
        if col not in COLUMNS:
            raise InputDataError(
                f"{path}: line {header_line}: unknown column '{col}' "
                f"(the columns are {', '.join(COLUMNS)})"
            )
    missing = [c for c in REQUIRED if c not in columns]
    if missing:
        raise InputDataError(
            f"{path}: line {header_line}: missing column(s) {', '.join(missing)} "
            f"(header: {', '.join(columns)})"
        )
    entries = []
    for number, row in lines[1:]:
        cells = next(csv.reader(io.StringIO(row)))
        if len(cells) > len(columns):
            raise InputDataError(
                f"{path}: line {number}: {len(cells)} cells for {len(columns)} columns"
            )
        cells += [""] * (len(columns) - len(cells))
        entry = {c: v.strip() for c, v in zip(columns, cells, strict=True)}
        entry = {c: [s.strip() for s in v.split(";") if s.strip()] for c, v in entry.items()}
        entry["unit"] = ";".join(entry["unit"])
        entry["config"] = ";".join(entry.get("config") or []) or None
        entries.append((number, entry))
    return entries


def _yaml_entries(text: str, path: Path) -> tuple[list[tuple[int, dict]], str | None]:
    import yaml

    try:
        root = yaml.compose(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f": line {mark.line + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise InputDataError(f"{path}{where}: YAML syntax error: {problem}") from exc
    if not isinstance(root, yaml.MappingNode):
        raise InputDataError(f"{path}: a YAML manifest is a mapping with 'units' (and 'config')")
    top = {k.value: v for k, v in root.value}
    unknown = sorted(set(top) - {"units", "config"})
    if unknown:
        node = next(k for k, _ in root.value if k.value == unknown[0])
        raise InputDataError(
            f"{path}: line {node.start_mark.line + 1}: unknown key '{unknown[0]}' "
            "(a manifest has 'units' and 'config')"
        )
    units = top.get("units")
    if not isinstance(units, yaml.SequenceNode):
        line = units.start_mark.line + 1 if units is not None else 1
        raise InputDataError(f"{path}: line {line}: 'units' must be a list of units")
    config = top.get("config")
    if config is not None and not isinstance(config, yaml.ScalarNode):
        raise InputDataError(f"{path}: line {config.start_mark.line + 1}: 'config' is one path")
    entries = []
    for node in units.value:
        line = node.start_mark.line + 1
        if not isinstance(node, yaml.MappingNode):
            raise InputDataError(f"{path}: line {line}: a unit is a mapping (unit, baseline, new)")
        entry: dict = {}
        for key, value in node.value:
            if key.value not in COLUMNS:
                raise InputDataError(
                    f"{path}: line {key.start_mark.line + 1}: unknown key '{key.value}' "
                    f"(a unit has {', '.join(COLUMNS)})"
                )
            entry[key.value] = _yaml_value(value, key.value, path)
        entry["unit"] = ";".join(entry.get("unit") or [])
        entry["config"] = ";".join(entry.get("config") or []) or None
        entries.append((line, entry))
    return entries, (config.value or None) if config is not None else None


def _yaml_value(node, key: str, path: Path) -> list[str]:
    import yaml

    if isinstance(node, yaml.ScalarNode):
        return [node.value] if str(node.value).strip() else []
    if isinstance(node, yaml.SequenceNode) and key in ("baseline", "new"):
        out = []
        for item in node.value:
            if not isinstance(item, yaml.ScalarNode):
                raise InputDataError(
                    f"{path}: line {item.start_mark.line + 1}: '{key}' lists file paths"
                )
            out.append(item.value)
        return out
    raise InputDataError(
        f"{path}: line {node.start_mark.line + 1}: '{key}' must be "
        + ("a path or a list of paths" if key in ("baseline", "new") else "one value")
    )


def _unit(entry: dict, line: int, path: Path, root: Path) -> UnitSpec:
    unit = entry.get("unit") or ""
    if not unit:
        raise InputDataError(f"{path}: line {line}: the unit id is empty")
    if not UNIT_ID.match(unit):
        raise InputDataError(
            f"{path}: line {line}: unit id '{unit}' may use only letters, digits, '.', '_' "
            "and '-' (and not start with '.'): it names the unit's folder"
        )
    names: dict[str, str] = {}
    lists = {}
    for key in ("baseline", "new"):
        given = entry.get(key) or []
        if not given:
            raise InputDataError(f"{path}: line {line}: unit '{unit}' has no '{key}' record")
        resolved = []
        for name in given:
            full = _resolve(name, root)
            names[full] = name
            resolved.append(full)
        lists[key] = tuple(resolved)
    overlap = set(lists["baseline"]) & set(lists["new"])
    if overlap:
        name = names[sorted(overlap)[0]]
        raise InputDataError(
            f"{path}: line {line}: unit '{unit}': '{name}' is both a baseline and a new record"
        )
    config = _resolve(entry["config"], root) if entry.get("config") else None
    return UnitSpec(unit, lists["baseline"], lists["new"], config, names, line)


def _resolve(name: str, root: Path) -> str:
    p = Path(os.path.expanduser(name))
    return (p if p.is_absolute() else root / p).as_posix()


def write_manifest_csv(units: list[UnitSpec]) -> str:
    """The CSV text of a manifest listing ``units`` (paths as their ``names`` spell them)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for u in units:
        writer.writerow(
            [
                u.unit,
                ";".join(u.name(p) for p in u.baseline),
                ";".join(u.name(p) for p in u.new),
                u.name(u.config) if u.config else "",
            ]
        )
    return buf.getvalue()
