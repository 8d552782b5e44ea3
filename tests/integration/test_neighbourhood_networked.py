"""Bounded neighbourhoods over Zenoh: an agent subscribes to its members' keys only."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SWARM = [sys.executable, "-m", "swarm_runtime.cli"]
pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]
SETS = ["--set", "duration_s=6", "--set", "estimator.max_neighbours=2"]


def _run(args: list[str], timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        SWARM + args, cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=False
    )


def _metrics(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


def test_a_networked_neighbourhood_receives_only_its_members_and_equals_offline(
    tmp_path: Path,
) -> None:
    net, off = tmp_path / "net", tmp_path / "off"
    res = _run(["run", "scenarios/demo.yaml", "--out", str(net), *SETS])
    assert res.returncode == 0, res.stderr + res.stdout
    res = _run(["run", "scenarios/demo.yaml", "--out", str(off), "--offline", *SETS])
    assert res.returncode == 0, res.stderr + res.stdout
    a, b = _metrics(net), _metrics(off)
    assert a["rpe_rmse_m"] == b["rpe_rmse_m"]
    for agent in ("0", "3"):
        ta, tb = a["comm"]["per_agent"][agent], b["comm"]["per_agent"][agent]
        # two members of four neighbours: PVO and poses per frame, a state per second each
        assert ta["rx_msgs_per_s"] == pytest.approx(42.0, rel=0.05)
        assert ta["rx_msgs_per_s"] == tb["rx_msgs_per_s"]
    # every pair an agent reports is one of its members: 2 per agent-frame
    rows = (net / "estimates.csv").read_text().splitlines()[1:]
    assert len(rows) == 5 * 60 * 2


def test_subscriptions_follow_a_changing_neighbourhood_as_offline(tmp_path: Path) -> None:
    """swarm-pass-16 for 14 s: pairs leave UWB range at 1.1 s and come back at 12 s. The
    networked agents undeclare and declare their members' keys as the sets change; with
    a subscription stuck (or missing) a frame would wait for or miss a member and the
    estimates would part from the offline run's."""
    sets = ["--set", "duration_s=14", "--set", "estimator.max_neighbours=6"]
    net, off = tmp_path / "net", tmp_path / "off"
    res = _run(["run", "scenarios/swarm-pass-16.yaml", "--out", str(net), *sets], timeout=420)
    assert res.returncode == 0, res.stderr + res.stdout
    res = _run(["run", "scenarios/swarm-pass-16.yaml", "--out", str(off), "--offline", *sets])
    assert res.returncode == 0, res.stderr + res.stdout
    a, b = _metrics(net), _metrics(off)
    regrouped = {d: r["regrouped"] for d, r in a["reliability"]["per_agent"].items()}
    assert sum(regrouped.values()) >= 8, regrouped
    assert regrouped == {d: r["regrouped"] for d, r in b["reliability"]["per_agent"].items()}
    assert a["rpe_rmse_m"] == b["rpe_rmse_m"]
    # the same messages, but for the full state a member sends after a frame on which it
    # then leaves: over the network it may come before or after the next frame starts
    # (and is then not taken); the estimates do not use such a state (_settled_state)
    for agent in a["comm"]["per_agent"]:
        ta, tb = a["comm"]["per_agent"][agent], b["comm"]["per_agent"][agent]
        assert abs(ta["rx_msgs_per_s"] - tb["rx_msgs_per_s"]) * 14 <= 2.01, agent
