"""Error hierarchy: every error sysdiag raises on purpose carries its exit code and a hint."""

from __future__ import annotations

#: The exit codes of the command line, one table (README "Exit codes").
EXIT_OK = 0
EXIT_VERDICT = 1
EXIT_USAGE = 2
EXIT_ESTIMATION = 3
EXIT_INTERNAL = 4
#: A run stopped by a signal exits 128 + the signal number, as a shell reports it.
EXIT_SIGINT = 130
EXIT_SIGTERM = 143


class SysdiagError(Exception):
    """Base of all deliberate sysdiag errors.

    Parameters
    ----------
    message : str
        One line naming the file, field or row at fault.
    hint : str, optional
        What the user can do about it.
    """

    exit_code = EXIT_INTERNAL

    def __init__(self, message: str, hint: str | None = None):
        super().__init__(message)
        self.message = message
        self.hint = hint

    def one_line(self) -> str:
        """The message and hint as the single line printed on stderr."""
        text = " ".join(self.message.split())
        if self.hint:
            text += f" (hint: {' '.join(self.hint.split())})"
        return text


class VerdictFailure(SysdiagError):
    """A validation failed its thresholds or a fault was detected (exit 1)."""

    exit_code = EXIT_VERDICT


class UsageError(SysdiagError):
    """Bad command-line usage (exit 2)."""

    exit_code = EXIT_USAGE


class ConfigError(UsageError):
    """Invalid YAML, unknown key, wrong type or value in a config (exit 2)."""


class InputDataError(UsageError):
    """A data file is missing, unreadable, of the wrong kind, or its content is invalid (exit 2)."""


class OutputPathError(UsageError):
    """An output cannot be written where it was asked (exit 2)."""


class EstimationError(SysdiagError):
    """Estimation failed: poor excitation, no convergence, singular problem (exit 3)."""

    exit_code = EXIT_ESTIMATION


class Interrupted(BaseException):
    """The run was stopped by SIGINT (Ctrl-C) or SIGTERM (exit 130 or 143).

    A ``BaseException``, like ``KeyboardInterrupt``, so that no ``except Exception`` on the way
    turns it into a data or internal error; outputs being written are discarded.

    Parameters
    ----------
    signum : int
        The signal number.
    """

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = int(signum)
        self.exit_code = 128 + self.signum
