"""Test helper: a real headless browser (Debian's ``chromium`` package, ``.ci/run`` installs it)
driven over the Chrome DevTools Protocol on ``--remote-debugging-pipe`` (JSON messages ending
in NUL on the child's fds 3 and 4: no WebSocket library, no driver binary). WebGL comes from
SwiftShader, Chromium's software rasterizer, so no GPU or display is needed.

``find_chromium()`` is the executable or None; ``Chromium`` opens one page, navigates it and
takes PNG screenshots; ``close()`` ends the browser (every process it started)."""

from __future__ import annotations

import base64
import json
import os
import select
import shutil
import signal
import subprocess
import tempfile
import time

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")


def find_chromium() -> str | None:
    """``$HELI_CHROMIUM`` or the first Chromium on PATH."""
    explicit = os.environ.get("HELI_CHROMIUM")
    if explicit:
        return explicit
    return next((p for p in map(shutil.which, CANDIDATES) if p), None)


class Chromium:
    """One headless browser with one page (``width`` x ``height`` CSS pixels)."""

    def __init__(self, exe: str, width: int = 1280, height: int = 800):
        self._profile = tempfile.mkdtemp(prefix="heli-chromium-")
        to_child_r, self._w = os.pipe()
        self._r, from_child_w = os.pipe()

        def pipes_on_3_and_4():  # in the child, before exec
            a, b = os.dup(to_child_r), os.dup(from_child_w)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self.proc = subprocess.Popen(
            [exe, "--headless=new", "--no-sandbox", "--remote-debugging-pipe",
             "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--no-first-run",
             "--no-default-browser-check", "--disable-extensions", "--mute-audio",
             f"--user-data-dir={self._profile}", "about:blank"],
            preexec_fn=pipes_on_3_and_4, close_fds=False, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True)
        os.close(to_child_r)
        os.close(from_child_w)
        self._buf, self._id = b"", 0
        try:
            target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
            self._session = self.call("Target.attachToTarget",
                                      {"targetId": target, "flatten": True})["sessionId"]
            self.call("Emulation.setDeviceMetricsOverride",
                      {"width": width, "height": height, "deviceScaleFactor": 1,
                       "mobile": False}, page=True)
            self.call("Page.enable", page=True)
        except Exception:
            self.close()
            raise

    def call(self, method: str, params: dict | None = None, page: bool = False,
             timeout_s: float = 30.0) -> dict:
        """One DevTools command (on the page's session with ``page``); its result."""
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params or {}}
        if page:
            msg["sessionId"] = self._session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout_s
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise RuntimeError(f"{method}: {reply['error']}")
                    return reply.get("result", {})
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"Chromium did not answer {method} within {timeout_s} s")
            if select.select([self._r], [], [], left)[0]:
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    raise RuntimeError(f"Chromium exited (rc {self.proc.poll()}) during {method}")
                self._buf += chunk

    def navigate(self, url: str) -> None:
        self.call("Page.navigate", {"url": url}, page=True)

    def screenshot(self, retries: int = 20) -> bytes:
        """The page as PNG bytes (retried while a navigation is still committing: "Not
        attached to an active page")."""
        for attempt in range(retries + 1):
            try:
                data = self.call("Page.captureScreenshot", {"format": "png"}, page=True,
                                 timeout_s=60.0)["data"]
                return base64.b64decode(data)
            except RuntimeError as exc:
                if "Not attached" not in str(exc) or attempt == retries:
                    raise
                time.sleep(0.5)
        raise AssertionError("unreachable")

    def close(self) -> None:
        try:
            if self.proc.poll() is None:
                self.call("Browser.close", timeout_s=5.0)
        except Exception:  # noqa: BLE001 - killed below
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)  # what is left of it: renderer, GPU
        except ProcessLookupError:
            pass
        self.proc.wait()
        for fd in (self._w, self._r):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self._profile, ignore_errors=True)
