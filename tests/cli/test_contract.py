"""The command-line contract: help with examples, exit codes, one-line errors, --json."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from sysdiag.cli.main import COMMANDS

EXIT_USAGE = 2


def test_top_level_help_lists_commands(sysdiag):
    r = sysdiag("--help")
    assert r.code == 0
    for name in COMMANDS:
        assert name in r.out


@pytest.mark.parametrize(
    "args",
    [
        ["acquire", "--help"],
        ["config", "--help"],
        ["config", "check", "--help"],
        ["config", "schema", "--help"],
    ],
)
def test_every_command_help_has_an_example(sysdiag, args):
    r = sysdiag(*args)
    assert r.code == 0
    assert "$ sysdiag" in r.out


def test_python_dash_m_entry_point():
    proc = subprocess.run(
        [sys.executable, "-m", "sysdiag", "--version"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0 and "sysdiag" in proc.stdout


def test_unknown_option_is_exit_2_one_line(sysdiag):
    r = sysdiag("acquire", "--bogus", "-o", "x.h5")
    assert r.code == EXIT_USAGE
    assert len(r.err_lines) == 1 and "--bogus" in r.err


def test_unknown_command_is_exit_2(sysdiag):
    r = sysdiag("identifyy")
    assert r.code == EXIT_USAGE and len(r.err_lines) == 1


def test_config_check_ok_and_json(sysdiag, configs_dir):
    r = sysdiag("config", "check", configs_dir / "nozzle.yaml", "--json")
    assert r.code == 0
    payload = json.loads(r.out)
    assert payload["valid"] is True
    assert payload["config"]["acquire"]["plant"]["m"] == 2.0


def test_config_check_reports_typo(sysdiag, tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text("acquire:\n  sead: 3\n")
    r = sysdiag("config", "check", p)
    assert r.code == EXIT_USAGE
    assert r.err_lines == [f"error: {p}: acquire.sead: unknown key, did you mean 'seed'?"]


def test_config_schema_is_json(sysdiag):
    r = sysdiag("config", "schema")
    assert r.code == 0
    assert "acquire" in json.loads(r.out)["properties"]


def test_internal_error_has_no_traceback_without_debug(sysdiag, monkeypatch):
    import sysdiag.pipeline.acquire as run_mod

    def boom(*a, **k):
        raise RuntimeError("kaput")

    monkeypatch.setattr(run_mod, "run_acquire", boom)
    r = sysdiag("acquire", "--signal", "step", "--ts", "0.1", "--duration", "1", "-o", "x.csv")
    assert r.code == 4
    assert len(r.err_lines) == 1 and "Traceback" not in r.err and "kaput" in r.err
    r = sysdiag(
        "--debug", "acquire", "--signal", "step", "--ts", "0.1", "--duration", "1", "-o", "x.csv"
    )
    assert r.code == 4 and "Traceback" in r.err
