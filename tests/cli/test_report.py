"""``sysdiag report``: the nozzle and twin-rotor sample runs made by their Makefiles, their
reports checked as files and in headless Chromium (DevTools protocol): no console error, no
request outside the file, every image and plot drawn, banner and parameter table equal to the
artifacts; a failed validation first and red; zoom and the dB/linear switch work.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from html.parser import HTMLParser
from pathlib import Path

import pytest

from sysdiag.pipeline.report import run_report

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _browser import chromium_path, open_page  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SYSDIAG = Path(sys.executable).parent / "sysdiag"
#: Done-when limits of issue 17 for the nozzle report.
MAX_REPORT_BYTES = 3_000_000
MAX_REPORT_SECONDS = 3.0
#: The README's screenshot stays small.
MAX_SCREENSHOT_BYTES = 300_000
README_SHOT = ROOT / "docs" / "report_nozzle.png"

needs_browser = pytest.mark.skipif(chromium_path() is None, reason="chromium is not installed")
#: Making both sample runs takes minutes on a shared 2-core machine.
sample_runs = pytest.mark.slow


def _make_run(tmp_factory, name: str) -> Path:
    """The sample run ``name`` made by its Makefile in a temporary folder (or, with
    ``SYSDIAG_SAMPLE_RUNS`` set to a folder holding ``NAME/runs``, that finished run copied)."""
    given = os.environ.get("SYSDIAG_SAMPLE_RUNS")
    if given:
        runs = tmp_factory.mktemp(name) / "runs"
        shutil.copytree(Path(given) / name / "runs", runs)
        return runs
    runs = tmp_factory.mktemp(name) / "runs"
    make = shutil.which("make")
    if make is None:
        pytest.skip("make is not installed")
    r = subprocess.run(
        [make, "-s", "-C", str(ROOT / "sample_runs" / name), f"RUNS={runs}", f"SYSDIAG={SYSDIAG}"],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    return runs


@pytest.fixture(scope="module")
def nozzle_run(tmp_path_factory) -> Path:
    return _make_run(tmp_path_factory, "nozzle")


@pytest.fixture(scope="module")
def trms_run(tmp_path_factory) -> Path:
    return _make_run(tmp_path_factory, "trms")


class _Tables(HTMLParser):
    """The text of every table row with its ``data-param`` (the parameter tables)."""

    def __init__(self):
        super().__init__()
        self.rows: list[tuple[str | None, list[str]]] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        if tag == "tr":
            self.rows.append((dict(attrs).get("data-param"), []))
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None and self.rows:
            self.rows[-1][1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _printed_equals(text: str, value: float) -> bool:
    """The printed number equals ``value`` to the digits printed."""
    printed = float(text.replace(",", "").split()[0])
    digits = len(re.sub(r"[^0-9]", "", text.split()[0].split("e")[0]).lstrip("0"))
    return float(f"{value:.{max(digits, 1)}g}") == printed


# --- the files --------------------------------------------------------------------------------


@sample_runs
def test_sample_runs_end_with_a_report_under_the_limits(nozzle_run, trms_run):
    for run in (nozzle_run, trms_run):
        page = run / "report.html"
        assert page.is_file()
        assert page.stat().st_size < MAX_REPORT_BYTES
    # CPU time, not wall time: the shared machine's load must not decide the test.
    start = time.process_time()
    result = run_report(nozzle_run, nozzle_run.parent / "again.html")
    elapsed = time.process_time() - start
    assert elapsed < MAX_REPORT_SECONDS, f"nozzle report took {elapsed:.2f} s of CPU"
    assert result["bytes"] < MAX_REPORT_BYTES
    run_report(nozzle_run, nozzle_run.parent / "third.html")
    assert (nozzle_run.parent / "third.html").read_text() == (
        nozzle_run.parent / "again.html"
    ).read_text()


@sample_runs
def test_nozzle_banner_and_params_equal_the_artifacts(nozzle_run):
    html = (nozzle_run / "report.html").read_text()
    fault = json.loads((nozzle_run / "diagnosis_today.json").read_text())["faults"][0]
    assert f"fault: {fault['label']}" in html
    assert "fault: stiffness -1.0 %" in html
    assert "http://" not in html.replace("http://www.w3.org/2000/svg", "")
    assert "https://" not in html and 'src="http' not in html
    params = json.loads((nozzle_run / "params.json").read_text())["parameters"]
    parser = _Tables()
    parser.feed(html)
    rows = {}
    for name, cells in parser.rows:
        rows.setdefault(name, cells)  # the first table of params.json is the model's
    for name in ("m", "k", "c"):
        value_text = rows[name][1]
        assert _printed_equals(value_text, params[name]["value"]), (name, value_text)
        assert _printed_equals(rows[name][3], params[name]["ci95"][0])
        assert _printed_equals(rows[name][4], params[name]["ci95"][1])


@sample_runs
def test_failed_validation_is_shown_first_in_red(trms_run):
    html = (trms_run / "report.html").read_text()
    failed = json.loads((trms_run / "validation_arx.json").read_text())
    first = re.search(r'<div class="verdict (\w+)" data-kind="(\w+)" data-status="(\w+)">', html)
    assert first.groups() == ("bad", "validation", "fail")
    banner = html[first.start() : html.index("</div>", first.start())]
    assert "validation_arx.json" in banner
    for name in failed["failed_tests"]:
        t = failed["tests"][name]
        assert f"{name}: statistic {t['statistic']:.4g}, threshold {t['threshold']:.4g}" in banner
    # and the section lists the failing artifact first, its failing tests first
    section = html[html.index('<section id="validation">') :]
    assert section.index("validation_arx.json") < section.index("validation.json: PASS")
    assert '<tr class="fail"><td>independence' in section


def test_report_refuses_bad_usage(sysdiag, tmp_path):
    r = sysdiag("report", tmp_path / "missing", "-o", tmp_path / "r.html")
    assert r.code == 2 and "no such file" in r.err
    r = sysdiag("report", "-o", tmp_path / "r.html")
    assert r.code == 2 and "name a run folder" in r.err
    r = sysdiag("report", tmp_path, "-o", tmp_path / "r.txt")
    assert r.code == 2 and "a report is written as .html" in r.err
    empty = tmp_path / "empty"
    empty.mkdir()
    r = sysdiag("report", empty, "-o", tmp_path / "r.html")
    assert r.code == 2 and "no sysdiag artifact found" in r.err
    assert not (tmp_path / "r.html").exists()


@sample_runs
def test_explicit_artifacts(sysdiag, tmp_path, nozzle_run):
    out = tmp_path / "two.html"
    r = sysdiag(
        "report",
        "-o",
        out,
        "--artifacts",
        nozzle_run / "model.json",
        nozzle_run / "params.json",
        "--json",
    )
    assert r.code == 0, r.err
    payload = json.loads(r.out)
    assert payload["files"] == ["model.json", "params.json"]
    html = out.read_text()
    assert "OE nb=3 nf=2 nk=0" in html and 'data-param="k"' in html
    assert 'id="diagnosis"' not in html


def test_readme_shows_a_small_screenshot_of_the_nozzle_report():
    assert README_SHOT.is_file()
    assert README_SHOT.stat().st_size < MAX_SCREENSHOT_BYTES
    assert README_SHOT.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"]({README_SHOT.relative_to(ROOT).as_posix()})" in (ROOT / "README.md").read_text()


# --- in the browser ---------------------------------------------------------------------------

_PAGE_FACTS = """(() => {
  const box = e => { const r = e.getBoundingClientRect(); return [r.width, r.height]; };
  return {
    plots: [...document.querySelectorAll('svg.plot')].map(s => ({
      size: box(s),
      paths: [...s.querySelectorAll('path')]
        .filter(p => (p.getAttribute('d') || '').length > 10).length,
      title: s.getAttribute('aria-label')})),
    specs: document.querySelectorAll('div.figure[data-spec]').length,
    images: [...document.querySelectorAll('img')].map(
      i => ({size: box(i), natural: i.naturalWidth, alt: i.alt})),
    verdicts: [...document.querySelectorAll('#verdicts .verdict')].map(v => ({
      text: v.querySelector('.text').innerText, full: v.innerText, cls: v.className,
      color: getComputedStyle(v).backgroundColor})),
    params: Object.fromEntries([...document.querySelectorAll('table.params')].slice(0, 1).flatMap(
      t => [...t.querySelectorAll('tr[data-param]')].map(
        r => [r.dataset.param, r.querySelector('td.value').innerText]))),
  };
})()"""


def _check_page(run: Path, tmp_path: Path) -> dict:
    page_file = (run / "report.html").resolve()
    url = page_file.as_uri()
    with open_page(url) as page:
        facts = page.evaluate(_PAGE_FACTS)
        shot = page.screenshot(tmp_path / f"{run.parent.name}.png")
        errors = page.console_errors()
        requests = page.requests()
    assert errors == []
    outside = [u for u in requests if u != url and not u.startswith("data:")]
    assert outside == []
    assert facts["specs"] > 0 and len(facts["plots"]) == facts["specs"]
    for plot in facts["plots"]:
        assert plot["size"][0] > 0 and plot["size"][1] > 0, plot["title"]
        assert plot["paths"] > 0, plot["title"]
    assert facts["images"], "the commands' PNG plots are inlined"
    for img in facts["images"]:
        assert img["natural"] > 0 and img["size"][0] > 0 and img["size"][1] > 0, img["alt"]
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    return facts


@sample_runs
@needs_browser
def test_nozzle_report_in_chromium(nozzle_run, tmp_path):
    facts = _check_page(nozzle_run, tmp_path)
    first = facts["verdicts"][0]
    assert first["text"].startswith("fault: stiffness -1.0 %")
    assert "bad" in first["cls"] and first["color"] == "rgb(193, 18, 31)"
    params = json.loads((nozzle_run / "params.json").read_text())["parameters"]
    for name in ("m", "k", "c"):
        assert _printed_equals(facts["params"][name], params[name]["value"]), name


@sample_runs
@needs_browser
def test_trms_report_in_chromium(trms_run, tmp_path):
    facts = _check_page(trms_run, tmp_path)
    first = facts["verdicts"][0]
    assert first["text"].startswith("validation failed")
    assert "whiteness: statistic" in first["full"] and "threshold" in first["full"]
    assert first["color"] == "rgb(193, 18, 31)"


_ZOOM = """(async () => {
  const svg = document.querySelector('svg.plot[aria-label^="Bode magnitude"]');
  const ticks = () => [...svg.querySelectorAll('text.tick')].map(t => t.textContent).join(' ');
  const label = () => [...svg.querySelectorAll('text.label')].map(t => t.textContent).join(' | ');
  const before = ticks(), dbLabel = label();
  const r = svg.getBoundingClientRect();
  const at = f => ({clientX: r.left + r.width * f, clientY: r.top + r.height * 0.5, bubbles: true});
  svg.dispatchEvent(new MouseEvent('mousedown', at(0.45)));
  window.dispatchEvent(new MouseEvent('mousemove', at(0.6)));
  window.dispatchEvent(new MouseEvent('mouseup', at(0.6)));
  const zoomed = ticks();
  svg.dispatchEvent(new MouseEvent('dblclick', {bubbles: true}));
  const reset = ticks();
  document.querySelector('button.magswitch').click();
  const svg2 = document.querySelector('svg.plot[aria-label^="Bode magnitude"]');
  const linLabel = [...svg2.querySelectorAll('text.label')].map(t => t.textContent).join(' | ');
  return {before, zoomed, reset, dbLabel, linLabel};
})()"""


@sample_runs
@needs_browser
def test_bode_zooms_and_switches_to_linear(nozzle_run):
    with open_page((nozzle_run / "report.html").resolve().as_uri()) as page:
        r = page.call("Runtime.evaluate", expression=_ZOOM, awaitPromise=True, returnByValue=True)[
            "result"
        ]["value"]
        assert page.console_errors() == []
    assert r["zoomed"] != r["before"]
    assert r["reset"] == r["before"]
    assert "dB" in r["dbLabel"] and "dB" not in r["linLabel"]
    assert "m/s^2/N" in r["linLabel"]
