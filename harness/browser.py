"""Headless Chromium driven over the DevTools protocol on a pipe (no extra package, no network).

    with Browser() as b:
        page = b.open("results/report/index.html")
        page.evaluate("document.images.length")
        page.errors              # console errors, uncaught exceptions and failed loads so far
        page.screenshot("shot.png")

Chromium is Debian's ``chromium`` package (``tools/ensure_chromium.sh`` installs it when root);
``find_chromium`` raises ``ChromiumMissing`` saying what to install when it is not there. The
browser talks on file descriptors 3 and 4 (``--remote-debugging-pipe``): one JSON message per
NUL-terminated chunk.
"""
from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time

NAMES = ("chromium", "chromium-browser")


class ChromiumMissing(RuntimeError):
    pass


class BrowserError(RuntimeError):
    pass


def find_chromium() -> str:
    """The Chromium executable ($GRIDRT_CHROMIUM, else chromium on PATH)."""
    exe = os.environ.get("GRIDRT_CHROMIUM")
    if exe:
        if not os.access(exe, os.X_OK):
            raise ChromiumMissing(f"GRIDRT_CHROMIUM={exe} is not an executable")
        return exe
    for name in NAMES:
        found = shutil.which(name)
        if found:
            return found
    raise ChromiumMissing("headless Chromium not found: install Debian's package ('apt-get install chromium' as "
                          "root, or run 'make setup' as root), or set GRIDRT_CHROMIUM to a Chromium executable")


class Browser:
    """One headless Chromium process; ``open`` gives a ``Page``. Use as a context manager."""

    def __init__(self, width: int = 1500, height: int = 1000, timeout: float = 60.0):
        self.timeout = timeout
        self._profile = tempfile.mkdtemp(prefix="gridrt-chromium-")
        to_browser, self._write = os.pipe()
        self._read, from_browser = os.pipe()

        def wire():  # in the child: the protocol's fds 3 (it reads) and 4 (it writes)
            # copies above 9 first, so that neither end is overwritten (or left close-on-exec) on the way
            a, b = fcntl.fcntl(to_browser, fcntl.F_DUPFD, 10), fcntl.fcntl(from_browser, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self._proc = subprocess.Popen(
            [find_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--remote-debugging-pipe",
             "--disable-dev-shm-usage", "--no-first-run", "--no-default-browser-check", "--disable-extensions",
             "--mute-audio", f"--user-data-dir={self._profile}", f"--window-size={width},{height}", "about:blank"],
            preexec_fn=wire, close_fds=False, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        os.close(to_browser)
        os.close(from_browser)
        self._buf = b""
        self._id = 0
        self.events: list[dict] = []

    def __enter__(self) -> "Browser":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self._proc.poll() is None:
            try:
                self._send("Browser.close")
                self._proc.wait(timeout=10)
            except (OSError, subprocess.TimeoutExpired, BrowserError):
                self._proc.kill()
                self._proc.wait()
        for fd in (self._read, self._write):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self._profile, ignore_errors=True)

    # the protocol -----------------------------------------------------------------------------
    def _send(self, method: str, params: dict | None = None, session: str | None = None) -> int:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        data = memoryview(json.dumps(msg).encode() + b"\0")
        try:
            while data:
                data = data[os.write(self._write, data):]
        except BrokenPipeError:
            raise BrowserError(f"Chromium exited (status {self._proc.poll()}) before {method}") from None
        return self._id

    def _recv(self, deadline: float) -> dict:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([self._read], [], [], left)[0]:
                raise BrowserError(f"no answer from Chromium within {self.timeout:.0f} s")
            chunk = os.read(self._read, 1 << 20)
            if not chunk:
                raise BrowserError(f"Chromium exited (status {self._proc.poll()})")
            self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        return json.loads(msg)

    def call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        """Send a command and wait for its result; events arriving meanwhile go to ``events``."""
        i = self._send(method, params, session)
        deadline = time.monotonic() + self.timeout
        while True:
            msg = self._recv(deadline)
            if msg.get("id") == i:
                if "error" in msg:
                    raise BrowserError(f"{method}: {msg['error'].get('message')}")
                return msg.get("result", {})
            self.events.append(msg)

    def wait_for(self, method: str, session: str) -> dict:
        deadline = time.monotonic() + self.timeout
        seen = 0
        while True:
            for e in self.events[seen:]:
                if e.get("method") == method and e.get("sessionId") == session:
                    return e
            seen = len(self.events)
            self.events.append(self._recv(deadline))

    def open(self, path_or_url: str) -> "Page":
        """A new tab showing ``path_or_url`` (a file path or a URL), after its load event."""
        url = path_or_url if "://" in path_or_url else "file://" + os.path.abspath(path_or_url)
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            self.call(f"{domain}.enable", session=session)
        page = Page(self, session)
        self.call("Page.navigate", {"url": url}, session=session)
        self.wait_for("Page.loadEventFired", session)
        return page


class Page:
    """A tab of a ``Browser``."""

    def __init__(self, browser: Browser, session: str):
        self.browser, self.session = browser, session

    def evaluate(self, expression: str):
        """The value of a JavaScript expression (JSON-serialisable values only)."""
        r = self.browser.call("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                                   "awaitPromise": True}, session=self.session)
        if "exceptionDetails" in r:
            raise BrowserError(f"{expression!r}: {r['exceptionDetails'].get('text')}")
        return r["result"].get("value")

    @property
    def errors(self) -> list[str]:
        """Console errors, uncaught exceptions and failed loads of this tab so far."""
        out = []
        for e in self.browser.events:
            if e.get("sessionId") != self.session:
                continue
            p = e.get("params", {})
            if e.get("method") == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append("console: " + " ".join(str(a.get("value", a.get("description", ""))) for a in p["args"]))
            elif e.get("method") == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.append(f"exception: {d.get('text')} {d.get('exception', {}).get('description', '')}".strip())
            elif e.get("method") == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(f"log: {p['entry'].get('text')} {p['entry'].get('url', '')}".strip())
        return out

    def screenshot(self, path: str, full_page: bool = True, clip: dict | None = None) -> str:
        """A PNG of the page (``full_page``: all of it, not only the window), or of ``clip``
        ({'x', 'y', 'width', 'height'} in CSS pixels)."""
        params = {"format": "png", "captureBeyondViewport": full_page}
        if clip:
            params["clip"] = {**clip, "scale": 1}
        data = self.browser.call("Page.captureScreenshot", params, session=self.session)["data"]
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "wb") as f:
            f.write(base64.b64decode(data))
        return path
