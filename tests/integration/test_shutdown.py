"""The launcher never leaves a process behind: Ctrl-C, SIGTERM and its own SIGKILL."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm_runtime.report import write_report

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]


def _children_of_run(run_dir: Path) -> list[int]:
    """PIDs of world / agent processes started for this run directory."""
    out = subprocess.run(
        ["pgrep", "-f", str(run_dir / "scenario.yaml")], capture_output=True, text=True
    )
    return [int(x) for x in out.stdout.split()]


def _start(run_dir: Path) -> subprocess.Popen[bytes]:
    argv = [
        sys.executable,
        "-m",
        "swarm_runtime.cli",
        "run",
        "scenarios/demo.yaml",
        "--out",
        str(run_dir),
        "--set",
        "duration_s=120",
    ]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _wait_for_frames(run_dir: Path, proc: subprocess.Popen[bytes], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    est = run_dir / "estimates.csv"
    while time.monotonic() < deadline:
        if est.is_file() and est.stat().st_size > 20_000:
            return
        assert proc.poll() is None, "the run ended before it was interrupted"
        time.sleep(0.2)
    raise AssertionError("no frames recorded in time")


def _wait_gone(run_dir: Path, timeout_s: float) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        left = _children_of_run(run_dir)
        if not left:
            return []
        time.sleep(0.2)
    return _children_of_run(run_dir)


def _kill_leftovers(pids: list[int]) -> None:
    for pid in pids:  # only the processes this test's run started
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_stops_every_child_within_5_s(tmp_path: Path, sig: signal.Signals) -> None:
    run_dir = tmp_path / "run"
    proc = _start(run_dir)
    try:
        _wait_for_frames(run_dir, proc, 90)
        assert _children_of_run(run_dir)
        t0 = time.monotonic()
        proc.send_signal(sig)
        code = proc.wait(timeout=15)
        left = _wait_gone(run_dir, 5.0)
        assert not left, f"left behind: {left}"
        assert time.monotonic() - t0 < 8.0
        assert code != 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        _kill_leftovers(_children_of_run(run_dir))
    report = write_report(run_dir)  # what was written stays readable
    assert report.document["frames"] > 0 and report.document["finished"] is False


def test_sigkill_of_the_launcher_leaves_no_orphan(tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    proc = _start(run_dir)
    try:
        _wait_for_frames(run_dir, proc, 90)
        assert _children_of_run(run_dir)
        proc.kill()
        proc.wait(timeout=10)
        left = _wait_gone(run_dir, 5.0)
        assert not left, f"orphans: {left}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        _kill_leftovers(_children_of_run(run_dir))
    report = write_report(run_dir)
    assert report.document["frames"] > 0


RESTART = """
name: restart-test
seed: 6
duration_s: 10
formation: {drones: 5, radius_m: 4.0}
trajectory: {start_m: [-10, 0], length_m: 20}
faults:
  restart_on_failure: true
  late_joins: [{drone: 4, at_s: 3.0}]
"""


def test_unplanned_death_is_reported_and_restarted_and_a_late_agent_joins(
    tmp_path: Path,
) -> None:
    sc = tmp_path / "restart.yaml"
    sc.write_text(RESTART)
    run_dir = tmp_path / "run"
    argv = [sys.executable, "-m", "swarm_runtime.cli", "run", str(sc), "--out", str(run_dir)]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for_frames(run_dir, proc, 90)
        victims = subprocess.run(
            ["pgrep", "-f", "--", f"--id 1 --scenario {run_dir}"], capture_output=True, text=True
        ).stdout.split()
        assert len(victims) == 1
        os.kill(int(victims[0]), signal.SIGKILL)  # the agent this test's run started
        assert proc.wait(timeout=180) == 1  # restarted, but it did not finish every frame
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        _kill_leftovers(_children_of_run(run_dir))
    run = json.loads((run_dir / "run.json").read_text())
    assert any("agent-1 exited with status -9" in f for f in run["failures"]), run["failures"]
    assert run["outcome"] == {"code": 1, "reason": run["failures"][0]} and not run["finished"]
    assert run["restarts"].get("1") == 1 and (run_dir / "logs" / "agent-1.r1.log").exists()
    assert "4" not in run["restarts"]  # a late join is a start, not a restart
    frames = {}
    for line in (run_dir / "frames.csv").read_text().splitlines()[1:]:
        f, agent = (int(x) for x in line.split(",")[:2])
        frames.setdefault(agent, set()).add(f)
    assert min(frames[4]) == 30 and max(frames[4]) == 99  # joined at 3 s, ran to the end
    assert max(frames[1]) == 99  # the restarted agent reached the end
