"""Real multi-process runs: a router, a world process and 5 agent processes over Zenoh."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SWARM = [sys.executable, "-m", "swarm_runtime.cli"]
pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]


def _run(args: list[str], timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        SWARM + args, cwd=ROOT, capture_output=True, text=True, timeout=timeout, check=False
    )


def _agent_pids() -> set[int]:
    out = subprocess.run(["pgrep", "-f", "-m", "agents --id"], capture_output=True, text=True)
    return {int(x) for x in out.stdout.split()} - {os.getpid()}


def _metrics(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "demo"
    res = _run(["run", "scenarios/demo.yaml", "--out", str(out), "--set", "duration_s=6"])
    assert res.returncode == 0, res.stderr + res.stdout
    return out


def test_networked_run_writes_a_complete_run_directory(demo_run: Path) -> None:
    m = _metrics(demo_run)
    assert m["drones"] == 5 and m["frames"] == 60 and m["mode"] == "lockstep"
    assert m["pgo"] is True and m["matcher"] == "simple@0.99"
    assert 0.0 < m["rpe_rmse_m"] < 5.0
    assert set(m["rpe_rmse_m_per_drone"]) == {"0", "1", "2", "3", "4"}
    assert m["match"]["f1"] > 0.5
    for agent in m["comm"]["per_agent"].values():
        # PVO and poses once per frame, the full state once per second; four neighbours
        assert agent["tx_msgs_per_s"] == pytest.approx(21.0, rel=0.01)
        assert agent["rx_msgs_per_s"] == pytest.approx(84.0, rel=0.01)
        assert set(agent["by_topic"]) == {"pvo", "poses", "state"}
        assert agent["by_topic"]["state"]["tx_msgs_per_s"] == pytest.approx(1.0)
    assert m["comm"]["sim_feed"]["mean_rx_bytes_per_s"] > 0
    assert m["latency_ms"]["p50"] > 0
    for name in ("estimates.csv", "comm.csv", "frames.csv", "scenario.yaml", "run.json"):
        assert (demo_run / name).stat().st_size > 0
    for plot in ("trajectories", "rpe", "comm"):
        assert (demo_run / f"{plot}.png").stat().st_size > 1000
    assert (demo_run / "plots" / "rpe_pairs.png").stat().st_size > 1000
    run = json.loads((demo_run / "run.json").read_text())
    assert run["finished"] is True
    assert all(code == 0 for code in run["exit_codes"].values()), run["exit_codes"]


def test_networked_lockstep_equals_offline(demo_run: Path, tmp_path: Path) -> None:
    """The offline driver runs the same agent code: identical estimates, same metrics."""
    out = tmp_path / "offline"
    res = _run(
        ["run", "scenarios/demo.yaml", "--out", str(out), "--set", "duration_s=6", "--offline"]
    )
    assert res.returncode == 0, res.stderr
    a, b = _metrics(demo_run), _metrics(out)
    assert a["rpe_rmse_m"] == b["rpe_rmse_m"]
    assert a["match"] == b["match"]
    for topic in ("pvo", "poses", "state"):
        ta, tb = (
            a["comm"]["per_agent"]["0"]["by_topic"][topic],
            b["comm"]["per_agent"]["0"]["by_topic"][topic],
        )
        assert ta["tx_msgs_per_s"] == tb["tx_msgs_per_s"]
        assert ta["rx_msgs_per_s"] == tb["rx_msgs_per_s"]
        # same payloads; only the run id in the key differs ("offline" vs 6 hex digits)
        assert abs(ta["tx_bytes_per_s"] - tb["tx_bytes_per_s"]) <= ta["tx_msgs_per_s"]


def test_no_process_left_behind(demo_run: Path) -> None:
    assert not _agent_pids()


def test_bad_scenario_exits_2_without_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("formation:\n  drones: -3\nsensor: {}\n")
    res = _run(["run", str(bad), "--out", str(tmp_path / "x")], timeout=60)
    assert res.returncode == 2
    assert "bad.yaml" in res.stderr and "formation.drones" in res.stderr
    assert "sensor" in res.stderr and "Traceback" not in res.stderr
    res = _run(["validate", str(tmp_path / "missing.yaml")], timeout=60)
    assert res.returncode == 2 and "no such scenario file" in res.stderr


def test_validate_every_shipped_scenario() -> None:
    for path in sorted((ROOT / "scenarios").glob("*.yaml")):
        res = _run(["validate", str(path)], timeout=60)
        assert res.returncode == 0, res.stderr


CRASH = """
name: crash-test
seed: 5
duration_s: 12
formation: {drones: 5, radius_m: 4.0}
trajectory: {start_m: [-12, 0], length_m: 24}
faults:
  crashes: [{drone: 3, at_s: 4, restart_after_s: 3}]
"""


def test_crashed_agent_restarts_and_converges_without_truth(tmp_path: Path) -> None:
    sc = tmp_path / "crash.yaml"
    sc.write_text(CRASH)
    out = tmp_path / "run"
    res = _run(["run", str(sc), "--out", str(out)])
    assert res.returncode == 0, res.stderr
    run = json.loads((out / "run.json").read_text())
    assert run["restarts"] == {"3": 1} and run["failures"] == []
    assert (out / "logs" / "agent-3.r1.log").exists()
    import numpy as np

    r = np.genfromtxt(out / "estimates.csv", delimiter=",", names=True)
    mine = r["observer"] == 3
    frames = np.unique(r["frame"][mine])
    assert frames.min() == 0 and frames.max() == 119
    assert not np.any((frames >= 40) & (frames < 70))  # dead from 4 s to 7 s
    err = np.sqrt(
        (r["est_x"] - r["true_x"]) ** 2
        + (r["est_y"] - r["true_y"]) ** 2
        + (r["est_z"] - r["true_z"]) ** 2
    )
    before = np.sqrt(np.mean(err[mine & (r["frame"] < 40)] ** 2))
    after = np.sqrt(np.mean(err[mine & (r["frame"] >= 75)] ** 2))
    assert after <= 1.5 * before + 0.05, (before, after)
    m = _metrics(out)
    assert m["reliability"]["per_agent"]["3"]["restarts"] == 1
