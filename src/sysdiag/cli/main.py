"""The ``sysdiag`` command group and the one place where errors become exit codes.

Exit codes: 0 done (or a verdict that passed), 1 a failed verdict, 2 bad usage, config or input
data, 3 estimation failed, 4 internal error (traceback only with ``--debug``), 130 and 143
stopped by SIGINT and SIGTERM (no output is left behind).
"""

from __future__ import annotations

import contextlib
import functools
import signal
import sys
import threading
import time
import traceback

import click

from sysdiag import __version__
from sysdiag.artifacts.atomic import clear_interrupt, note_interrupt, raise_if_interrupted
from sysdiag.errors import EXIT_INTERNAL, EXIT_OK, EXIT_USAGE, Interrupted, SysdiagError

#: Signals that stop a run cleanly: outputs being written are discarded, exit 128 + signal.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)

COMMANDS = {
    "acquire": ("sysdiag.cli.acquire", "acquire"),
    "config": ("sysdiag.cli.config", "config"),
    "identify": ("sysdiag.cli.identify", "identify"),
    "bode": ("sysdiag.cli.bode", "bode"),
    "extract-params": ("sysdiag.cli.extract_params", "extract_params"),
    "validate": ("sysdiag.cli.validate", "validate"),
    "diagnose": ("sysdiag.cli.diagnose", "diagnose"),
    "fleet": ("sysdiag.cli.fleet", "fleet"),
    "shape": ("sysdiag.cli.shape", "shape"),
    "pid": ("sysdiag.cli.pid", "pid"),
    "report": ("sysdiag.cli.report", "report"),
}


class LazyGroup(click.Group):
    """Import each command's module only when it runs, so ``sysdiag --help`` starts fast."""

    def list_commands(self, ctx):
        return sorted(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        import importlib

        module, attr = COMMANDS[name]
        command = getattr(importlib.import_module(module), attr)
        if command.callback is not None and not getattr(command, "_outputs_checked", False):
            command.callback = _checking_outputs(command.callback)
            command._outputs_checked = True
        return command


def _checking_outputs(callback):
    """``callback`` that first refuses an output naming one of the command's inputs, and logs
    the run on stderr with ``-v`` (inputs, outputs, wall time) and ``-vv`` (every option's
    value, the defaults it chose included)."""
    from sysdiag.cli.options import OUTPUT_PARAMS, check_outputs_are_not_inputs

    @functools.wraps(callback)
    def checked(*args, **params):
        check_outputs_are_not_inputs(params)
        verbosity = 0 if params.get("quiet") else int(params.get("verbose") or 0)
        name = click.get_current_context().command_path
        if verbosity >= 1:
            outs = [str(params[k]) for k in OUTPUT_PARAMS if params.get(k)]
            click.echo(f"{name}: writing {', '.join(outs) or 'no file'}", err=True)
        if verbosity >= 2:
            for key in sorted(k for k, v in params.items() if v not in (None, (), [])):
                click.echo(f"{name}:   {key} = {params[key]!r}", err=True)
        start = time.perf_counter()
        result = callback(*args, **params)
        if verbosity >= 1:
            click.echo(f"{name}: done in {time.perf_counter() - start:.2f} s", err=True)
        return result

    return checked


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="sysdiag")
@click.option("--debug", is_flag=True, help="Show tracebacks for errors.")
def cli(debug):
    """sysdiag: system identification and model-based fault diagnosis.

    Each command reads artifacts and writes artifacts, so make, DVC or a CI job can drive the
    chain acquire -> identify -> bode -> extract-params -> validate -> diagnose.

    \b
    $ sysdiag acquire -c configs/nozzle.yaml -o runs/nozzle/data.h5
    $ sysdiag acquire --from examples/rig_raw.csv --input force_N --output disp_mm -o rig/disp.h5
    $ sysdiag config check configs/nozzle.yaml

    Exit codes: 0 done, 1 verdict failed, 2 bad usage/config/data, 3 estimation failed,
    4 internal error.
    """


def _debug_requested(argv: list[str]) -> bool:
    return "--debug" in argv


def _stop(signum, frame):
    note_interrupt(signum)
    raise Interrupted(signum)


@contextlib.contextmanager
def _stop_on_signals():
    """SIGINT and SIGTERM raise :class:`Interrupted` while the block runs (main thread only)."""
    clear_interrupt()
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _stop) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _interrupt_behind() -> Interrupted | None:
    """The stop signal recorded before a failure, if one was: the failure is its consequence.

    A signal's :class:`Interrupted` can be swallowed where it lands (HDF5 callbacks; an import
    it cuts short leaves a half-initialised module behind, whose use then fails later with an
    ``AttributeError``), so the run goes on half-done and fails: that failure is reported as the
    interruption it follows, not as a bug.
    """
    try:
        raise_if_interrupted()
    except Interrupted as exc:
        return exc
    return None


def _report_interrupt(exc: Interrupted) -> int:
    name = signal.Signals(exc.signum).name
    click.echo(f"error: interrupted by {name}; unfinished outputs were discarded", err=True)
    return exc.exit_code


def run(argv: list[str] | None = None) -> int:
    """Run the command line with ``argv`` and return the exit code (never raises)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = _debug_requested(argv)
    try:
        with _stop_on_signals():
            cli.main(
                args=[a for a in argv if a != "--debug"], prog_name="sysdiag", standalone_mode=False
            )
            raise_if_interrupted()  # a signal some library swallowed still stops the run
        return EXIT_OK
    except Interrupted as exc:
        return _report_interrupt(exc)
    except SysdiagError as exc:
        if (stopped := _interrupt_behind()) is not None:
            return _report_interrupt(stopped)
        if debug:
            traceback.print_exc()
        click.echo(f"error: {exc.one_line()}", err=True)
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("error: aborted", err=True)
        return EXIT_USAGE
    except click.ClickException as exc:
        if debug:
            traceback.print_exc()
        message = " ".join(exc.format_message().split())
        ctx = getattr(exc, "ctx", None)
        where = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        click.echo(f"error: {message}{where}", err=True)
        return EXIT_USAGE
    except KeyboardInterrupt:
        click.echo("error: interrupted", err=True)
        return 130
    except BrokenPipeError:
        return EXIT_OK
    except Exception as exc:  # a bug: keep the one-line contract unless --debug
        if (stopped := _interrupt_behind()) is not None:
            return _report_interrupt(stopped)
        if debug:
            traceback.print_exc()
        click.echo(
            f"error: internal error: {type(exc).__name__}: {' '.join(str(exc).split())[:300]}"
            " (a bug in sysdiag; rerun with --debug for the traceback)",
            err=True,
        )
        return EXIT_INTERNAL


def entry() -> None:
    """Console-script entry point."""
    sys.exit(run())
