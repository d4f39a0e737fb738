"""Artifacts a team can share: file modes that follow the umask, byte-identical reruns from another
folder (JSON, HDF5, CSV and the .mat export), and a missing input refused, not hashed as null.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import stat
from pathlib import Path

import pytest

from sysdiag.artifacts.envelope import make_envelope
from sysdiag.errors import InputDataError

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "nozzle.yaml"
#: What a plain open() gives under umask 022.
SHARED_MODE = 0o644


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _pipeline(sysdiag, folder: Path) -> list[Path]:
    """acquire (HDF5 and CSV), identify with a .mat export, extract-params, in ``folder``."""
    folder.mkdir(parents=True)
    shutil.copy(CONFIG, folder / "nozzle.yaml")
    cwd = Path.cwd()
    os.chdir(folder)
    try:
        for args in (
            ["acquire", "-c", "nozzle.yaml", "-e", "estimation", "-o", "data.h5", "-q"],
            ["acquire", "-c", "nozzle.yaml", "-e", "servo_pulse", "-o", "pulse.csv", "-q"],
            ["identify", "data.h5", "-c", "nozzle.yaml", "-o", "model.json"]
            + ["--export", "model.mat", "-q"],
            ["extract-params", "model.json", "-c", "nozzle.yaml", "-o", "params.json", "-q"],
        ):
            r = sysdiag(*args)
            assert r.code == 0, r.err
    finally:
        os.chdir(cwd)
    return [folder / n for n in ("data.h5", "pulse.csv", "model.json", "model.mat", "params.json")]


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def test_reruns_from_two_folders_are_byte_identical_and_readable_by_the_team(
    sysdiag, tmp_path, umask_022
):
    first = _pipeline(sysdiag, tmp_path / "alice")
    second = _pipeline(sysdiag, tmp_path / "bob" / "deeper")
    for a, b in zip(first, second, strict=True):
        assert _sha(a) == _sha(b), a.name
        assert stat.S_IMODE(a.stat().st_mode) == SHARED_MODE, a.name


def test_mode_follows_a_stricter_umask(sysdiag, tmp_path):
    old = os.umask(0o077)
    try:
        out = tmp_path / "prbs.csv"
        r = sysdiag("acquire", "--signal", "prbs", "--ts", "0.01", "--duration", "2", "-o", out)
        assert r.code == 0, r.err
    finally:
        os.umask(old)
    assert stat.S_IMODE(out.stat().st_mode) == 0o600


def test_a_missing_input_is_an_error_not_a_null_hash(tmp_path):
    with pytest.raises(InputDataError, match="gone.yaml: input file not found"):
        make_envelope("dataset", [tmp_path / "gone.yaml"])
