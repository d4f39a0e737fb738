"""Options shared by commands, and the output helpers (stdout for results, stderr for logs)."""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass

import click


@dataclass
class Output:
    """How a command talks: ``--json`` for scripts, rich tables for people, verbosity for logs."""

    json: bool = False
    verbosity: int = 0  # -1 quiet, 0 normal, >0 verbose

    def log(self, message: str, level: int = 0) -> None:
        """A log line on stderr, shown when verbosity >= level."""
        if self.verbosity >= level:
            click.echo(message, err=True)

    def warn(self, message: str) -> None:
        """A warning on stderr, silenced only by ``-q``."""
        if self.verbosity >= 0:
            click.echo(f"warning: {message}", err=True)

    def result_json(self, payload) -> None:
        """Print a result as deterministic JSON on stdout."""
        from sysdiag.artifacts.jsonio import dumps

        click.echo(dumps(payload), nl=False)

    def table(self, renderable) -> None:
        """Print a rich renderable on stdout (unless quiet)."""
        if self.verbosity < 0:
            return
        from rich.console import Console

        Console(file=sys.stdout, soft_wrap=False).print(renderable)

    def progress(self, description: str, total: int | None) -> Progress:
        """A progress reporter: a rich bar on a terminal's stderr, nothing otherwise."""
        return Progress(description, total, enabled=sys.stderr.isatty() and self.verbosity >= 0)


class Progress:
    """Context manager wrapping rich's progress bar; its ``update(done, total)`` is the core's
    progress callback."""

    def __init__(self, description: str, total: int | None, enabled: bool):
        self.description, self.total, self.enabled = description, total, enabled
        self._bar = None

    def __enter__(self):
        if self.enabled:
            from rich.console import Console
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(console=Console(file=sys.stderr), transient=True)
            self._bar.__enter__()
            self._task = self._bar.add_task(self.description, total=self.total)
        return self

    def update(self, done: int, total: int | None = None) -> None:
        """Report ``done`` units of ``total``."""
        if self._bar is not None:
            self._bar.update(self._task, completed=done, total=total or self.total)

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.__exit__(*exc)
        return False


def output_options(f: Callable) -> Callable:
    """Add ``--json``, ``-v`` and ``-q`` to a command; the function receives ``out: Output``."""

    def callback_wrapper(*args, json_out, verbose, quiet, **kwargs):
        out = Output(json=json_out, verbosity=-1 if quiet else verbose)
        return f(*args, out=out, **kwargs)

    callback_wrapper.__name__ = f.__name__
    callback_wrapper.__doc__ = f.__doc__
    callback_wrapper = click.option(
        "--json", "json_out", is_flag=True, help="Print the result as JSON on stdout."
    )(callback_wrapper)
    callback_wrapper = click.option(
        "-v", "--verbose", count=True, help="More log output on stderr (repeatable)."
    )(callback_wrapper)
    callback_wrapper = click.option(
        "-q", "--quiet", is_flag=True, help="Only errors on stderr, no table on stdout."
    )(callback_wrapper)
    return callback_wrapper


def config_options(f: Callable) -> Callable:
    """Add ``-c/--config`` and repeatable ``--set KEY=VALUE``."""
    f = click.option(
        "--set",
        "overrides",
        multiple=True,
        metavar="KEY=VALUE",
        help="Override a config value, e.g. --set acquire.seed=3 (repeatable).",
    )(f)
    f = click.option(
        "-c",
        "--config",
        "config_path",
        type=click.Path(dir_okay=False),
        help="Experiment config (YAML).",
    )(f)
    return f


def out_option(help_text: str) -> Callable:
    """The ``-o/--out FILE`` option naming the artifact a command writes (``out_path``)."""
    return click.option(
        "-o", "--out", "out_path", required=True, type=click.Path(dir_okay=False), help=help_text
    )
