"""The layer contract of pyproject.toml ([tool.importlinter]) holds, and it does catch a violation.

The contract is the architecture of DESIGN.md: cli -> pipeline -> plotting -> artifacts -> core
packages -> model -> data -> errors, no click or rich below the command line, and no estimator in
plotting or artifacts.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import sysdiag

ROOT = Path(__file__).resolve().parents[2]
PACKAGE = Path(sysdiag.__file__).resolve().parent
LINT = shutil.which("lint-imports", path=str(Path(sys.executable).parent))

pytestmark = pytest.mark.skipif(LINT is None, reason="import-linter is in the test extra")


def _lint(src: Path, cwd: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` with the project's contracts on the ``sysdiag`` package found in ``src``."""
    env = {**os.environ, "PYTHONPATH": str(src)}
    return subprocess.run(
        [LINT, str(ROOT / "pyproject.toml"), "--no-cache"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
    )


def test_the_layer_contract_holds(tmp_path):
    r = _lint(PACKAGE.parent, tmp_path)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    assert "Contracts: 3 kept, 0 broken." in r.stdout


def test_a_core_module_importing_click_breaks_the_contract(tmp_path):
    src = tmp_path / "src"
    shutil.copytree(PACKAGE, src / "sysdiag", ignore=shutil.ignore_patterns("__pycache__"))
    victim = src / "sysdiag" / "frequency" / "response.py"
    victim.write_text(victim.read_text() + "\nimport click  # deliberate violation\n")
    r = _lint(src, tmp_path)
    assert r.returncode != 0
    assert "sysdiag.frequency.response -> click" in r.stdout
