"""A tiny Chrome DevTools Protocol client: headless Chromium loads a page and screenshots it."""

from __future__ import annotations

import base64
import json
import re
import subprocess
import tempfile
import time
from pathlib import Path

CHROMIUM = Path("/usr/bin/chromium")
# The closed network makes Chromium's background services hang or fail: switch them all off.
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
)


class Browser:
    """Headless Chromium driven over CDP (one page); use as a context manager."""

    def __init__(self, width: int = 1280, height: int = 800, timeout_s: float = 30.0) -> None:
        self._dir = tempfile.TemporaryDirectory()
        args = [str(CHROMIUM), *FLAGS, f"--user-data-dir={self._dir.name}"]
        args.append(f"--window-size={width},{height}")
        self.proc = subprocess.Popen(args, stderr=subprocess.PIPE, text=True)
        self.timeout_s, self._id = timeout_s, 0
        self._ws = None
        self.session = None

    def __enter__(self) -> Browser:
        from websockets.sync.client import connect

        url = self._devtools_url()
        self._ws = connect(url, max_size=64 * 2**20, open_timeout=self.timeout_s)
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)[
            "sessionId"
        ]
        self.call("Page.enable")
        return self

    def _devtools_url(self) -> str:
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            line = self.proc.stderr.readline()
            found = re.search(r"DevTools listening on (ws://\S+)", line)
            if found:
                return found.group(1)
            if not line and self.proc.poll() is not None:
                break
        raise RuntimeError("Chromium did not start its DevTools endpoint")

    def call(self, method: str, **params) -> dict:
        """Send one command and wait for its answer (events in between are skipped)."""
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if self.session is not None and not method.startswith("Target."):
            msg["sessionId"] = self.session
        self._ws.send(json.dumps(msg))
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            reply = json.loads(self._ws.recv(timeout=self.timeout_s))
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
        raise TimeoutError(method)

    def goto(self, url: str) -> None:
        """Navigate (returns once the navigation is committed; the page then keeps loading)."""
        self.call("Page.navigate", url=url)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page."""
        return self.call("Runtime.evaluate", expression=expression, returnByValue=True)[
            "result"
        ].get("value")

    def wait_for(self, expression: str, timeout_s: float = 60.0) -> bool:
        """Poll until `expression` is truthy in the page."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.evaluate(expression):
                return True
            time.sleep(0.25)
        return False

    def screenshot(self, path: Path) -> Path:
        """Write a PNG of the viewport."""
        data = self.call("Page.captureScreenshot", format="png")["data"]
        path.write_bytes(base64.b64decode(data))
        return path

    def __exit__(self, *exc) -> None:
        if self._ws is not None:
            self._ws.close()
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=10)
        self._dir.cleanup()
