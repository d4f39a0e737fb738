"""The envelope every artifact carries: kind, schema version, provenance, config, seed."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

from sysdiag import __version__
from sysdiag.errors import InputDataError

SCHEMA_VERSION = 1
KINDS = ("dataset", "model", "frf", "params", "validation", "diagnosis", "shaping", "pid", "fleet")


def sha256_file(path: str | os.PathLike, block: int = 1 << 20) -> str:
    """Hex sha256 of a file, read in blocks so memory stays flat."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(block):
            h.update(chunk)
    return h.hexdigest()


def make_envelope(
    kind: str,
    inputs: list[str | os.PathLike | None] | None = None,
    config: dict | None = None,
    seed: int | None = None,
) -> dict[str, Any]:
    """Build the envelope for an artifact.

    Parameters
    ----------
    kind : str
        One of ``KINDS``.
    inputs : list of path-like or None, optional
        Files the artifact was computed from, in order; each is recorded by its file name and
        sha256 (not the path as typed, so the same run from another folder gives the same
        artifact). A ``None`` entry (an optional file that was not given, e.g. no config) is
        skipped.
    config : dict, optional
        The resolved config section used.
    seed : int, optional
        Random seed used, if any.

    Returns
    -------
    dict
        Envelope with ``kind``, ``schema_version``, ``sysdiag_version``, ``inputs``, ``config``,
        ``seed``. No time stamp: the same inputs give byte-identical artifacts.

    Raises
    ------
    InputDataError
        If an input is not a readable file (a missing input is an error, never a null hash).
    """
    if kind not in KINDS:
        raise ValueError(f"unknown artifact kind {kind!r}")
    files = []
    for p in inputs or []:
        if p is None:
            continue
        p = Path(p)
        if not p.is_file():
            raise InputDataError(f"{p}: input file not found")
        files.append({"path": p.name, "sha256": sha256_file(p)})
    return {
        "kind": kind,
        "schema_version": SCHEMA_VERSION,
        "sysdiag_version": __version__,
        "inputs": files,
        "config": config or {},
        "seed": seed,
    }


def check_envelope(envelope: dict, expected_kind: str, path: str | os.PathLike) -> dict:
    """Refuse an artifact of the wrong kind or of a newer schema, with one clear line.

    Raises
    ------
    InputDataError
        If the kind differs or the schema version is newer than this sysdiag understands.
    """
    kind = envelope.get("kind")
    if kind != expected_kind:
        raise InputDataError(
            f"{path}: is a {kind or 'non-sysdiag'} artifact, expected a {expected_kind}",
            hint=_kind_hint(expected_kind),
        )
    version = envelope.get("schema_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise InputDataError(
            f"{path}: envelope field 'schema_version' must be a whole number, not "
            f"{type(version).__name__} {version!r}"
        )
    if version > SCHEMA_VERSION:
        raise InputDataError(
            f"{path}: schema version {version} is newer than this sysdiag understands "
            f"({SCHEMA_VERSION})",
            hint="upgrade sysdiag",
        )
    return envelope


def _kind_hint(kind: str) -> str:
    if kind == "dataset":
        return "a dataset comes from `sysdiag acquire`; import raw files with `acquire --from`"
    return f"a {kind} artifact is written by its own sysdiag command"
