"""The agent's frame cycle without Zenoh: when a realtime agent skips its PGO."""

from __future__ import annotations

import numpy as np
import pytest

from agents.agent import Agent
from swarm_runtime import keys
from swarm_runtime.messages import PvoMsg, SensorsMsg, decode, encode
from swarm_runtime.metering import Meter
from swarm_runtime.scenario import load_scenario
from swarm_runtime.transport import Inbound


class _Bus:
    """What an Agent uses of a Bus, without Zenoh: puts are recorded."""

    def __init__(self) -> None:
        self.meter = Meter()
        self.puts: list[tuple[str, bytes, str]] = []

    def put(self, key: str, payload: bytes, topic: str, metered: bool = True) -> None:
        self.puts.append((key, payload, topic))


def _sensors(frame: int, drone: int = 0) -> Inbound:
    msg = SensorsMsg(
        frame=frame,
        time_s=0.1 * frame,
        drone=drone,
        pvo=np.zeros(6),
        range_ids=np.zeros(0, dtype=np.int64),
        ranges_m=np.zeros(0),
        bearings=np.zeros((0, 3)),
    )
    return Inbound(keys.sensors("r", drone), keys.TOPIC_SENSORS, encode(msg))


def _pvo(frame: int, drone: int) -> Inbound:
    msg = PvoMsg(frame=frame, drone=drone, pvo=np.full(6, 0.01))
    return Inbound(keys.swarm("r", drone, keys.TOPIC_PVO), keys.TOPIC_PVO, encode(msg))


class _BusWithQueue(_Bus):
    def __init__(self, pending: int) -> None:
        super().__init__()
        self.sensors_pending = pending

    def pending(self, topic: str) -> int:
        return self.sensors_pending if topic == keys.TOPIC_SENSORS else 0


@pytest.mark.parametrize(
    ("mode", "skip_on", "pending", "behind", "skipped"),
    [
        ("realtime", True, 0, False, False),  # on time: the PGO runs
        ("realtime", True, 1, False, True),  # the next frame's sensors wait in the queue
        ("realtime", True, 0, True, True),  # the next frame came and cut this one short
        ("realtime", False, 1, True, False),  # switched off
        ("lockstep", True, 1, True, False),  # lockstep never skips
    ],
)
def test_the_pgo_is_skipped_only_behind_in_realtime(
    mode: str, skip_on: bool, pending: int, behind: bool, skipped: bool
) -> None:
    sets = [f"mode={mode}", f"network.realtime_skip_pgo={str(skip_on).lower()}"]
    sc = load_scenario("scenarios/forest-8.yaml", sets)
    agent = Agent(sc, 0, _BusWithQueue(pending), "r")  # type: ignore[arg-type]
    agent._dispatch(_sensors(1))
    agent._finish_phase(force=True)  # pvo -> poses: the front end runs
    agent._finish_phase(force=True, behind=behind)  # poses -> idle: PGO or not
    assert agent._phase == "idle" and agent.stats.frames == 1
    assert agent.stats.pgo_skipped == int(skipped)
    tel = [decode(p) for _, p, topic in agent.bus.puts if topic == "telemetry"]  # type: ignore[attr-defined]
    assert len(tel) == 1 and tel[0].pgo_skipped == int(skipped)  # type: ignore[union-attr]
