"""The README's pipeline and every ``--help`` example run as written, in order, in a fresh folder.

The folder gets copies of ``configs/`` and ``examples/`` only (what the README says a user
needs); every other input an example names must have been made by a line before it. The
models the help examples identify must fit their estimation data (:data:`HELP_FIT_MIN`).
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
from pathlib import Path

import pytest

from sysdiag.cli.main import run

ROOT = Path(__file__).resolve().parents[2]
#: Help texts in the order a reader meets them: each command's examples may use what the
#: examples of a command before it made.
COMMANDS = (
    [],
    ["acquire"],
    ["identify"],
    ["bode"],
    ["extract-params"],
    ["validate"],
    ["diagnose"],
    ["shape"],
    ["pid"],
    ["config"],
    ["config", "check"],
    ["config", "schema"],
)
#: Least fit (%) that identify reports for a help example's model on its estimation data.
HELP_FIT_MIN = 90.0
#: Examples that need hardware this test cannot have: (flag, reason).
NEEDS_DEVICE = (("--serial", "reads a serial port"),)
#: Commands whose exit 1 is a verdict (a fault found, a validation failed), not a failure.
VERDICT_COMMANDS = ("diagnose", "validate")


def _readme_lines() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Pipeline\n", 1)[1].split("\n## ", 1)[0]
    return [line.strip() for line in section.splitlines() if line.startswith("    sysdiag ")]


def _help_examples(capsys) -> list[str]:
    examples = []
    for command in COMMANDS:
        capsys.readouterr()
        assert run([*command, "--help"]) == 0
        lines = capsys.readouterr().out.splitlines()
        k = 0
        while k < len(lines):
            line = lines[k].strip()
            if line.startswith("$ sysdiag "):
                text = line[2:]
                while text.endswith("\\"):
                    k += 1
                    text = text[:-1].rstrip() + " " + lines[k].strip()
                examples.append(text)
            k += 1
    return list(dict.fromkeys(examples))  # a group's help repeats its commands' examples


def _expected_codes(argv: list[str], comment: str) -> set[int]:
    match = re.search(r"exit (\d)", comment)
    if match:
        return {int(match.group(1))}
    return {0, 1} if argv[0] in VERDICT_COMMANDS else {0}


def _run_line(line: str, capsys) -> tuple[list[str], int, str, str]:
    """Run one shell line of sysdiag in-process: ``#`` comments and ``> FILE`` handled."""
    words = shlex.split(line, comments=False)
    comment = ""
    if "#" in words:
        k = words.index("#")
        words, comment = words[:k], " ".join(words[k + 1 :])
    redirect = None
    if ">" in words:
        k = words.index(">")
        words, redirect = words[:k], words[k + 1]
    assert words[0] == "sysdiag", line
    argv = words[1:]
    capsys.readouterr()
    code = run(argv)
    out, err = capsys.readouterr()
    if redirect is not None:
        Path(redirect).write_text(out, encoding="utf-8")
    assert code in _expected_codes(argv, comment), f"{line}\nexit {code}\n{err}"
    return argv, code, out, err


def _identify_fit(argv: list[str]) -> list[float]:
    model_path = argv[argv.index("-o") + 1]
    return json.loads(Path(model_path).read_text())["fit"]["fit_percent"]


def _check_reports(folder: Path) -> None:
    """The README's reports in headless Chromium (when it is installed): drawn, offline, and
    saying what the artifacts say (the same checks as tests/cli/test_report.py, on this run)."""
    from _browser import chromium_path
    from test_report import _check_page, _printed_equals

    if chromium_path() is None:
        return
    for name in ("nozzle", "trms"):
        facts = _check_page(folder / "runs" / name, folder)
        if name == "nozzle":
            assert facts["verdicts"][0]["text"].startswith("fault: stiffness -1.0 %")
            params = json.loads((folder / "runs/nozzle/params.json").read_text())["parameters"]
            for name in ("m", "k", "c"):
                assert _printed_equals(facts["params"][name], params[name]["value"]), name


@pytest.fixture
def fresh_folder(tmp_path, monkeypatch):
    for name in ("configs", "examples"):
        shutil.copytree(ROOT / name, tmp_path / name)
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_readme_pipeline_then_every_help_example(fresh_folder, capsys):
    readme = _readme_lines()
    assert len(readme) >= 15, "the README's pipeline block was not found"
    for line in readme:
        _run_line(line, capsys)
    _check_reports(fresh_folder)
    examples = _help_examples(capsys)
    assert len(examples) >= 25
    fits = {}
    for line in examples:
        skip = next((why for flag, why in NEEDS_DEVICE if flag in line.split()), None)
        if skip:
            continue
        argv, *_ = _run_line(line, capsys)
        if argv[0] == "identify":
            fits[line] = _identify_fit(argv)
    low = {line: fit for line, fit in fits.items() if min(fit) <= HELP_FIT_MIN}
    assert len(fits) >= 5 and not low, low


def test_help_examples_name_only_files_made_before(capsys):
    """Fast check of the same contract: every input file a help example names exists in the
    repository (configs/, examples/) or is the output of a README line or an earlier example."""
    made = {"configs", "examples"}
    for line in [*_readme_lines(), *_help_examples(capsys)]:
        words = shlex.split(line.split(" # ")[0])
        outputs = {
            words[k + 1]
            for k, w in enumerate(words[:-1])
            if w in ("-o", "--out", "--export", "--report", "--plot", "--trajectory", ">")
        }
        for word in words:
            looks_like_file = re.search(r"\.(h5|csv|json|mat|dat|yaml)$", word) and not any(
                c in word for c in "={:*"
            )
            if looks_like_file and word not in outputs:
                first = Path(word).parts[0]
                assert first in made or word in made, f"{line}: '{word}' is made by no line before"
        made |= outputs
        if words[1] == "bode" and "--data" in words:  # the data estimate's companion file
            made |= {o.removesuffix(".csv") + "_data.csv" for o in outputs if o.endswith(".csv")}
