"""Atomic output: write to a temporary file in the target folder, rename on success."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from sysdiag.errors import OutputPathError


def check_output_path(path: str | os.PathLike) -> Path:
    """Check that ``path`` can be written: its folder exists and it is not a folder itself.

    Parameters
    ----------
    path : path-like
        The output file the user asked for.

    Returns
    -------
    Path
        The path as a ``Path``.

    Raises
    ------
    OutputPathError
        If the folder does not exist or the path names a folder.
    """
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise OutputPathError(
            f"{p}: folder '{parent}' does not exist", hint=f"create it first: mkdir -p {parent}"
        )
    if p.is_dir():
        raise OutputPathError(f"{p}: is a folder, expected a file name")
    return p


def check_plot_folder(path: str | os.PathLike) -> Path:
    """Check a ``--plot`` folder: it may not exist yet, but its parent must, and it is no file.

    The folder itself is created by the command when it writes its plots, so a run that fails
    before that leaves nothing behind.

    Raises
    ------
    OutputPathError
        If the path is a file or its parent folder does not exist.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"{p}: --plot names a folder, but this is a file")
    parent = p.parent if str(p.parent) else Path(".")
    if not p.exists() and not parent.is_dir():
        raise OutputPathError(
            f"{p}: folder '{parent}' does not exist", hint=f"create it first: mkdir -p {parent}"
        )
    return p


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    A failed or interrupted run removes the temporary file, so no partial output is ever left
    under the requested name.

    Parameters
    ----------
    path : path-like
        Final output file.

    Yields
    ------
    Path
        The temporary file to write.
    """
    final = check_output_path(path)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{final.name}.", suffix=".part", dir=str(final.parent) or "."
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.replace(tmp, final)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8, ``\\n`` line ends)."""
    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
    return Path(path)
