"""Commands that only read a config or print help load none of the numerical libraries.

Each command runs in a fresh interpreter, which then reports the heavy packages it executed.
numpy is bound lazily (``lazy_loader.load``) by the modules on these paths, so a proxy in
``sys.modules`` that was never touched does not count as loaded.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
HEAVY = ("numpy", "scipy", "matplotlib", "h5py", "numba")

_PROBE = """
import contextlib, importlib.util, io, json, sys
from sysdiag.cli.main import run
with contextlib.redirect_stdout(io.StringIO()):
    code = run(sys.argv[1:])
loaded = sorted({name.split(".")[0] for name, mod in list(sys.modules.items())
                 if mod is not None and not isinstance(mod, importlib.util._LazyModule)})
print(json.dumps({"code": code, "loaded": loaded}))
"""


def _loaded_by(*args: str) -> tuple[int, set[str]]:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, cwd=ROOT, check=True
    )
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    return report["code"], set(report["loaded"])


@pytest.mark.parametrize(
    "args",
    [
        ("--help",),
        ("config", "check", "configs/nozzle.yaml"),
        ("config", "check", "configs/nozzle.yaml", "--json"),
        ("config", "schema"),
        ("acquire", "--help"),
        ("identify", "--help"),
    ],
    ids=lambda a: " ".join(a),
)
def test_config_and_help_load_no_numerical_library(args):
    code, loaded = _loaded_by(*args)
    assert code == 0
    assert not loaded & set(HEAVY), sorted(loaded & set(HEAVY))


def test_the_probe_sees_numpy_when_a_config_needs_it():
    # the TRMS plant is a discrete polynomial model: validating it builds numpy arrays
    code, loaded = _loaded_by("config", "check", "configs/trms.yaml")
    assert code == 0 and "numpy" in loaded
