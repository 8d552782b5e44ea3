"""The in-process driver's CPU accounting (agents.lockstep), through an offline run."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.core import AgentCore
from agents.lockstep import LockstepSwarm
from swarm_runtime.report import write_report
from swarm_runtime.report.tables import load_run
from swarm_runtime.run.offline import run_offline
from swarm_runtime.scenario import scenario_from_dict
from swarm_runtime.world.feed import world_feed


def _scenario() -> object:
    data = {"name": "t", "duration_s": 2.0, "formation": {"drones": 4}}
    return scenario_from_dict(data | {"world": {"forest": {"count": 20}}})


def test_an_offline_run_reports_each_cores_own_cpu_per_agent_frame(tmp_path: Path) -> None:
    """Every agent-frame is measured (cpu_ms > 0). The run is one thread and each core's
    time is its own steps, posts and receipts, so all agent-frames together take no more
    CPU than the run's wall time (a core charged with the swarm's work would take about
    4 times more); the median is below the wall time per agent-frame."""
    sc = _scenario()
    res = run_offline(sc, tmp_path / "r", pgo=True)  # type: ignore[arg-type]
    m = write_report(res.run_dir).metrics
    frames = load_run(res.run_dir).frames
    assert frames is not None and m.wall_s is not None and m.cpu_ms_per_agent_frame is not None
    cpu = frames["cpu_ms"]
    assert cpu.size == 4 * 20 and np.all(cpu > 0)
    wall_ms = m.wall_s * 1e3
    assert cpu.sum() <= wall_ms
    per_agent_frame = wall_ms / cpu.size
    assert 0 < m.cpu_ms_per_agent_frame.p50 < per_agent_frame
    assert m.cpu_ms_per_agent_frame.p50 <= m.cpu_ms_per_agent_frame.p99


class _ThreadClock:
    """A thread CPU clock that advances 1 ms per reading: every interval the driver
    measures is 1 ms, however long the work took."""

    def __init__(self) -> None:
        self.readings = 0

    def __call__(self) -> float:
        self.readings += 1
        return self.readings * 1e-3


def test_no_cpu_is_lost_and_the_states_sent_after_a_frame_count_towards_the_next(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Every interval measured is charged once: the telemetries' cpu_ms and what waits
    for the next telemetries add up to all of them. A frame's telemetry is made before
    the full states due after it are posted: the sender's post of its state waits for
    its next frame (as over the network), so after a frame with a state the sender has
    more waiting than the others, and after one without, all have the same."""
    clock = _ThreadClock()
    monkeypatch.setattr("agents.lockstep.time.thread_time", clock)
    sc = _scenario()
    cores = [AgentCore(sc, i) for i in range(4)]  # type: ignore[arg-type]
    swarm = LockstepSwarm(cores, "t")
    feed = iter(world_feed(sc))  # type: ignore[arg-type]
    reported = 0.0
    for frame in range(6):
        outs = swarm.frame(next(feed).sensors)
        assert all(out.telemetry.cpu_ms >= 1.0 for out in outs)
        reported += sum(out.telemetry.cpu_ms for out in outs)
        sent = [out.state is not None for out in outs]
        assert sent == [d == frame for d in range(4)]  # drone f's state after frame f
        waiting = [round(c * 1e3, 6) for c in swarm._cpu]  # [ms] since each telemetry
        others = {w for d, w in enumerate(waiting) if not sent[d]}
        assert len(others) == 1
        if any(sent):  # the receipts of the state wait for the receivers' next frame
            assert min(others) > 0 and waiting[sent.index(True)] > min(others)
    assert reported + sum(swarm._cpu) * 1e3 == pytest.approx(clock.readings / 2)
