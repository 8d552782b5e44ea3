"""``swarm record``: a run directory of a swarm recorded from the network equals the
launcher's own (same RPE, matches and message counts), on a router the user started."""

from __future__ import annotations

import contextlib
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm_runtime.net.transport import free_tcp_port

ROOT = Path(__file__).resolve().parents[2]
SWARM = [sys.executable, "-m", "swarm_runtime.cli"]
pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]


def _start(argv: list[str], log: Path) -> subprocess.Popen[bytes]:
    return subprocess.Popen(
        [*SWARM, *argv], cwd=ROOT, stdout=log.open("wb"), stderr=subprocess.STDOUT
    )


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(timeout=10)
        if p.poll() is None:
            p.kill()
            p.wait()


def test_record_writes_the_launchers_run_directory(tmp_path: Path) -> None:
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    sets = ["--set", "duration_s=3", "--set", "network.run_id=rec1"]
    router = _start(["router", "--listen", endpoint], tmp_path / "router.log")
    procs = [router]
    try:
        time.sleep(1.0)  # the router listens
        recorder = _start(
            ["record", "scenarios/demo.yaml", *sets, "--connect", endpoint, "--run-id", "rec1",
             "--out", str(tmp_path / "recorded")],
            tmp_path / "record.log",
        )  # fmt: skip
        procs.append(recorder)
        time.sleep(1.0)  # the recorder subscribes before the flight
        run = subprocess.run(
            [*SWARM, "run", "scenarios/demo.yaml", *sets, "--set",
             f"network.router_endpoint={endpoint}", "--out", str(tmp_path / "launched")],
            cwd=ROOT, capture_output=True, text=True, timeout=180, check=False,
        )  # fmt: skip
        assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
        assert recorder.wait(timeout=60) == 0, (tmp_path / "record.log").read_text()[-2000:]
    finally:
        _stop(procs)
    a = json.loads((tmp_path / "launched" / "metrics.json").read_text())
    b = json.loads((tmp_path / "recorded" / "metrics.json").read_text())
    assert b["finished"] and b["frames"] == a["frames"] == 30
    assert b["rpe_rmse_m"] == a["rpe_rmse_m"] and b["match"] == a["match"]
    assert b["comm"]["per_agent"] == a["comm"]["per_agent"]  # the agents' own meters
    assert json.loads((tmp_path / "recorded" / "run.json").read_text())["network"].startswith(
        "recorder tcp/127.0.0.1"
    )
