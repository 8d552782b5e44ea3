"""The whole swarm in one process, without Zenoh: same agent code, driven in lockstep.

The agents' frames run through :class:`agents.lockstep.LockstepSwarm`; every message
still goes through the wire codec (``network.encoding``), the agents' doors (the same
seeded loss decisions and meter accounting) and, with ``record``, into the recording, so
a lockstep networked run and an offline run of one scenario produce the same estimates.
Used for fast evaluation and to check the networked path against. The frames come from
an iterator: the simulator (:func:`world_feed`) or a recording (``swarm replay --offline``).
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from pathlib import Path

from agents.core import AgentCore
from agents.lockstep import LockstepSwarm, through_wire
from swarm_runtime.process import tune_allocator
from swarm_runtime.run.recorder import Recorder
from swarm_runtime.run.recording import RECORDING_NAME, McapRecorder
from swarm_runtime.run.result import OnProgress, RunResult, outcome
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import AgentMessage, Message, encode, keys
from swarm_runtime.world.feed import FeedFrame, world_feed

OFFLINE_RUN_ID = "offline"


class _Wire:
    """The offline run's :data:`agents.lockstep.Post`: every message through the codec,
    metered as sent by its agent, and recorded."""

    def __init__(self, scenario: Scenario, cores: list[AgentCore], tap: McapRecorder | None):
        self.codec = through_wire(scenario.network.encoding)
        self.cores = cores
        self.tap = tap

    def __call__(self, key: str, msg: Message) -> tuple[int, Message]:
        payload, got = self.codec(key, msg)
        topic = keys.topic_of(key)
        if topic is not None and topic.load and isinstance(msg, AgentMessage):
            self.cores[msg.drone].meter.tx(topic, key, len(payload))  # cores[i]: drone i
        self.record(key, payload, got)
        return len(payload), got

    def record(self, key: str, payload: bytes, msg: Message) -> None:
        if self.tap is not None:
            self.tap.write(key, payload, msg)


def run_offline(
    scenario: Scenario,
    run_dir: Path,
    pgo: bool,
    run_id: str = OFFLINE_RUN_ID,
    on_progress: OnProgress | None = None,
    feed: Iterable[FeedFrame] | None = None,
    record: bool = False,
) -> RunResult:
    """Estimate the scenario in-process; write the run directory.

    feed: the frames, in order (default: simulate them with :func:`world_feed`).
    record: also write every message to ``run_dir / recording.mcap``; an exception
        leaves it as a crash would, readable up to the last whole frame.
    """
    tune_allocator()  # as an agent process does (swarm_runtime.process)
    rec = Recorder(run_dir, scenario, pgo, network="offline")
    tap = McapRecorder(run_dir / RECORDING_NAME, scenario, run_id, "offline") if record else None
    cores = [AgentCore(scenario, i, pgo) for i in range(scenario.n_drones)]
    wire = _Wire(scenario, cores, tap)
    swarm = LockstepSwarm(cores, run_id, wire)
    t0 = time.perf_counter()
    frames = 0
    for ff in world_feed(scenario) if feed is None else feed:
        rec.on_truth(ff.truth)
        wire.record(keys.truth(run_id), encode(ff.truth), ff.truth)
        for out in swarm.frame(ff.sensors):
            rec.on_telemetry(out.telemetry)
            wire.record(
                keys.telemetry(run_id, out.telemetry.drone), encode(out.telemetry), out.telemetry
            )
        frames += 1
        if on_progress is not None:
            on_progress(rec, frames)
    if tap is not None:
        tap.close()
    wall = time.perf_counter() - t0
    done, reason = outcome(rec, frames, [], ended=True)
    result = RunResult(run_dir, done, rec.finished_frames(), wall, (), reason)
    extra = {"recording": RECORDING_NAME} if record else {}
    rec.close(wall, finished=done, extra=extra | result.run_json())
    return result
