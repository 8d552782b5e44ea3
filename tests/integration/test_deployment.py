"""Deployment shapes: the peer mesh, an external router, and the live monitor."""

from __future__ import annotations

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


def test_peer_mesh_run_gives_the_same_estimates_as_the_router(tmp_path: Path) -> None:
    runs = {}
    for mode in ("router", "peer"):
        out = tmp_path / mode
        res = subprocess.run(
            [
                *SWARM,
                "run",
                "scenarios/demo.yaml",
                "--out",
                str(out),
                "--set",
                "duration_s=3",
                "--set",
                f"network.mode={mode}",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=180,
            check=False,
        )
        assert res.returncode == 0, res.stderr
        runs[mode] = json.loads((out / "metrics.json").read_text())
    assert runs["peer"]["frames"] == 30
    assert runs["peer"]["rpe_rmse_m"] == runs["router"]["rpe_rmse_m"]  # lockstep: identical


def test_monitor_shows_the_live_swarm(tmp_path: Path) -> None:
    port = free_tcp_port()
    run = subprocess.Popen(
        [
            *SWARM,
            "run",
            "scenarios/demo.yaml",
            "--out",
            str(tmp_path / "run"),
            "--set",
            "duration_s=120",  # long enough to outlive the monitor; stopped below
            "--set",
            f"network.router_listen=tcp/127.0.0.1:{port}",
            "--set",
            "network.run_id=montest",
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        est = tmp_path / "run" / "estimates.csv"
        deadline = time.monotonic() + 90
        while not (est.is_file() and est.stat().st_size > 5_000):  # the swarm is flying
            assert time.monotonic() < deadline and run.poll() is None, "the run did not start"
            time.sleep(0.2)
        mon = subprocess.run(
            [
                *SWARM,
                "monitor",
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--run-id",
                "montest",
                "--plain",
                "--duration",
                "4",
                "--interval",
                "1",
            ],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
    finally:
        run.send_signal(2)
        run.wait(timeout=30)
    assert mon.returncode == 0, mon.stderr
    last = mon.stdout.strip().split("drone")[-1].splitlines()[1:]
    rows = {int(line.split()[0]): line.split() for line in last if line.strip()}
    assert set(rows) == {0, 1, 2, 3, 4}, mon.stdout
    for cols in rows.values():
        alive, frame, hz, tx, rpe = cols[1], int(cols[2]), float(cols[3]), float(cols[4]), cols[7]
        assert alive == "yes" and frame > 0 and hz > 1.0 and tx > 0
        assert rpe != "-" and float(rpe) < 2.0
