"""The world process: runs the simulator and feeds every agent its sensors over Zenoh.

It waits until every agent's liveliness token is up, then publishes frame after frame:
ground truth to ``sim/<run>/truth`` (recorder only) and each drone's sensors to
``sim/<run>/drone/<i>/sensors``. Lockstep: before the next frame it waits for the
telemetry of the current frame from every live agent (up to ``lockstep_timeout_s``).
Realtime: it ticks on the wall clock. At the end it publishes the ``end`` control message.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass

from swarm_runtime.errors import LaunchError, MessageError
from swarm_runtime.faults.membership import membership_schedule
from swarm_runtime.net.transport import Bus, SessionConfig, open_session
from swarm_runtime.process import ParentWatch
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import ControlMsg, TelemetryMsg, decode, encode, keys
from swarm_runtime.wire.keys import Topic
from swarm_runtime.world.feed import FeedFrame, world_feed

log = logging.getLogger(__name__)

START_SETTLE_S = 0.3  # [s] after the last token, let subscriptions propagate


@dataclass
class WorldStats:
    frames: int = 0
    barrier_timeouts: int = 0
    deadline_misses: int = 0


class _Liveness:
    def __init__(self, n: int) -> None:
        self.n = n
        self.alive: set[int] = set()
        self.lock = threading.Lock()
        self.changed = threading.Event()

    def on_change(self, key: str, alive: bool) -> None:
        j = keys.drone_of(key)
        if j is None or not 0 <= j < self.n:
            return
        with self.lock:
            (self.alive.add if alive else self.alive.discard)(j)
        self.changed.set()

    def snapshot(self) -> set[int]:
        with self.lock:
            return set(self.alive)


def wait_for_agents(live: _Liveness, n: int, timeout_s: float) -> None:
    """Wait until ``n`` agents hold liveliness tokens (late joiners are not waited for)."""
    deadline = time.monotonic() + timeout_s
    while len(live.snapshot()) < n:
        if time.monotonic() > deadline:
            missing = sorted(set(range(live.n)) - live.snapshot())
            raise LaunchError(
                f"agents {missing} did not come up within {timeout_s:.0f} s "
                "(network.start_timeout_s); check their logs"
            )
        live.changed.wait(0.1)
        live.changed.clear()


def _wait_membership(live: _Liveness, drone: int, present: bool, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while (drone in live.snapshot()) != present:
        if time.monotonic() > deadline:
            log.warning("agent %d did not %s in time", drone, "join" if present else "leave")
            return
        live.changed.wait(0.05)
        live.changed.clear()


def run_world(
    scenario: Scenario,
    session: SessionConfig,
    run_id: str,
    frames: Iterable[FeedFrame] | None = None,
) -> WorldStats:
    """Feed the scenario to the agents; return when the last frame is done.

    frames: the frames to publish (default: simulate them, :func:`world_feed`); a replay
    passes a recording's. Waits for the agents' liveliness and for scheduled membership
    changes; lockstep barrier on telemetry, or the wall clock in realtime mode.
    """
    sc, n = scenario, scenario.n_drones
    with open_session(session) as zs:
        bus = Bus(zs)
        try:
            live = _Liveness(n)
            bus.watch_liveliness(keys.alive_all(run_id), live.on_change)
            bus.subscribe(keys.telemetry_all(run_id), Topic.TELEMETRY)
            late = {j.drone for j in sc.faults.late_joins}
            wait_for_agents(live, n - len(late), sc.network.start_timeout_s)
            bus.declare_publisher(keys.truth(run_id))
            for drone in range(n):
                bus.declare_publisher(keys.sensors(run_id, drone))
            time.sleep(START_SETTLE_S)
            stats = _publish_frames(
                sc, bus, live, run_id, world_feed(sc) if frames is None else frames
            )
            if sc.mode == "realtime":
                time.sleep(1.5)  # quiet before the end: links idle, counters settle
            bus.put(keys.control(run_id), encode(ControlMsg("end", stats.frames)), Topic.CONTROL)
            time.sleep(0.2)
        finally:
            bus.close()
    return stats


def _publish_frames(
    sc: Scenario, bus: Bus, live: _Liveness, run_id: str, frames: Iterable[FeedFrame]
) -> WorldStats:
    """Publish every frame: after its membership changes, then the lockstep barrier or
    the realtime clock."""
    stats = WorldStats()
    done: dict[int, set[int]] = {}
    t0: float | None = None  # the realtime clock starts with the first frame out
    parent = ParentWatch()
    schedule = membership_schedule(sc)
    for ff in frames:
        k = ff.truth.frame
        for drone, present in schedule.get(k, []):
            _wait_membership(live, drone, present, sc.network.start_timeout_s)
        if parent.gone():
            log.warning("world: the launcher is gone; stopping")
            break
        if t0 is None:
            # the first frame is computed only now (the forest, the first ray casts: tens
            # of ms); a clock started before it squeezed frames 0-2
            t0 = time.monotonic() - k * sc.dt_s
        bus.put(keys.truth(run_id), encode(ff.truth), Topic.TRUTH, metered=False)
        for msg in ff.sensors:
            bus.put(keys.sensors(run_id, msg.drone), encode(msg), Topic.SENSORS)
        if sc.mode == "lockstep":
            if not _barrier(bus, live, done, k, sc.network.lockstep_timeout_s):
                stats.barrier_timeouts += 1
        else:
            _drain(bus, done)
            lag = time.monotonic() - (t0 + (k + 1) * sc.dt_s)
            if lag < 0:
                time.sleep(-lag)
            else:
                stats.deadline_misses += 1
        stats.frames += 1
    return stats


def _drain(bus: Bus, done: dict[int, set[int]], timeout_s: float = 0.0) -> None:
    """Note every agent's telemetry that arrives: frame -> drones done (the drone is the
    key's; a payload naming another is ignored)."""
    item = bus.get(timeout_s)
    while item is not None:
        try:
            msg = decode(item.payload, expect=TelemetryMsg)
        except MessageError:
            msg = None
        if isinstance(msg, TelemetryMsg) and keys.drone_of(item.key) == msg.drone:
            done.setdefault(msg.frame, set()).add(msg.drone)
        item = bus.get(0.0)


def _barrier(
    bus: Bus, live: _Liveness, done: dict[int, set[int]], frame: int, timeout_s: float
) -> bool:
    """Wait until every live agent reported ``frame``; False on timeout."""
    deadline = time.monotonic() + timeout_s
    while True:
        if live.snapshot() <= done.get(frame, set()):
            done.pop(frame, None)
            return True
        left = deadline - time.monotonic()
        if left <= 0:
            log.warning(
                "frame %d: no telemetry from %s", frame, live.snapshot() - done.get(frame, set())
            )
            return False
        _drain(bus, done, min(left, 0.05))
