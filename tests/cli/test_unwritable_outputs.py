"""An output folder the user cannot write in is exit 2 with one line before any work, and a
command with several outputs leaves none of them (real permissions: as root the command runs as
the unprivileged user ``nobody``, since root writes through any mode)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"
EXIT_USAGE = 2
NOBODY = 65534

if os.geteuid() == 0:
    SETPRIV = shutil.which("setpriv")
    AS_USER = [SETPRIV, f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"]
else:
    SETPRIV, AS_USER = "", []
pytestmark = pytest.mark.skipif(
    os.geteuid() == 0 and not SETPRIV, reason="needs setpriv to drop root's privileges"
)


def _user_can_run_sysdiag() -> bool:
    """Whether the unprivileged user can import sysdiag here (its folders may be private)."""
    probe = [*AS_USER, sys.executable, "-c", "import sysdiag.cli.main"]
    return subprocess.run(probe, capture_output=True, cwd="/").returncode == 0


@pytest.fixture(scope="module")
def rig():
    """A world-readable folder with a dataset, and a read-only folder inside it."""
    if AS_USER and not _user_can_run_sysdiag():
        pytest.skip("the unprivileged user cannot read this checkout or its venv")
    folder = Path(tempfile.mkdtemp(prefix="sysdiag-ro-"))
    folder.chmod(0o755)
    data = folder / "data.h5"
    cmd = [sys.executable, "-m", "sysdiag", "acquire", "-c", CONFIG, "-e", "estimation"]
    subprocess.run([*map(str, cmd), "-o", str(data), "-q"], check=True)
    data.chmod(0o644)
    (folder / "ro").mkdir(mode=0o555)
    (folder / "ro").chmod(0o555)
    yield folder
    (folder / "ro").chmod(0o755)
    shutil.rmtree(folder)


def _run(folder: Path, *args) -> subprocess.CompletedProcess:
    cmd = [*AS_USER, sys.executable, "-m", "sysdiag", *map(str, args)]
    return subprocess.run(cmd, cwd=folder, capture_output=True, text=True)


@pytest.mark.parametrize(
    "args",
    [
        ["acquire", "--signal", "prbs", "--ts", "0.01", "--duration", "2", "-o", "ro/x.csv"],
        ["identify", "data.h5", "-c", CONFIG, "-o", "ro/model.json"],
        ["pid", "-c", ROOT / "configs" / "nozzle-gimbal.yaml", "-o", "ro/pid.json"],
    ],
    ids=["acquire", "identify", "pid"],
)
def test_a_read_only_folder_is_refused_in_one_line(rig, args):
    r = _run(rig, *args)
    assert r.returncode == EXIT_USAGE, r.stderr
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "cannot write in folder 'ro'" in lines[0], r.stderr
    assert os.listdir(rig / "ro") == []


def test_a_read_only_export_leaves_no_model_behind(rig):
    out = rig / "out"
    out.mkdir(mode=0o777, exist_ok=True)
    out.chmod(0o777)
    r = _run(
        rig, "identify", "data.h5", "-c", CONFIG, "-o", "out/model.json", "--export", "ro/m.mat"
    )
    assert r.returncode == EXIT_USAGE and "cannot write in folder 'ro'" in r.stderr, r.stderr
    assert os.listdir(out) == [] and os.listdir(rig / "ro") == []
