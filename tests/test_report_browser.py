"""The report in a real browser: headless Chromium over the DevTools protocol.

Chromium is started with ``--remote-debugging-port=0``; the port and the
browser's websocket path are read from ``DevToolsActivePort`` in its fresh
profile directory.  A minimal RFC 6455 websocket client (stdlib only: socket,
base64, hashlib, struct) speaks the DevTools protocol in flat-session mode.
The test loads the report from a ``file://`` URL and collects console
errors, uncaught exceptions, log errors, failed or non-local network requests,
and whether every image decodes (``naturalWidth > 0``).  A control page with
a broken image and a console error proves those checks can fail.  A
screenshot is saved (also to ``$SERVOSHAPE_SCREENSHOT_DIR`` when set).
Chromium is always shut down, and killed if it does not exit.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from servoshape.report import build_report, new_figure, save_figure

pytestmark = pytest.mark.browser

_GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"
_START_TIMEOUT = 15.0
_CALL_TIMEOUT = 15.0


def _find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return "/usr/bin/chromium" if Path("/usr/bin/chromium").is_file() else None


class _WebSocket:
    """Just enough of a websocket client for the DevTools protocol (text frames)."""

    def __init__(self, host: str, port: int, path: str, timeout: float) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        self.sock.sendall(request.encode())
        self.buf = b""
        while b"\r\n\r\n" not in self.buf:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("DevTools closed the connection during the handshake")
            self.buf += chunk
        head, self.buf = self.buf.split(b"\r\n\r\n", 1)
        lines = head.decode("latin-1").split("\r\n")
        assert " 101 " in lines[0], f"websocket handshake refused: {lines[0]}"
        headers = {k.strip().lower(): v.strip() for k, v in (ln.split(":", 1) for ln in lines[1:])}
        accept = base64.b64encode(hashlib.sha1((key + _GUID).encode()).digest()).decode()
        assert headers.get("sec-websocket-accept") == accept, "bad Sec-WebSocket-Accept"

    def _send_frame(self, opcode: int, payload: bytes) -> None:
        n = len(payload)
        header = bytes([0x80 | opcode])
        if n < 126:
            header += bytes([0x80 | n])
        elif n < 1 << 16:
            header += bytes([0x80 | 126]) + struct.pack("!H", n)
        else:
            header += bytes([0x80 | 127]) + struct.pack("!Q", n)
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(header + mask + masked)

    def send(self, text: str) -> None:
        self._send_frame(0x1, text.encode())

    def _exact(self, n: int) -> bytes:
        while len(self.buf) < n:
            chunk = self.sock.recv(max(65536, n - len(self.buf)))
            if not chunk:
                raise ConnectionError("DevTools connection closed")
            self.buf += chunk
        out, self.buf = self.buf[:n], self.buf[n:]
        return out

    def recv(self, timeout: float) -> str:
        self.sock.settimeout(max(timeout, 0.01))
        message = b""
        while True:
            b0, b1 = self._exact(2)
            opcode, n = b0 & 0x0F, b1 & 0x7F
            if n == 126:
                (n,) = struct.unpack("!H", self._exact(2))
            elif n == 127:
                (n,) = struct.unpack("!Q", self._exact(8))
            mask = self._exact(4) if b1 & 0x80 else b""
            payload = self._exact(n)
            if mask:
                payload = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
            if opcode == 0x9:  # ping
                self._send_frame(0xA, payload)
                continue
            if opcode == 0x8:
                raise ConnectionError("DevTools closed the websocket")
            if opcode in (0x0, 0x1, 0x2):
                message += payload
                if b0 & 0x80:
                    return message.decode("utf-8")

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._send_frame(0x8, b"")
        self.sock.close()


class _DevTools:
    """DevTools protocol calls on one page session (flat mode); events are kept."""

    def __init__(self, ws: _WebSocket) -> None:
        self.ws = ws
        self.next_id = 0
        self.session: str | None = None
        self.events: list[dict[str, Any]] = []

    def call(self, method: str, params: dict[str, Any] | None = None, *, browser: bool = False):
        self.next_id += 1
        msg: dict[str, Any] = {"id": self.next_id, "method": method, "params": params or {}}
        if self.session and not browser:
            msg["sessionId"] = self.session
        self.ws.send(json.dumps(msg))
        deadline = time.monotonic() + _CALL_TIMEOUT
        while True:
            reply = json.loads(self.ws.recv(deadline - time.monotonic()))
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            if "method" in reply:
                self.events.append(reply)

    def wait_event(self, method: str, start: int = 0) -> dict[str, Any]:
        deadline = time.monotonic() + _CALL_TIMEOUT
        seen = start
        while True:
            for ev in self.events[seen:]:
                if ev["method"] == method:
                    return ev
            seen = len(self.events)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"no {method} event within {_CALL_TIMEOUT} s")
            msg = json.loads(self.ws.recv(remaining))
            if "method" in msg:
                self.events.append(msg)


_PAGE_CHECK = """
(async () => {
  const images = await Promise.all(Array.from(document.images).map(async (img) => {
    let decoded = true, reason = "";
    try { await img.decode(); } catch (e) { decoded = false; reason = String(e); }
    return {src: img.getAttribute("src").slice(0, 30), decoded, reason,
            width: img.naturalWidth, height: img.naturalHeight};
  }));
  return {title: document.title, images,
          scripts: document.scripts.length,
          tables: document.querySelectorAll("table").length,
          figures: document.querySelectorAll("figure").length,
          height: document.documentElement.scrollHeight,
          resources: performance.getEntriesByType("resource").map((e) => e.name)};
})()
"""


def _load(dt: _DevTools, url: str) -> tuple[dict[str, Any], list[str], list[str]]:
    """Navigate to ``url``; return (page facts, error messages, non-local request URLs)."""
    start = len(dt.events)
    dt.call("Page.navigate", {"url": url})
    dt.wait_event("Page.loadEventFired", start)
    facts = dt.call(
        "Runtime.evaluate",
        {"expression": _PAGE_CHECK, "awaitPromise": True, "returnByValue": True},
    )["result"]["value"]
    errors: list[str] = []
    requests: list[str] = []
    for ev in dt.events[start:]:
        m, p = ev["method"], ev.get("params", {})
        if m == "Runtime.exceptionThrown":
            d = p["exceptionDetails"]
            errors.append(f"exception: {d.get('exception', {}).get('description', d['text'])}")
        elif m == "Runtime.consoleAPICalled" and p["type"] in ("error", "assert"):
            errors.append("console.error: " + " ".join(str(a.get("value")) for a in p["args"]))
        elif m == "Log.entryAdded" and p["entry"]["level"] == "error":
            errors.append(f"log: {p['entry']['text']}")
        elif m == "Network.loadingFailed":
            errors.append(f"network: {p.get('errorText')}")
        elif m == "Network.requestWillBeSent":
            req = p["request"]["url"]
            if not req.startswith(("data:", url)):
                requests.append(req)
    return facts, errors, requests


@pytest.fixture(scope="module")
def devtools(tmp_path_factory: pytest.TempPathFactory) -> Iterator[_DevTools]:
    chromium = _find_chromium()
    if chromium is None:
        pytest.skip("chromium not found on PATH or at /usr/bin/chromium (apt-get install chromium)")
    base = tmp_path_factory.mktemp("chromium")
    profile = base / "profile"
    profile.mkdir()
    args = [
        chromium,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--no-default-browser-check",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--disable-dev-shm-usage",
        "--disable-extensions",
        "--hide-scrollbars",
        "--mute-audio",
        "--window-size=1280,900",
        f"--user-data-dir={profile}",
        "--remote-debugging-address=127.0.0.1",
        "--remote-debugging-port=0",
        "about:blank",
    ]
    with (base / "chromium.log").open("wb") as log:
        proc = subprocess.Popen(
            args, stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True
        )
    ws: _WebSocket | None = None
    try:
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + _START_TIMEOUT
        lines: list[str] = []
        while len(lines) < 2:
            if proc.poll() is not None:
                tail = (base / "chromium.log").read_text(errors="replace")[-2000:]
                pytest.fail(f"chromium exited with {proc.returncode} at start:\n{tail}")
            if time.monotonic() > deadline:
                pytest.fail(f"chromium wrote no DevToolsActivePort within {_START_TIMEOUT} s")
            if port_file.is_file():
                lines = port_file.read_text().split()
            time.sleep(0.05)
        ws = _WebSocket("127.0.0.1", int(lines[0]), lines[1], timeout=_CALL_TIMEOUT)
        dt = _DevTools(ws)
        target = dt.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        dt.session = dt.call("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        for domain in ("Page", "Runtime", "Log", "Network"):
            dt.call(f"{domain}.enable")
        dt.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": 1280, "height": 900, "deviceScaleFactor": 1, "mobile": False},
        )
        yield dt
    finally:
        if ws is not None:
            with contextlib.suppress(Exception):
                ws.send(json.dumps({"id": 10**6, "method": "Browser.close"}))
            ws.close()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)


def _synthetic_results(root: Path) -> int:
    """Three study directories (one failed); returns the number of PNGs."""
    n = 0
    for i, name in enumerate(("zhou2005", "boettcher2012")):
        study = root / name
        figures = []
        for j, kind in enumerate(("step", "spectrum")):
            fig, ax = new_figure(figsize=(4.0, 2.4))
            ax.plot(range(50), [((k * (i + j + 1)) % 17) / 17 for k in range(50)], label=kind)
            ax.set_xlabel("sample")
            ax.set_ylabel("position (tracks)")
            ax.legend()
            save_figure(fig, study / f"{kind}.png", dpi=80)
            figures.append({"file": f"{kind}.png", "caption": f"{name}: {kind} <response>"})
            n += 1
        claims = [
            {"claim": "seek time", "paper": "5.6 ms", "ours": 5.58, "plant": name, "ok": True},
            {"claim": "<b>residual</b>", "paper": 0.01, "ours": 0.03, "plant": name, "ok": False},
        ]
        summary = {
            "name": name,
            "status": "ok",
            "elapsed_s": 2.5 + i,
            "claims": claims,
            "figures": figures,
            "settle_samples": 24 + i,
            "runs": [{"seek": 10, "k_min": 10}, {"seek": 100, "k_min": 24}],
            "solver": {"lp": "highs", "tol": 1e-9},
            "note": "<img src=x onerror=alert(1)>",
        }
        (study / "summary.json").write_text(json.dumps(summary))
    failed = root / "chen2013"
    failed.mkdir()
    (failed / "summary.json").write_text(
        json.dumps({"name": "chen2013", "status": "failed", "error": "RuntimeError: boom"})
    )
    return n


def test_report_renders_in_chromium_without_errors(devtools, tmp_path):
    n_png = _synthetic_results(tmp_path)
    report = build_report(tmp_path, command="servoshape reproduce all --out results")
    facts, errors, requests = _load(devtools, report.resolve().as_uri())
    assert errors == []
    assert requests == []
    assert facts["resources"] == []  # nothing loaded besides the page (data: URIs aside)
    assert facts["scripts"] == 0  # escaped hostile strings did not become elements
    assert facts["title"] == "servoshape reproduction report"
    assert facts["figures"] == len(facts["images"]) == n_png
    for img in facts["images"]:
        assert img["src"].startswith("data:image/png;base64,")
        assert img["decoded"], img
        assert img["width"] > 0
        assert img["height"] > 0
    assert facts["tables"] >= 3

    shot = devtools.call(
        "Page.captureScreenshot",
        {
            "format": "png",
            "captureBeyondViewport": True,
            "clip": {
                "x": 0,
                "y": 0,
                "width": 1280,
                "height": min(facts["height"], 2400),
                "scale": 1,
            },
        },
    )
    png = base64.b64decode(shot["data"])
    assert png.startswith(b"\x89PNG\r\n\x1a\n")
    width, height = struct.unpack("!II", png[16:24])
    assert (width, height) == (1280, min(facts["height"], 2400))
    (tmp_path / "report-screenshot.png").write_bytes(png)
    if os.environ.get("SERVOSHAPE_SCREENSHOT_DIR"):
        out = Path(os.environ["SERVOSHAPE_SCREENSHOT_DIR"])
        out.mkdir(parents=True, exist_ok=True)
        (out / "report-screenshot.png").write_bytes(png)


def test_checks_catch_broken_images_and_console_errors(devtools, tmp_path):
    page = tmp_path / "broken.html"
    page.write_text(
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>broken</title>"
        "<link rel='icon' href='data:,'></head><body>"
        "<img src='data:image/png;base64,iVBORw0KGgoAAAA='>"
        "<script>console.error('deliberate console error');</script>"
        "<script>throw new Error('deliberate exception');</script>"
        "</body></html>"
    )
    facts, errors, _ = _load(devtools, page.resolve().as_uri())
    assert len(facts["images"]) == 1
    assert not facts["images"][0]["decoded"]
    assert facts["images"][0]["width"] == 0
    assert any("deliberate console error" in e for e in errors), errors
    assert any("deliberate exception" in e for e in errors), errors
