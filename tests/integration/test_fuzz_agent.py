"""Hostile input over real Zenoh: >= 10,000 random and mutated payloads on every key an
agent subscribes to. The agent stays alive, keeps its frame rate, and counts every one."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm_runtime.errors import MessageError
from swarm_runtime.net.transport import SessionConfig, free_tcp_port, open_session
from swarm_runtime.run.supervisor import Child, stop_children
from swarm_runtime.wire import PosesMsg, PvoMsg, SensorsMsg, TelemetryMsg, decode, encode, keys
from swarm_runtime.wire.codec import peek_frame
from swarm_runtime.wire.keys import Topic

pytestmark = [pytest.mark.multiprocess, pytest.mark.slow]
RUN = "fuzz"
N_PAYLOADS = 10_000
SCENARIO = """
name: fuzz
seed: 3
duration_s: 120
mode: realtime
formation: {drones: 2, radius_m: 3.0}
trajectory: {start_m: [-20, 0], length_m: 40}
"""
# Mutations keep a frame ahead of the agent: a payload of a frame it has passed is not
# read but counted late (agents/agent.py, Agent._useful), so only these are each read
# and counted rejected or out of bounds (a valid one: beyond the run, out of bounds).
FAR = 60_000
VALID = [
    encode(PvoMsg(frame=FAR, drone=1, pvo=np.zeros(6, np.float32))),
    encode(PosesMsg(frame=FAR, drone=1, ids=np.array([0]), t=np.ones((1, 3)), var=np.ones(1))),
    encode(
        SensorsMsg(
            frame=FAR,
            time_s=0.3,
            drone=0,
            pvo=np.zeros(6),
            range_ids=np.array([1]),
            ranges_m=np.ones(1),
            bearings=np.zeros((1, 3)),
        )
    ),
]
TARGET_KEYS = [
    keys.sensors(RUN, 0),
    keys.swarm(RUN, 1, Topic.PVO),
    keys.swarm(RUN, 1, Topic.POSES),
    keys.swarm(RUN, 1, Topic.STATE),
    keys.control(RUN),
]


@dataclass
class Swarm:
    session: zenoh.Session
    agent: subprocess.Popen[bytes]
    telemetry: list[TelemetryMsg] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    sent: int = 0

    def last(self) -> TelemetryMsg:
        with self.lock:
            return [t for t in self.telemetry if t.drone == 0][-1]


@pytest.fixture(scope="module")
def swarm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Swarm]:
    d = tmp_path_factory.mktemp("fuzz")
    sc = d / "scenario.yaml"
    sc.write_text(SCENARIO)
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    common = ["--connect", ep, "--run-id", RUN]
    with open_session(SessionConfig(mode="router", listen=(ep,))) as zs:
        children: list[Child] = []
        try:
            for i in range(2):
                argv = [sys.executable, "-m", "agents", "--id", str(i), "--scenario", str(sc)]
                log = (d / f"agent-{i}.log").open("wb")
                children.append(
                    Child(
                        f"agent-{i}",
                        subprocess.Popen(argv + common, stdout=log, stderr=subprocess.STDOUT),
                        log,
                    )
                )
            argv = [sys.executable, "-m", "swarm_runtime.cli", "world", str(sc), *common]
            log = (d / "world.log").open("wb")
            children.append(
                Child("world", subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT), log)
            )
            s = Swarm(zs, children[0].proc)

            def on_tel(sample: zenoh.Sample) -> None:
                msg = decode(sample.payload.to_bytes(), expect=TelemetryMsg)
                assert isinstance(msg, TelemetryMsg)
                with s.lock:
                    s.telemetry.append(msg)

            sub = zs.declare_subscriber(keys.telemetry_all(RUN), on_tel)
            deadline = time.monotonic() + 60
            while not any(t.drone == 0 for t in s.telemetry):
                assert time.monotonic() < deadline, "the agents never started"
                time.sleep(0.1)
            yield s
            sub.undeclare()
        finally:
            stop_children(children, grace_s=0.5)


def _mutate(data: st.DataObject) -> bytes:
    base = bytearray(data.draw(st.sampled_from(VALID)))
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["flip", "cut", "insert"]))
        pos = data.draw(st.integers(0, max(0, len(base) - 1)))
        if op == "flip" and base:
            base[pos] ^= data.draw(st.integers(1, 255))
        elif op == "cut":
            del base[pos:]
        else:
            base[pos:pos] = data.draw(st.binary(min_size=1, max_size=8))
    return bytes(base)


def _rejected_locally(payload: bytes) -> bool:
    try:
        decode(payload)
    except MessageError:
        return True
    return False


@settings(
    max_examples=N_PAYLOADS,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=list(HealthCheck),
)
@given(data=st.data())
def test_fuzz_every_subscribed_key(swarm: Swarm, data: st.DataObject) -> None:
    payload = data.draw(st.binary(max_size=400)) if data.draw(st.booleans()) else _mutate(data)
    frame = peek_frame(payload)
    if not _rejected_locally(payload) or (frame is not None and frame < FAR // 2):
        # 0xc1 is never valid msgpack: a sure rejection. A mutation that left a frame the
        # agent has passed would be counted late unread (tests/agents/test_agent_dispatch.py)
        payload = b"\xc1" + payload
    key = data.draw(st.sampled_from(TARGET_KEYS))
    swarm.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)
    swarm.sent += 1
    if swarm.sent % 200 == 0:
        time.sleep(0.01)  # let the agent breathe; the fuzzer is faster than a radio


def test_agent_survived_kept_its_rate_and_counted_everything(swarm: Swarm) -> None:
    assert swarm.sent >= N_PAYLOADS
    start = swarm.last()
    time.sleep(3.0)
    end = swarm.last()
    assert swarm.agent.poll() is None, "the agent died"
    # malformed, or well-formed with a value out of bounds: every one counted, once
    assert end.rejected + end.out_of_bounds == swarm.sent
    assert end.frame - start.frame >= 25  # 10 Hz realtime: ~30 frames in 3 s
