"""Options shared by commands, and the output helpers (stdout for results, stderr for logs).

Flags are config settings under another name: :func:`flag_overrides` turns them into the
``section.key=value`` items that ``--set`` takes, applied after it; the values a choice flag
allows come from the config schema (:func:`schema_choice`), never from a copied list; a flag
naming a folder of plots is :func:`plot_option`, the same for every command.
"""

from __future__ import annotations

import os
import sys
import types
import typing
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import click

#: Width in columns of the tables printed off a terminal (rich would take 80).
TABLE_WIDTH = 100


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

    def warn_all(self, warnings: Iterable[str]) -> None:
        """Each of a result's warnings on stderr (see :meth:`warn`)."""
        for message in warnings:
            self.warn(message)

    def result_json(self, payload) -> None:
        """Print a result as deterministic JSON on stdout."""
        from sysdiag.artifacts.jsonio import dumps

        click.echo(dumps(payload), nl=False)

    def result(self, payload, tables: Callable[[], Iterable]) -> None:
        """Print a command's result: ``payload`` as JSON with ``--json``, else the rich tables
        that ``tables()`` builds (only called when they are printed as tables)."""
        if self.json:
            self.result_json(payload)
            return
        for table in tables():
            self.table(table)

    def table(self, renderable) -> None:
        """Print a rich renderable on stdout (unless quiet).

        Off a terminal (a pipe, a CI log) the tables are laid out :data:`TABLE_WIDTH` columns
        wide; a table is never narrower than its title, so a title does not wrap mid-word.
        """
        if self.verbosity < 0:
            return
        from rich.console import Console
        from rich.table import Table
        from rich.text import Text

        width = None if sys.stdout.isatty() else TABLE_WIDTH
        console = Console(file=sys.stdout, soft_wrap=False, width=width)
        if isinstance(renderable, Table) and renderable.title is not None:
            title = renderable.title
            title_len = len(title.plain if isinstance(title, Text) else Text.from_markup(title))
            renderable.min_width = min(max(renderable.min_width or 0, title_len), console.width)
        console.print(renderable)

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


def file_option(*decls: str, help: str, **kwargs) -> Callable:
    """An option naming a file (``FILE``, not a folder): ``decls`` and ``kwargs`` as for
    ``click.option``, e.g. ``file_option("--export", "export_path", help=...)``."""
    return click.option(*decls, type=click.Path(dir_okay=False), help=help, **kwargs)


def set_option(f: Callable) -> Callable:
    """Add repeatable ``--set KEY=VALUE`` (``overrides``)."""
    return click.option(
        "--set",
        "overrides",
        multiple=True,
        metavar="KEY=VALUE",
        help="Override a config value, e.g. --set acquire.seed=3 (repeatable).",
    )(f)


def config_options(f: Callable) -> Callable:
    """Add ``-c/--config`` and repeatable ``--set KEY=VALUE``."""
    f = set_option(f)
    return file_option("-c", "--config", "config_path", help="Experiment config (YAML).")(f)


def out_option(help_text: str) -> Callable:
    """The ``-o/--out FILE`` option naming the artifact a command writes (``out_path``)."""
    return file_option("-o", "--out", "out_path", required=True, help=help_text)


def plot_option(contents: str) -> Callable:
    """The ``--plot DIR`` option (``plot_dir``): the folder a command writes its plots to.

    Parameters
    ----------
    contents : str
        What the folder receives, for the help text.
    """
    return click.option(
        "--plot",
        "plot_dir",
        type=click.Path(file_okay=False),
        metavar="DIR",
        help=f"Folder for the plots (created when they are written): {contents}.",
    )


def renamed(out: Output, old: str, new: str, value, old_value):
    """The value of an option that was renamed: the new spelling's, else the old one's (a
    hidden alias kept for one release, with a warning that names the new spelling)."""
    if old_value is None or old_value == ():
        return value
    out.warn(f"{old} is now {new}; the old spelling goes in the next release")
    return old_value if value is None else value


# --- flags as config overrides ------------------------------------------------------------------


def flag_overrides(flags: Mapping[str, object]) -> list[str]:
    """Turn command-line flags into ``--set`` items, to be applied after the user's ``--set``.

    Parameters
    ----------
    flags : mapping
        Dotted config key -> flag value. ``None`` (flag not given) and ``False`` (an on/off
        flag left off) are skipped; a flag that turns a setting off passes its config value.

    Returns
    -------
    list of str
        ``section.key=value`` items in the order of ``flags``, each value written as YAML so
        that the config loader reads back exactly the flag's value (``1e-05`` would be read
        as a string, ``1.0e-05`` is a float; ``'3211'`` stays a string).

    Examples
    --------
    >>> flag_overrides({"bode.f_min": 1e-5, "bode.band": None, "pid.compare": ["simc", "zn"]})
    ['bode.f_min=1.0e-05', 'pid.compare=[simc, zn]']
    """
    return [
        f"{key}={yaml_value(value)}"
        for key, value in flags.items()
        if value is not None and value is not False
    ]


def yaml_value(value) -> str:
    """``value`` as one line of YAML (flow style), as an override's right-hand side."""
    import yaml

    text = yaml.safe_dump(value, default_flow_style=True, width=float("inf"), allow_unicode=True)
    # A scalar document ends with an explicit end marker; a flow collection does not.
    return text.removesuffix("\n...\n").rstrip("\n")


# --- choices from the config schema ---------------------------------------------------------


class DeferredChoice(click.Choice):
    """A ``click.Choice`` whose values are looked up when first needed, so that listing the
    commands (``sysdiag --help``) imports no config schema.

    Parameters
    ----------
    values : callable
        Returns the allowed values.
    """

    def __init__(self, values: Callable[[], Sequence[str]]):
        self._lookup = values
        self._values: tuple[str, ...] | None = None
        self.case_sensitive = True

    @property
    def choices(self) -> tuple[str, ...]:
        """The allowed values (looked up on first use)."""
        if self._values is None:
            self._values = tuple(self._lookup())
        return self._values


def schema_choice(dotted: str) -> DeferredChoice:
    """The choice of the values config field ``dotted`` allows (its ``Literal`` in the schema)."""
    return DeferredChoice(lambda: config_values(dotted))


def config_values(dotted: str) -> tuple[str, ...]:
    """The values a config field allows: the ``Literal`` of its annotation in the schema.

    Parameters
    ----------
    dotted : str
        The field's key as ``--set`` spells it, e.g. ``"identify.structure"`` or
        ``"acquire.import.format"`` (aliases as in the config file).

    Returns
    -------
    tuple of str
        The values, in the schema's order (``None`` of an optional field left out).

    Raises
    ------
    LookupError
        If a part of the key names no field, or the field has no ``Literal`` values.
    """
    from pydantic import BaseModel

    from sysdiag.config.schema import SysdiagConfig

    model: type[BaseModel] = SysdiagConfig
    *sections, name = dotted.split(".")
    for part in sections:
        inner = [t for t in _type_leaves(_field(model, part, dotted).annotation) if _is_model(t)]
        if not inner:
            raise LookupError(f"{dotted}: '{part}' is not a section")
        model = inner[0]
    leaves = _type_leaves(_field(model, name, dotted).annotation)
    literals = [t for t in leaves if typing.get_origin(t) is typing.Literal]
    values = [v for t in literals for v in typing.get_args(t)]
    if not values:
        raise LookupError(f"{dotted}: the schema lists no allowed values")
    return tuple(str(v) for v in values)


def _field(model, name: str, dotted: str):
    for field_name, field in model.model_fields.items():
        if name in (field_name, field.alias):
            return field
    raise LookupError(f"{dotted}: no field '{name}' in {model.__name__}")


def _type_leaves(tp) -> list:
    """The members of unions, optionals, ``Annotated`` and list items, down to plain types and
    ``Literal`` s."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType, typing.Annotated, list):
        return [leaf for arg in typing.get_args(tp) for leaf in _type_leaves(arg)]
    return [tp]


def _is_model(tp) -> bool:
    from pydantic import BaseModel

    return isinstance(tp, type) and issubclass(tp, BaseModel)


#: The parameters through which a command writes files; every other file it is given it reads.
OUTPUT_PARAMS = ("out_path", "export_path", "trajectory_path", "report_path")


def _input_files(params: Mapping) -> list[str]:
    files = []
    for key, value in params.items():
        if key in OUTPUT_PARAMS:
            continue
        for v in value if isinstance(value, list | tuple) else [value]:
            if isinstance(v, str | os.PathLike) and os.path.isfile(v):
                files.append(os.fspath(v))
    return files


def check_outputs_are_not_inputs(params: Mapping) -> None:
    """Refuse, before any work, an output that names one of the command's inputs or another output.

    The same file through another spelling or a symlink counts (``os.path.samefile``), so
    ``acquire --from rec.csv -o ./rec.csv`` cannot replace a raw recording.

    Raises
    ------
    UsageError
        One line naming the output and the input it would overwrite (exit 2).
    """
    from sysdiag.errors import UsageError

    outputs = [os.fspath(params[k]) for k in OUTPUT_PARAMS if params.get(k)]
    inputs = _input_files(params)
    for k, out in enumerate(outputs):
        if not os.path.exists(out):
            if os.path.abspath(out) in {os.path.abspath(o) for o in outputs[:k]}:
                raise UsageError(f"{out}: named as two outputs of this command")
            continue
        for other in [*inputs, *outputs[:k]]:
            if os.path.exists(other) and os.path.samefile(out, other):
                role = "an input" if other in inputs else "another output"
                raise UsageError(
                    f"{out}: is also {role} of this command ({other})",
                    hint="write the output under another name; inputs are never modified",
                )
