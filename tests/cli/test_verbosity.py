"""``config check`` answers on stdout and names every section it validated; ``-v``/``-vv`` add log
lines on stderr (what is written, the wall time, then every option's value)."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SECTIONS = ("system", "acquire", "identify", "bode", "extract_params", "validate", "diagnose")


def test_config_check_prints_its_verdict_and_every_section_on_stdout(sysdiag):
    cfg = ROOT / "configs" / "nozzle.yaml"
    r = sysdiag("config", "check", cfg)
    assert r.code == 0 and r.err == ""
    assert r.out.splitlines()[0] == f"{cfg}: valid"
    named = re.findall(r"sections [^:]*: (.*)", r.out)
    listed = {s.strip() for line in named for s in line.split(",")}
    assert set(SECTIONS) | {"shape", "pid"} <= listed
    assert "from the file: schema_version, system, acquire, identify" in r.out


def test_each_v_adds_log_lines(sysdiag, tmp_path):
    counts = []
    for flags in ([], ["-v"], ["-vv"]):
        out = tmp_path / f"prbs{len(flags)}.csv"
        r = sysdiag(
            "acquire", "--signal", "prbs", "--ts", "0.01", "--duration", "2", "-o", out, *flags
        )
        assert r.code == 0, r.err
        counts.append(len(r.err_lines))
    assert counts[0] < counts[1] < counts[2]
    assert re.search(r"sysdiag acquire: done in \d+\.\d\d s", r.err)
    assert "sysdiag acquire:   duration = 2.0" in r.err
