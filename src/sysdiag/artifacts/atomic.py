"""Output files: where they may go, and writing them atomically, one or all together.

* :func:`check_output_path`, :func:`check_output_file` (the path and its suffix) and
  :func:`check_plot_folder` refuse an output before anything is computed;
* :func:`atomic_output` writes to a temporary file in the target folder and renames it on
  success; :func:`write_all` does so for several files that appear together or not at all.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from sysdiag.errors import Interrupted, OutputPathError

#: File suffixes of the artifacts (lower case).
JSON_SUFFIXES = (".json",)
CSV_SUFFIXES = (".csv",)
HDF5_SUFFIXES = (".h5", ".hdf5")
DATASET_SUFFIXES = HDF5_SUFFIXES + CSV_SUFFIXES
MAT_SUFFIXES = (".mat",)

#: The signal received while this process was running, if any (set by :func:`note_interrupt`).
_pending_signal: int | None = None

#: Writes one output to the temporary path it is given.
Writer = Callable[[Path], None]


def check_output_path(path: str | os.PathLike) -> Path:
    """Check that ``path`` can be written: it is not a folder, and its folder exists or can be
    made (the nearest existing ancestor is a writable folder).

    Missing folders are created only when the file is written (:func:`atomic_output`), so a
    run refused or failed before that leaves nothing behind.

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
        If the path names a folder, a file stands where a folder of the path should be, or
        the nearest existing folder is not writable.
    """
    p = Path(path)
    if p.is_dir():
        raise OutputPathError(f"{p}: is a folder, expected a file name")
    existing = _existing_ancestor(p)
    if not existing.is_dir():
        raise OutputPathError(f"{p}: '{existing}' is a file, not a folder")
    _check_writable(existing, p)
    return p


def _existing_ancestor(path: Path) -> Path:
    """The nearest ancestor folder of ``path`` (or a file in its place) that exists."""
    parent = path.parent if str(path.parent) else Path(".")
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    return parent


def make_parents(path: Path) -> list[Path]:
    """Create the missing folders above ``path``; return them, deepest first."""
    made = []
    parent = path.parent
    while str(parent) and not parent.exists():
        made.append(parent)
        parent = parent.parent
    for folder in reversed(made):
        try:
            folder.mkdir()
        except FileExistsError:
            pass
        except OSError as exc:
            remove_empty(made)
            raise OutputPathError(
                f"{path}: cannot create folder '{folder}' ({exc.strerror or exc})"
            ) from exc
    return made


def remove_empty(folders: Sequence[Path]) -> None:
    """Remove those of ``folders`` (deepest first) that are empty: the ones a failed run made."""
    for folder in folders:
        with contextlib.suppress(OSError):
            folder.rmdir()


def _check_writable(folder: Path, path: Path) -> None:
    """Refuse a folder this process cannot create files in (read-only, no permission), now."""
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=folder)
    except OSError as exc:
        raise OutputPathError(
            f"{path}: cannot write in folder '{folder}' ({exc.strerror or exc})",
            hint="choose a writable folder for the outputs",
        ) from exc
    os.close(fd)
    os.unlink(probe)


def check_output_file(path: str | os.PathLike, suffixes: Sequence[str], what: str) -> Path:
    """:func:`check_output_path`, and refuse a file name without one of ``suffixes``.

    Parameters
    ----------
    path : path-like
        The output file the user asked for.
    suffixes : sequence of str
        Accepted suffixes, lower case with the dot (e.g. :data:`JSON_SUFFIXES`); the check
        ignores case.
    what : str
        What is written, for the message: ``"a params artifact"`` gives
        ``"out.txt: a params artifact is written as .json"``.

    Returns
    -------
    Path

    Raises
    ------
    OutputPathError
        The folder does not exist, the path is a folder, or the suffix is not accepted.
    """
    p = check_output_path(path)
    if p.suffix.lower() not in suffixes:
        raise OutputPathError(f"{p}: {what} is written as {' or '.join(suffixes)}")
    return p


def check_plot_folder(path: str | os.PathLike) -> Path:
    """Check a ``--plot`` folder: it may not exist yet (nor its parents), and it is no file.

    The folder is created by the command when it writes its plots, so a run that fails
    before that leaves nothing behind.

    Raises
    ------
    OutputPathError
        If the path, or an ancestor where a folder should be, is a file, or the nearest
        existing folder is not writable.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputPathError(f"{p}: --plot names a folder, but this is a file")
    existing = p if p.exists() else _existing_ancestor(p)
    if not existing.is_dir():
        raise OutputPathError(f"{p}: '{existing}' is a file, not a folder")
    _check_writable(existing, p / "plot")
    return p


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only if the block succeeds.

    A failed or interrupted run removes the temporary file, so no partial output is ever left
    under the requested name. The file gets the mode a plain ``open`` would give it (0666 less
    the umask: 0644 under umask 022), not the 0600 of a temporary file.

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
    made = make_parents(final)
    try:
        fd, tmp_name = tempfile.mkstemp(
            prefix=f".{final.name}.", suffix=".part", dir=str(final.parent) or "."
        )
    except OSError as exc:
        remove_empty(made)
        raise OutputPathError(f"{final}: cannot be written ({exc.strerror or exc})") from exc
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        raise_if_interrupted()
        try:
            os.chmod(tmp, 0o666 & ~_umask())
            os.replace(tmp, final)
        except OSError as exc:
            raise OutputPathError(f"{final}: cannot be written ({exc.strerror or exc})") from exc
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        remove_empty(made)
        raise


def _umask() -> int:
    """The process umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def note_interrupt(signum: int) -> None:
    """Record that a stopping signal arrived.

    Some libraries swallow an exception raised inside their callbacks (HDF5 does), so a signal
    handler records the signal here as well as raising: :func:`atomic_output` then refuses to
    put any output in place for the rest of the run.
    """
    global _pending_signal
    _pending_signal = int(signum)


def clear_interrupt() -> None:
    """Forget a recorded signal (at the start of a run in a process that runs several)."""
    global _pending_signal
    _pending_signal = None


def raise_if_interrupted() -> None:
    """Raise :class:`~sysdiag.errors.Interrupted` if a stopping signal has been recorded."""
    if _pending_signal is not None:
        raise Interrupted(_pending_signal)


def text_writer(text: str) -> Writer:
    """A :data:`Writer` of ``text`` (UTF-8, ``\\n`` line ends), for :func:`write_all`."""

    def write(tmp: Path) -> None:
        with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)

    return write


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (UTF-8, ``\\n`` line ends)."""
    with atomic_output(path) as tmp:
        text_writer(text)(tmp)
    return Path(path)


def write_all(
    outputs: Sequence[tuple[str | os.PathLike, Writer]], folder: str | os.PathLike | None = None
) -> None:
    """Write several files so that all of them appear or none does.

    Each output is written to its temporary file (:func:`atomic_output`) in the order given;
    only when every one has been written are they renamed onto their names, the last given
    first. A failure removes every temporary file.

    Parameters
    ----------
    outputs : sequence of (path-like, Writer)
        Final path and the function that writes it to a temporary path (:func:`text_writer`
        for text, a plot's renderer for an image).
    folder : path-like, optional
        A folder the outputs go into, created here (with its parents) when it does not exist
        and removed again when the writing fails.

    Raises
    ------
    Exception
        Whatever a writer or the file system raised; no output is left behind.
    """
    made = make_parents(Path(folder) / "plot") if folder is not None and outputs else []
    try:
        with contextlib.ExitStack() as stack:
            for path, write in outputs:
                write(stack.enter_context(atomic_output(path)))
    except BaseException:
        remove_empty(made)
        raise
