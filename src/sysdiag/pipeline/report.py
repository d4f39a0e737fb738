"""``report`` as a pure function of files: a run's artifacts in, one self-contained HTML page out
(:mod:`sysdiag.report`), written atomically.
"""

from __future__ import annotations

import os
from pathlib import Path

#: Suffixes a report may be written as.
HTML_SUFFIXES = (".html", ".htm")


def run_report(
    run_dir: str | os.PathLike | None,
    out_path: str | os.PathLike,
    artifacts: list[str | os.PathLike] | None = None,
) -> dict:
    """Read the artifacts of a run and write its HTML report.

    Parameters
    ----------
    run_dir : path-like or None
        Folder searched recursively for artifacts.
    out_path : path-like
        The page to write (``.html``); never read as an input, even inside ``run_dir``.
    artifacts : list of path-like, optional
        Explicit artifact files (added to those found in ``run_dir``).

    Returns
    -------
    dict
        ``path``, ``bytes``, ``verdicts`` (failures first), ``exit_code`` of the verdicts,
        ``files`` read, ``notes``.

    Raises
    ------
    InputDataError
        A named file or folder is missing, or no artifact was found, or one is malformed.
    OutputPathError
        The output cannot be written or does not end in ``.html``.
    """
    from sysdiag.artifacts.atomic import check_output_file, write_text_atomic
    from sysdiag.report.collect import collect_run
    from sysdiag.report.render import render_report

    check_output_file(out_path, HTML_SUFFIXES, "a report")
    ctx = collect_run(run_dir, artifacts, exclude=[out_path])
    html = render_report(ctx)
    write_text_atomic(out_path, html)
    return {
        "path": Path(out_path).as_posix(),
        "bytes": len(html.encode("utf-8")),
        "verdicts": ctx["verdicts"],
        "exit_code": ctx["exit_code"],
        "files": [f["path"] for f in ctx["files"]],
        "notes": ctx["notes"],
    }
