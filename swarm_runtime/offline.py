"""The whole swarm in one process, without Zenoh: same agent code, driven in lockstep.

Every message still goes through :func:`~swarm_runtime.messages.encode` /
:func:`~swarm_runtime.messages.decode` (float32 on the wire) and through the same seeded
loss decisions and meter accounting as the networked run, so a lockstep networked run and
an offline run of one scenario produce the same estimates. Used for fast evaluation and to
check the networked path against.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

from agents.agent import STATE_PERIOD_FRAMES
from agents.core import AgentCore
from swarm_runtime import keys
from swarm_runtime.faults import LossModel
from swarm_runtime.feed import sensor_messages, truth_message
from swarm_runtime.messages import PosesMsg, PvoMsg, SensorsMsg, TelemetryMsg, decode, encode
from swarm_runtime.metering import Meter
from swarm_runtime.recorder import Recorder
from swarm_runtime.scenario import Scenario
from swarm_runtime.world import World

OFFLINE_RUN_ID = "offline"


def _roundtrip(msg: PvoMsg | PosesMsg | SensorsMsg) -> tuple[bytes, object]:
    payload = encode(msg)
    return payload, decode(payload)


def run_offline(
    scenario: Scenario,
    run_dir: Path,
    pgo: bool,
    run_id: str = OFFLINE_RUN_ID,
    on_frame: Callable[[int, Recorder], None] | None = None,
) -> Recorder:
    """Simulate and estimate the scenario in-process; write the run directory."""
    n = scenario.n_drones
    rec = Recorder(run_dir, scenario, pgo, network="offline")
    cores = [AgentCore(scenario, i, pgo) for i in range(n)]
    meters = [Meter() for _ in range(n)]
    dropped = [0] * n
    loss = LossModel(scenario)
    t0 = time.perf_counter()
    for wf in World(scenario).frames():
        rec.on_truth(truth_message(wf))
        latency = [0.0] * n
        pvos: list[tuple[bytes, PvoMsg | PosesMsg]] = []
        for i, smsg in enumerate(sensor_messages(wf)):
            payload, decoded = _roundtrip(smsg)
            meters[i].rx(keys.TOPIC_SENSORS, keys.sensors(run_id, i), len(payload))
            assert isinstance(decoded, SensorsMsg)
            start = time.perf_counter()
            pvos.append(_publish(cores[i].on_sensors(decoded), meters[i], run_id, keys.TOPIC_PVO))
            latency[i] += time.perf_counter() - start
        _deliver_all(cores, pvos, loss, meters, run_id, keys.TOPIC_PVO, dropped)
        poses: list[tuple[bytes, PvoMsg | PosesMsg]] = []
        for i, core in enumerate(cores):
            start = time.perf_counter()
            poses.append(_publish(core.front_end(), meters[i], run_id, keys.TOPIC_POSES))
            latency[i] += time.perf_counter() - start
        _deliver_all(cores, poses, loss, meters, run_id, keys.TOPIC_POSES, dropped)
        for i, core in enumerate(cores):
            start = time.perf_counter()
            est = core.estimate().estimate
            latency[i] += time.perf_counter() - start
            tel = TelemetryMsg(
                frame=wf.frame,
                drone=i,
                t_est=est.t_i_j,
                var=est.var_t,
                assignment=est.assignment,
                latency_ms=latency[i] * 1e3,
                comm=meters[i].take(),
                rejected=0,
                missing=core.neighbours.stale_count(
                    wf.frame, scenario.estimator.stale_after_frames
                ),
                dropped=dropped[i],
            )
            rec.on_telemetry(tel)
        if wf.frame % STATE_PERIOD_FRAMES == 0:
            for i, core in enumerate(cores):
                payload = encode(core.state())
                meters[i].tx(
                    keys.TOPIC_STATE, keys.swarm(run_id, i, keys.TOPIC_STATE), len(payload)
                )
                for j in range(n):
                    if j != i and not loss.dropped(i, j, keys.TOPIC_STATE, wf.frame):
                        key = keys.swarm(run_id, i, keys.TOPIC_STATE)
                        meters[j].rx(keys.TOPIC_STATE, key, len(payload))
        if on_frame is not None:
            on_frame(wf.frame, rec)
    rec.close(time.perf_counter() - t0, finished=True)
    return rec


def _publish(
    msg: PvoMsg | PosesMsg, meter: Meter, run_id: str, topic: str
) -> tuple[bytes, PvoMsg | PosesMsg]:
    payload, dec = _roundtrip(msg)
    assert isinstance(dec, PvoMsg | PosesMsg)
    meter.tx(topic, keys.swarm(run_id, msg.drone, topic), len(payload))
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
