"""The whole swarm in one process, without Zenoh: same agent code, driven in lockstep.

Every message still goes through :func:`~swarm_runtime.wire.messages.encode` /
:func:`~swarm_runtime.wire.messages.decode` (``network.encoding``) and through the same seeded
loss decisions and meter accounting as the networked run, so a lockstep networked run and
an offline run of one scenario produce the same estimates. Used for fast evaluation and to
check the networked path against. The frames come from an iterator: the simulator
(:func:`world_feed`) or a recording (``swarm replay --offline``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from pathlib import Path

from agents.agent import state_due
from agents.core import AgentCore
from swarm_runtime.faults.links import LossModel
from swarm_runtime.net.metering import Meter
from swarm_runtime.process import tune_allocator
from swarm_runtime.run.recorder import Recorder
from swarm_runtime.run.recording import RECORDING_NAME, McapRecorder
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import keys
from swarm_runtime.wire.messages import (
    PosesMsg,
    PvoMsg,
    SensorsMsg,
    TelemetryMsg,
    WireEncoding,
    decode,
    encode,
)
from swarm_runtime.world.feed import FeedFrame, world_feed

OFFLINE_RUN_ID = "offline"


def _roundtrip(msg: PvoMsg | PosesMsg | SensorsMsg, encoding: WireEncoding) -> tuple[bytes, object]:
    payload = encode(msg, encoding)
    return payload, decode(payload)


def run_offline(
    scenario: Scenario,
    run_dir: Path,
    pgo: bool,
    run_id: str = OFFLINE_RUN_ID,
    on_frame: Callable[[int, Recorder], None] | None = None,
    feed: Iterable[FeedFrame] | None = None,
    record: bool = False,
) -> Recorder:
    """Estimate the scenario in-process; write the run directory.

    feed: the frames, in order (default: simulate them with :func:`world_feed`).
    record: also write every message to ``run_dir / recording.mcap``; an exception
        leaves it as a crash would, readable up to the last whole frame.
    """
    tune_allocator()  # as an agent process does (swarm_runtime.process)
    n, encoding = scenario.n_drones, scenario.network.encoding
    rec = Recorder(run_dir, scenario, pgo, network="offline")
    tap = McapRecorder(run_dir / RECORDING_NAME, scenario, run_id, "offline") if record else None
    cores = [AgentCore(scenario, i, pgo) for i in range(n)]
    meters = [Meter() for _ in range(n)]
    dropped = [0] * n
    loss = LossModel(scenario)
    t0 = time.perf_counter()
    for ff in world_feed(scenario) if feed is None else feed:
        frame = ff.truth.frame
        rec.on_truth(ff.truth)
        if tap is not None:
            tap.write(keys.truth(run_id), encode(ff.truth), ff.truth)
        latency = [0.0] * n
        pvos: list[tuple[bytes, PvoMsg | PosesMsg]] = []
        for i, smsg in enumerate(ff.sensors):
            payload, decoded = _roundtrip(smsg, encoding)
            meters[i].rx(keys.TOPIC_SENSORS, keys.sensors(run_id, i), len(payload))
            assert isinstance(decoded, SensorsMsg)
            if tap is not None:
                tap.write(keys.sensors(run_id, i), payload, decoded)
            start = time.perf_counter()
            pvo = cores[i].on_sensors(decoded)
            pvos.append(_publish(pvo, meters[i], run_id, keys.TOPIC_PVO, tap, encoding))
            latency[i] += time.perf_counter() - start
        _deliver_all(cores, pvos, loss, meters, run_id, keys.TOPIC_PVO, dropped)
        poses: list[tuple[bytes, PvoMsg | PosesMsg]] = []
        for i, core in enumerate(cores):
            start = time.perf_counter()
            front = core.front_end()
            poses.append(_publish(front, meters[i], run_id, keys.TOPIC_POSES, tap, encoding))
            latency[i] += time.perf_counter() - start
        _deliver_all(cores, poses, loss, meters, run_id, keys.TOPIC_POSES, dropped)
        for i, core in enumerate(cores):
            start = time.perf_counter()
            est = core.estimate().estimate
            latency[i] += time.perf_counter() - start
            tel = TelemetryMsg(
                frame=frame,
                drone=i,
                t_est=est.t_i_j,
                var=est.var_t,
                assignment=est.assignment,
                latency_ms=latency[i] * 1e3,
                comm=meters[i].take(),
                rejected=0,
                missing=core.neighbours.stale_count(frame, scenario.estimator.stale_after_frames),
                dropped=dropped[i],
            )
            rec.on_telemetry(tel)
            if tap is not None:
                tap.write(keys.telemetry(run_id, i), encode(tel), tel)
        for i, core in enumerate(cores):
            if state_due(frame, i):
                state = core.state()
                payload = encode(state, encoding)
                key = keys.swarm(run_id, i, keys.TOPIC_STATE)
                meters[i].tx(keys.TOPIC_STATE, key, len(payload))
                if tap is not None:
                    tap.write(key, payload, state)
                for j in range(n):
                    if j != i and not loss.dropped(i, j, keys.TOPIC_STATE, frame):
                        meters[j].rx(keys.TOPIC_STATE, key, len(payload))
        if on_frame is not None:
            on_frame(frame, rec)
    if tap is not None:
        tap.close()
    extra = {"recording": RECORDING_NAME} if record else None
    rec.close(time.perf_counter() - t0, finished=True, extra=extra)
    return rec


def _publish(
    msg: PvoMsg | PosesMsg,
    meter: Meter,
    run_id: str,
    topic: str,
    tap: McapRecorder | None,
    encoding: WireEncoding,
) -> tuple[bytes, PvoMsg | PosesMsg]:
    payload, dec = _roundtrip(msg, encoding)
    assert isinstance(dec, PvoMsg | PosesMsg)
    key = keys.swarm(run_id, msg.drone, topic)
    meter.tx(topic, key, len(payload))
    if tap is not None:
        tap.write(key, payload, dec)
    return payload, dec


def _deliver_all(
    cores: list[AgentCore],
    batch: list[tuple[bytes, PvoMsg | PosesMsg]],
    loss: LossModel,
    meters: list[Meter],
    run_id: str,
    topic: str,
    dropped: list[int],
) -> None:
    """Hand every agent its neighbours' messages of one topic, minus injected losses."""
    for i, core in enumerate(cores):
        for payload, msg in batch:
            if msg.drone == i:
                continue
            if loss.dropped(msg.drone, i, topic, msg.frame):
                dropped[i] += 1
                continue
            meters[i].rx(topic, keys.swarm(run_id, msg.drone, topic), len(payload))
            if isinstance(msg, PvoMsg):
                core.neighbours.on_pvo(msg)
            else:
                core.neighbours.on_poses(msg)
