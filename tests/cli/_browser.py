"""Headless Chromium driven over the DevTools protocol (a websocket on the loopback address):
load a page, record console errors, exceptions and every request, evaluate script in it, and
take a full-page screenshot. Used by test_report.py, and to make the README's screenshot:

    python tests/cli/_browser.py sample_runs/nozzle/runs/report.html docs/report_nozzle.png
"""

from __future__ import annotations

import base64
import contextlib
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

#: Seconds to wait for Chromium to start, and for a page to load.
START_TIMEOUT_S = 30.0
LOAD_TIMEOUT_S = 30.0


def chromium_path() -> str | None:
    """The Chromium executable on PATH (Debian's ``chromium``), or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


class Page:
    """One page of a headless Chromium, spoken to over the DevTools protocol."""

    def __init__(self, ws):
        self.ws = ws
        self._id = 0
        self.events: list[dict] = []

    def call(self, method: str, **params) -> dict:
        """Send one command and return its result (events that arrive meanwhile are kept)."""
        self._id += 1
        ident = self._id
        self.ws.send(json.dumps({"id": ident, "method": method, "params": params}))
        while True:
            msg = json.loads(self.ws.recv(timeout=LOAD_TIMEOUT_S))
            if msg.get("id") == ident:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_event(self, method: str, timeout: float = LOAD_TIMEOUT_S) -> dict:
        """Wait for the next event named ``method``."""
        for i, ev in enumerate(self.events):
            if ev.get("method") == method:
                return self.events.pop(i)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = json.loads(self.ws.recv(timeout=max(0.1, deadline - time.monotonic())))
            if msg.get("method") == method:
                return msg
            self.events.append(msg)
        raise TimeoutError(method)

    def evaluate(self, expression: str):
        """The JSON value of a script expression evaluated in the page."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"script failed: {result['exceptionDetails']}")
        return result["result"].get("value")

    def console_errors(self) -> list[str]:
        """Console errors, uncaught exceptions and error log entries seen so far."""
        out = []
        for ev in self.events:
            m, p = ev.get("method"), ev.get("params", {})
            if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(" ".join(str(a.get("value", a.get("description"))) for a in p["args"]))
            elif m == "Runtime.exceptionThrown":
                out.append(str(p["exceptionDetails"].get("exception", {}).get("description")))
            elif m == "Log.entryAdded" and p["entry"].get("level") == "error":
                out.append(p["entry"].get("text", ""))
        return out

    def requests(self) -> list[str]:
        """The URLs of every request the page made."""
        return [
            ev["params"]["request"]["url"]
            for ev in self.events
            if ev.get("method") == "Network.requestWillBeSent"
        ]

    def screenshot(
        self, path: Path, width: int = 1100, height: int | None = None, scale: float = 1.0
    ) -> Path:
        """Save a PNG of the page: the whole page, or its top ``height`` px, at ``scale``."""
        full = self.evaluate("document.documentElement.scrollHeight")
        h = full if height is None else min(height, full)
        self.call(
            "Emulation.setDeviceMetricsOverride",
            width=width,
            height=h,
            deviceScaleFactor=1,
            mobile=False,
        )
        shot = self.call(
            "Page.captureScreenshot",
            format="png",
            captureBeyondViewport=True,
            clip={"x": 0, "y": 0, "width": width, "height": h, "scale": scale},
        )
        path.write_bytes(base64.b64decode(shot["data"]))
        return path


@contextlib.contextmanager
def open_page(url: str, width: int = 1100, height: int = 900):
    """Start a headless Chromium, load ``url`` (wait for its load event), yield the
    :class:`Page`; the browser is stopped on leaving."""
    from websockets.sync.client import connect

    exe = chromium_path()
    if exe is None:
        raise RuntimeError("chromium is not installed")
    # chromium's helper processes may still write to the profile as it exits
    with tempfile.TemporaryDirectory(
        prefix="sysdiag-chromium-", ignore_cleanup_errors=True
    ) as profile:
        proc = subprocess.Popen(
            [
                exe,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-extensions",
                "--remote-debugging-address=127.0.0.1",
                "--remote-debugging-port=0",
                f"--user-data-dir={profile}",
                f"--window-size={width},{height}",
                "about:blank",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            port_file = Path(profile) / "DevToolsActivePort"
            deadline = time.monotonic() + START_TIMEOUT_S
            while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
                if time.monotonic() > deadline or proc.poll() is not None:
                    raise RuntimeError("chromium did not start its DevTools endpoint")
                time.sleep(0.05)
            port = int(port_file.read_text().split()[0])
            page_ws = _page_socket(port)
            with connect(page_ws, max_size=None, open_timeout=START_TIMEOUT_S) as ws:
                page = Page(ws)
                for domain in ("Page", "Runtime", "Log", "Network"):
                    page.call(f"{domain}.enable")
                page.call("Page.navigate", url=url)
                page.wait_event("Page.loadEventFired")
                yield page
        finally:
            proc.terminate()
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _page_socket(port: int) -> str:
    """The websocket URL of the browser's first page target (on the loopback address)."""
    from urllib.request import urlopen

    deadline = time.monotonic() + START_TIMEOUT_S
    while True:
        try:
            with urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as resp:  # noqa: S310
                targets = json.loads(resp.read())
        except OSError:  # the port file can appear before the endpoint listens
            targets = []
        pages = [t for t in targets if t.get("type") == "page"]
        if pages:
            return pages[0]["webSocketDebuggerUrl"]
        if time.monotonic() > deadline:
            raise RuntimeError("chromium has no page target")
        time.sleep(0.1)


def main(argv: list[str]) -> int:
    """``_browser.py REPORT.html OUT.png``: the README's screenshot (top of the page, small)."""
    report, out = Path(argv[0]).resolve(), Path(argv[1])
    with open_page(report.as_uri(), width=1000) as page:
        errors = page.console_errors()
        if errors:
            print("console errors:", errors, file=sys.stderr)
            return 1
        page.screenshot(out, width=1000, height=1650, scale=0.6)
    print(f"{out}: {out.stat().st_size:,} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
