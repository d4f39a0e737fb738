"""Run the command line in-process and capture its streams and exit code."""

from __future__ import annotations

from dataclasses import dataclass

import pytest

from sysdiag.cli.main import run


@dataclass
class Result:
    code: int
    out: str
    err: str

    @property
    def err_lines(self) -> list[str]:
        return [line for line in self.err.splitlines() if line.strip()]


@pytest.fixture
def sysdiag(capsys):
    """Call ``sysdiag(*args)`` -> Result(code, out, err)."""

    def call(*args) -> Result:
        capsys.readouterr()
        code = run([str(a) for a in args])
        captured = capsys.readouterr()
        return Result(code, captured.out, captured.err)

    return call
