"""The live view of a running demo, opened in headless Chromium: the page is Rerun's
viewer and its 3D view shows the drones (orange markers) and the trees.

Chromium comes from `make test` (the Makefile's `chromium` step apt-get installs it when
missing on a root machine); the test skips only where that cannot work (not root, or no
apt-get). Set SWARM_VIEW_SCREENSHOT=PATH to keep the screenshot (docs/view.png).
"""

from __future__ import annotations

import io
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from swarm_runtime.net.transport import free_tcp_port
from swarm_runtime.view.browser import browser, find_chromium
from swarm_runtime.view.style import TREE_RGB, TRUTH_RGB

pytestmark = [pytest.mark.slow, pytest.mark.multiprocess, pytest.mark.timeout(600)]

ROOT = Path(__file__).resolve().parents[3]
PAGE_TIMEOUT_S = 360.0  # [s] for the viewer to load and draw the drones (2 busy cores)


def _chromium_or_skip() -> None:
    if find_chromium() is not None:
        return
    if os.geteuid() == 0 and shutil.which("apt-get"):
        pytest.fail("no chromium on a root machine with apt-get: run `make test` (it installs it)")
    pytest.skip("no chromium, and this machine cannot install it (not root, or no apt-get)")


def pixels_near(png: bytes, rgb: tuple[int, int, int], tol: int = 40) -> int:
    """How many pixels of a PNG are within ``tol`` of ``rgb`` in every channel."""
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    return int(np.all(np.abs(img - np.array(rgb)) <= tol, axis=-1).sum())


def _wait_for_line(log: Path, prefix: str, proc: subprocess.Popen[bytes], timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        for line in log.read_text(errors="replace").splitlines():
            if line.startswith(prefix):
                return line.removeprefix(prefix).strip()
        time.sleep(0.2)
    pytest.fail(f"no {prefix!r} line from swarm run: {log.read_text(errors='replace')[-2000:]}")


def _wait_for_port(port: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    pytest.fail(f"the web viewer never listened on port {port}")


def _left_over(marker: str) -> list[int]:
    """PIDs of processes whose command line names ``marker`` (this test's directory)."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            try:
                if marker in (d / "cmdline").read_bytes().decode(errors="replace"):
                    out.append(int(d.name))
            except OSError:
                continue
    return out


def _screenshot_until_drones(url: str, out: Path) -> bytes:
    """Screenshots every few seconds until the drones show; the last one."""
    with browser() as b:
        b.open(url)
        deadline = time.monotonic() + PAGE_TIMEOUT_S
        while True:
            time.sleep(8.0)
            png = b.screenshot(out)
            if pixels_near(png, TRUTH_RGB) > 150 or time.monotonic() > deadline:
                break
        assert b.evaluate("document.title") == "Rerun Viewer"
        assert b.evaluate("document.querySelectorAll('canvas').length") >= 1
        text = str(b.evaluate("document.body.innerText")).lower()
        assert "error" not in text and "failed" not in text
    return png


def test_swarm_run_view_shows_the_drones_in_headless_chromium(tmp_path: Path) -> None:
    _chromium_or_skip()
    run_dir, log = tmp_path / "run", tmp_path / "launcher.log"
    port = free_tcp_port()
    argv = [
        sys.executable, "-m", "swarm_runtime.cli", "run", "scenarios/demo.yaml",
        "--view", "--view-port", str(port), "--out", str(run_dir),
        "--set", "mode=realtime", "--set", "duration_s=300",
    ]  # fmt: skip
    with log.open("wb") as f:
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=f, stderr=subprocess.STDOUT)
    try:
        url = _wait_for_line(log, "live view:", proc, 60.0)
        _wait_for_port(port, 60.0)
        png = _screenshot_until_drones(url, tmp_path / "view.png")
    finally:
        proc.send_signal(signal.SIGINT)  # the launcher stops its children and the viewer
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)
    if os.environ.get("SWARM_VIEW_SCREENSHOT"):
        shutil.copyfile(tmp_path / "view.png", os.environ["SWARM_VIEW_SCREENSHOT"])
    orange, green = pixels_near(png, TRUTH_RGB), pixels_near(png, TREE_RGB, tol=30)
    assert orange > 150, f"{orange} drone-coloured pixels: the scene is not drawn"
    assert green > 500, f"{green} tree-coloured pixels: the trees are not drawn"
    assert (run_dir / "logs" / "view.log").is_file()
    assert _left_over(str(tmp_path)) == []  # the viewer was reaped with the run
