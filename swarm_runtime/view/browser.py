"""Headless Chromium: screenshots of the web view, for the tests and the docs.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``:
JSON messages ending in NUL on file descriptors 3 and 4), so no WebSocket client is
needed. Rerun's web viewer draws with WebGL; without a GPU, Chromium renders it with
SwiftShader (``--use-angle=swiftshader --enable-unsafe-swiftshader``). The flags that turn
off background networking keep Chromium from reaching for the internet.
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from swarm_runtime.errors import LaunchError

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
FLAGS = (
    "--headless",
    "--no-sandbox",  # as root (CI); the page is our own viewer on loopback
    "--disable-gpu",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--remote-debugging-pipe",
)


class BrowserError(LaunchError):
    """Chromium is missing, failed to start, or did not answer."""


def find_chromium() -> str | None:
    """The path of a Chromium (or Chrome) executable, or None."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _high_fd(fd: int) -> int:
    """``fd`` moved to a number >= 10 (so that 3 and 4 are free to dup onto)."""
    high = fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10)
    os.close(fd)
    return high


class Browser:
    """One headless Chromium with one page, driven over the DevTools pipe."""

    def __init__(self, width: int = 1280, height: int = 800, chromium: str | None = None) -> None:
        exe = chromium or find_chromium()
        if exe is None:
            raise BrowserError("no chromium on PATH: apt-get install chromium")
        self._profile = tempfile.mkdtemp(prefix="swarm-chromium-")
        to_r, self._to_w = (_high_fd(fd) for fd in os.pipe())
        self._from_r, from_w = (_high_fd(fd) for fd in os.pipe())
        argv = [exe, *FLAGS, f"--user-data-dir={self._profile}", f"--window-size={width},{height}"]
        # bash puts the pipe ends on 3 and 4, where Chromium expects them
        redirect = f'exec "$0" "$@" 3<&{to_r} 4>&{from_w} {to_r}<&- {from_w}>&-'
        self.proc = subprocess.Popen(
            ["bash", "-c", redirect, *argv],
            pass_fds=(to_r, from_w),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_r)
        os.close(from_w)
        self._buf = b""
        self._id = 0
        self._session = ""
        try:
            target = self.call("Target.createTarget", {"url": "about:blank"})
            attached = self.call(
                "Target.attachToTarget", {"targetId": target["targetId"], "flatten": True}
            )
            self._session = attached["sessionId"]
        except BaseException:
            self.close()
            raise

    def call(
        self, method: str, params: dict[str, Any] | None = None, timeout_s: float = 60.0
    ) -> Any:
        """Send one DevTools command (to the page once attached); its result."""
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if self._session:
            msg["sessionId"] = self._session
        os.write(self._to_w, json.dumps(msg).encode() + b"\0")
        reply = self._reply(self._id, timeout_s)
        if "error" in reply:
            raise BrowserError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    def _reply(self, wanted: int, timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                msg = json.loads(raw)
                if msg.get("id") == wanted:
                    return dict(msg)
            left = deadline - time.monotonic()
            ready, _, _ = select.select([self._from_r], [], [], max(left, 0.0))
            if not ready:
                raise BrowserError(f"chromium did not answer within {timeout_s:.0f} s")
            chunk = os.read(self._from_r, 1 << 20)
            if not chunk:
                raise BrowserError("chromium closed its DevTools pipe (it exited)")
            self._buf += chunk

    def open(self, url: str) -> None:
        self.call("Page.navigate", {"url": url})

    def screenshot(self, path: Path) -> bytes:
        """A PNG of the page, written to ``path``; returns its bytes."""
        shot = self.call("Page.captureScreenshot", {"format": "png"}, timeout_s=180.0)
        data = base64.b64decode(shot["data"])
        path.write_bytes(data)
        return data

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page."""
        result = self.call("Runtime.evaluate", {"expression": expression, "returnByValue": True})
        return result.get("result", {}).get("value")

    def close(self) -> None:
        """Close Chromium (politely, then by PID) and remove its profile."""
        with contextlib.suppress(BrowserError, OSError):
            self._session = ""
            self.call("Browser.close", timeout_s=5.0)
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=5.0)
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(timeout=5.0)
        for fd in (self._to_w, self._from_r):
            with contextlib.suppress(OSError):
                os.close(fd)
        shutil.rmtree(self._profile, ignore_errors=True)


@contextlib.contextmanager
def browser(width: int = 1280, height: int = 800) -> Iterator[Browser]:
    """A headless Chromium, always closed."""
    b = Browser(width, height)
    try:
        yield b
    finally:
        b.close()
