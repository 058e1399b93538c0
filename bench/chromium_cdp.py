"""Headless Chromium driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: JSON messages,
NUL-terminated, on file descriptors 3 and 4), with the standard library only.

Used by ``tests/test_live_view.py`` and ``bench/bench_live_view.py`` (the page's screenshot for
docs/commands.md). Every request the page makes is recorded (``Network.requestWillBeSent``), so a caller can
check that none leaves the machine.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
import time

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
         "--disable-default-apps", "--disable-extensions", "--remote-debugging-pipe"]


def chromium() -> str | None:
    """The path of a Chromium on this machine, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


class Chromium:
    """One headless Chromium with one page; ``send(method, **params)`` -> the result.

    Parameters
    ----------
    width, height : int
        The window, px.
    """

    def __init__(self, width: int = 1400, height: int = 1100):
        exe = chromium()
        if exe is None:
            raise RuntimeError("no Chromium on this machine")
        self.profile = tempfile.mkdtemp(prefix="fidtrack-chromium-")
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def fds():
            os.dup2(to_child_r, 3)
            os.dup2(from_child_w, 4)

        self.proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={self.profile}",
                                      f"--window-size={width},{height}", "about:blank"],
                                     pass_fds=(3, 4), preexec_fn=fds,  # dup2 first; 3, 4 then kept open
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_child_r)
        os.close(from_child_w)
        self._buf = b""
        self._id = 0
        self.events: list[dict] = []
        self.requests: list[str] = []
        targets = self.send("Target.getTargets")["targetInfos"]
        page = next(t for t in targets if t["type"] == "page")
        self.session = self.send("Target.attachToTarget", targetId=page["targetId"], flatten=True)["sessionId"]
        self.send("Network.enable", session=True)
        self.send("Page.enable", session=True)
        self.send("Runtime.enable", session=True)

    def _read_message(self, timeout: float) -> dict:
        import select

        t_end = time.monotonic() + timeout
        while b"\0" not in self._buf:
            left = t_end - time.monotonic()
            if left <= 0 or not select.select([self._from_child], [], [], left)[0]:
                raise TimeoutError("no answer from Chromium")
            chunk = os.read(self._from_child, 1 << 20)
            if not chunk:
                raise RuntimeError("Chromium closed the pipe")
            self._buf += chunk
        msg, self._buf = self._buf.split(b"\0", 1)
        m = json.loads(msg)
        if m.get("method") == "Network.requestWillBeSent":
            self.requests.append(m["params"]["request"]["url"])
        if "method" in m:
            self.events.append(m)
        return m

    def send(self, method: str, session: bool = False, timeout: float = 30.0, **params) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = self.session
        os.write(self._to_child, json.dumps(msg).encode() + b"\0")
        t_end = time.monotonic() + timeout
        while True:
            m = self._read_message(max(0.01, t_end - time.monotonic()))
            if m.get("id") == self._id:
                if "error" in m:
                    raise RuntimeError(f"{method}: {m['error']}")
                return m.get("result", {})

    def pump(self, seconds: float) -> None:
        """Let the page run for ``seconds``, reading the events meanwhile."""
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            try:
                self._read_message(max(0.01, t_end - time.monotonic()))
            except TimeoutError:
                return

    def wait_for(self, expression: str, what: str, timeout: float):
        """Let the page run until ``expression`` is neither null nor false; its value. AssertionError naming
        ``what`` after ``timeout`` s (a test waits for the state it reads, never a fixed sleep: a cold start
        or a busy core only makes it wait longer)."""
        t0 = time.monotonic()
        while True:
            v = self.js(expression)
            if v is not None and v is not False:
                return v
            assert time.monotonic() - t0 < timeout, f"the page never showed {what} in {timeout:.0f} s"
            self.pump(0.2)

    def goto(self, url: str) -> None:
        self.send("Page.navigate", session=True, url=url)

    def js(self, expression: str):
        """The value of a JavaScript expression in the page (promises awaited)."""
        r = self.send("Runtime.evaluate", session=True, expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise RuntimeError(f"{expression}: {r['exceptionDetails']}")
        return r["result"].get("value")

    def screenshot(self, clip: dict | None = None) -> bytes:
        """A PNG of the page (``clip``: {x, y, width, height} in CSS px, or the whole window)."""
        params = {"format": "png"}
        if clip:
            params["clip"] = {**clip, "scale": 1}
            params["captureBeyondViewport"] = True
        return base64.b64decode(self.send("Page.captureScreenshot", session=True, **params)["data"])

    def close(self) -> None:
        try:
            self.send("Browser.close", timeout=5)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._to_child)
        os.close(self._from_child)
        shutil.rmtree(self.profile, ignore_errors=True)
