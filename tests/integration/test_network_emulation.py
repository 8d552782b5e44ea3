"""Each emulated network effect over Zenoh, with its counts in metrics.json: delay (the
age at use), jitter and the reordering it causes, the rate cap (throttled, and what
crosses the capped link), and wall-time delivery in realtime."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SWARM = [sys.executable, "-m", "swarm_runtime.cli"]
pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]


def _run(out: Path, *sets: str, offline: bool = False) -> dict:
    args = ["run", "scenarios/demo.yaml", "--out", str(out), "--set", "duration_s=4"]
    for s in sets:
        args += ["--set", s]
    res = subprocess.run(
        SWARM + args + (["--offline"] if offline else []),
        cwd=ROOT, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-3000:] + res.stdout[-2000:]
    m: dict = json.loads((out / "metrics.json").read_text())
    return m


def _agents(m: dict) -> list[dict]:
    return list(m["reliability"]["per_agent"].values())


def test_delay_holds_messages_and_their_age_at_use_is_in_metrics(tmp_path: Path) -> None:
    m = _run(tmp_path / "net", "faults.delay.mean_ms=150")
    for a in _agents(m):
        assert a["delayed"] >= 0.9 * a["delivered"] > 0  # every message, but the last
        assert a["late"] > 0 and a["throttled"] == 0 and a["reordered"] == 0
        assert a["pvo_age_p50_ms"] == a["share_age_p99_ms"] == 200  # frame k + 2
    assert m["rpe_rmse_m"] < 1.0
    off = _run(tmp_path / "off", "faults.delay.mean_ms=150", offline=True)
    assert off["rpe_rmse_m"] == m["rpe_rmse_m"] and off["match"] == m["match"]


def test_jitter_reorders_messages_and_spreads_their_ages(tmp_path: Path) -> None:
    m = _run(tmp_path / "net", "faults.delay.mean_ms=100", "faults.delay.jitter_ms=80")
    agents = _agents(m)
    assert sum(a["reordered"] for a in agents) > 0
    assert all(a["age_p99_ms"] > a["age_p50_ms"] for a in agents)


def test_the_rate_cap_throttles_and_bounds_what_crosses_each_link(tmp_path: Path) -> None:
    cap, burst, queue, seconds = 400.0, 1000.0, 500.0, 4.0  # [B/s] under a demo agent's 0.8 kB/s
    m = _run(
        tmp_path / "net",
        f"faults.rate_cap.bytes_per_s={cap}",
        f"faults.rate_cap.queue_bytes={queue}",
    )
    n = m["drones"]
    for a, comm in zip(_agents(m), m["comm"]["per_agent"].values(), strict=True):
        assert a["throttled"] > 0 and a["delayed"] > 0  # queued, then dropped
        assert comm["tx_bytes_per_s"] > 1.5 * cap  # offered
        # delivered: each of the n - 1 senders' cap, burst and queue over the run, in
        # messages of the size this agent sends (the meter's rx bytes add the key)
        size = comm["tx_bytes_per_s"] / comm["tx_msgs_per_s"]
        most = (n - 1) * (cap + (burst + queue) / seconds) / size
        assert comm["rx_msgs_per_s"] <= 1.1 * most, (comm["rx_msgs_per_s"], most)


def test_realtime_delivers_after_the_delay_in_wall_time(tmp_path: Path) -> None:
    m = _run(tmp_path / "rt", "mode=realtime", "faults.delay.mean_ms=30")
    for a in _agents(m):
        assert a["delayed"] > 0
        assert a["pvo_age_p50_ms"] >= 30  # held 30 ms after it came, used after that
    assert m["rpe_rmse_m"] < 1.0
