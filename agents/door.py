"""The agent's door: every message that reaches an agent, checked, emulated and taken.

:class:`Door` (the base of :class:`agents.core.AgentCore`) takes each decoded message:
identity and topic from its key (a payload naming another drone is rejected), its frame
against the run and the agent's frame, the emulated network
(:mod:`swarm_runtime.faults.network`: the sender's rate cap, the link's delay), the
injected loss, the sender's quarantine, metering; then the neighbour table (a late
increment becomes an amendment for the next propagation), the neighbour's latest front
end, or its full state. Messages of frames the agent has not started wait in a bounded
early buffer. With a radio range (``network.radio_range_m``) a neighbour's message is
taken only from a drone the latest sensors say is heard (``SensorsMsg.heard_ids``); the
others count as ``out_of_range``.
"""

from __future__ import annotations

import logging
import time
from enum import StrEnum

import numpy as np

from agents.counters import AgentCounters
from agents.neighbours import Amendment, NeighbourTable
from agents.trust import Trust
from swarm_runtime.faults.links import LossModel, NoLoss
from swarm_runtime.faults.network import DelayLine, NetworkEmulator
from swarm_runtime.net.metering import Meter
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import (
    AgentMessage,
    ControlMsg,
    Message,
    PosesMsg,
    PvoMsg,
    SensorsMsg,
    StateMsg,
    keys,
)
from swarm_runtime.wire.keys import Topic

log = logging.getLogger(__name__)

FUTURE_FRAMES = 10  # a neighbour's message at most this many frames ahead is kept for later
EARLY_PER_NEIGHBOUR = 6  # the early buffer holds this many messages per neighbour at most


class Event(StrEnum):
    """What a received message asks of the driver."""

    SENSORS = "sensors"  # a new frame's sensors: start it (AgentCore.start)
    END = "end"  # the run is over


class Door:
    """Drone ``drone``'s door in ``scenario``. meter: where received messages are counted;
    loss: the injected link loss (default the scenario's)."""

    def __init__(
        self,
        scenario: Scenario,
        drone: int,
        meter: Meter | None = None,
        loss: LossModel | NoLoss | None = None,
    ) -> None:
        self.scenario = scenario
        self.drone = drone
        self.neighbours = NeighbourTable(scenario.n_drones, drone)
        self.meter = Meter() if meter is None else meter
        self.loss: LossModel | NoLoss = LossModel(scenario) if loss is None else loss
        self.counters = AgentCounters()
        self.sensors: SensorsMsg | None = None
        self.states: dict[int, StateMsg] = {}  # each neighbour's latest full state
        self.trust = Trust()
        self.network = NetworkEmulator(scenario, drone)
        self.realtime = scenario.mode == "realtime"
        self._arrived: dict[tuple[Topic, int], set[int]] = {}
        self._future: list[tuple[str, PvoMsg | PosesMsg, int]] = []
        self._held: DelayLine[tuple[str, AgentMessage, int]] = DelayLine()
        self._newest: dict[tuple[int, Topic], int] = {}  # (sender, topic) -> newest frame
        self._amendments: list[Amendment] = []
        self._heard: np.ndarray | None = None  # (N,) bool of the latest sensors; None: all

    @property
    def frame(self) -> int:
        return -1 if self.sensors is None else self.sensors.frame

    def receive(
        self, key: str, msg: Message, nbytes: int, arrived_s: float | None = None
    ) -> Event | None:
        """A decoded message that arrived on ``key`` (``nbytes`` of payload; ``arrived_s``:
        when [s, the realtime driver's monotonic clock]). The drone it is from (or for) is
        the key's: a payload that names another is rejected. Returns what the driver must
        do, if anything."""
        topic, src = keys.topic_of(key), keys.drone_of(key)
        if isinstance(msg, ControlMsg) and topic is Topic.CONTROL:
            self.meter.rx(Topic.CONTROL, key, nbytes)
            if msg.frame > self.frame:  # the world's end comes after every frame it sent
                return Event.END
            self.reject(key, f"an end after {msg.frame} frames, this agent is at {self.frame}")
            return None
        if topic is not _TOPIC.get(type(msg)) or src is None or src >= self.scenario.n_drones:
            self.reject(key, f"a {type(msg).__name__} on {key}")
        elif not isinstance(msg, SensorsMsg | PvoMsg | PosesMsg | StateMsg) or msg.drone != src:
            self.reject(key, f"a {type(msg).__name__} of another drone on {key}")
        elif msg.frame >= self.scenario.n_frames:
            self.reject(key, f"frame {msg.frame} of a {self.scenario.n_frames}-frame run", True)
        elif isinstance(msg, SensorsMsg):
            self.meter.rx(Topic.SENSORS, key, nbytes)
            if src == self.drone:
                if msg.frame <= self.frame:
                    return None
                self._heard = heard_mask(msg, self.scenario.n_drones)
                return Event.SENSORS
            self.reject(key, f"sensors of drone {msg.drone} on {key}")
        elif src != self.drone:
            self._from_neighbour(key, msg, nbytes, arrived_s)
        return None

    def reject(self, key: str, why: str, out_of_bounds: bool = False) -> None:
        """Count a payload that is malformed or not for this agent (it is dropped);
        ``out_of_bounds``: well-formed, but a value or its frame is physically out of
        bounds, a strike against the sender (:mod:`agents.trust`)."""
        if out_of_bounds:
            self.counters.out_of_bounds += 1
            src = keys.drone_of(key)
            if src is not None and src != self.drone and 0 <= src < self.scenario.n_drones:
                self._strike(src)
        else:
            self.counters.rejected += 1
        log.debug("rejected a payload on %s: %s", key, why)

    def hears(self, drone: int) -> bool:
        """Whether ``drone`` is within radio range by the latest sensors received (always,
        without a radio range or before the first sensors)."""
        return self._heard is None or bool(self._heard[drone])

    def _strike(self, drone: int) -> None:
        """A strike against neighbour ``drone``; quarantined, it is forgotten: held still."""
        if self.trust.strike(drone, max(self.frame, 0)):
            log.warning(
                "agent %d: neighbour %d quarantined at frame %d", self.drone, drone, self.frame
            )
            self.neighbours.forget(drone)
            self.states.pop(drone, None)

    def _from_neighbour(
        self, key: str, msg: AgentMessage, nbytes: int, arrived_s: float | None
    ) -> None:
        """A neighbour's message through the emulated network (:mod:`swarm_runtime.faults.
        network`): throttled by its sender's rate cap, held back by the link's delay, or
        delivered now."""
        topic = _AGENT_TOPIC[type(msg)]
        far = not isinstance(msg, StateMsg) and msg.frame > self.frame + FUTURE_FRAMES
        if far and self.frame >= 0:
            self.reject(key, f"frame {msg.frame}, this agent is at {self.frame}", True)
            return
        if self.network.active:
            # lockstep: simulated time, the message sent at its frame; nobody waits for it
            # (it comes at a later frame, or never); realtime: the receiver's clock
            if self.realtime:
                sent = time.monotonic() if arrived_s is None else arrived_s
            else:
                sent = msg.frame * self.scenario.dt_s
                self._mark(topic, msg)
            at = self.network.deliver_at(msg.drone, topic, msg.frame, nbytes, sent)
            if at is None:
                self.counters.throttled += 1
                self._mark(topic, msg)
                return
            if at > sent:
                self.counters.delayed += 1
                self._held.hold(at, (key, msg, nbytes))
                return
        self._deliver(key, msg, nbytes)

    def _mark(self, topic: Topic, msg: AgentMessage) -> None:
        """Count ``msg`` as arrived for its frame: nobody waits for it any longer."""
        if not isinstance(msg, StateMsg):
            self._arrived.setdefault((topic, msg.frame), set()).add(msg.drone)

    def release(self, now_s: float) -> int:
        """Deliver the held messages due by ``now_s`` [s, the clock of ``receive``;
        lockstep: simulated]; how many."""
        due = self._held.due(now_s)
        for key, msg, nbytes in due:
            self._deliver(key, msg, nbytes)
        return len(due)

    def next_release(self) -> float | None:
        """When the next held message is due [s], None if none is held."""
        return self._held.next_at()

    def _deliver(self, key: str, msg: AgentMessage, nbytes: int) -> None:
        """A neighbour's message as the network delivers it. A message of a frame not
        started yet waits for it; one of an earlier frame is late, but used: a late
        increment amends the propagation, a late front end is brought forward."""
        topic = _AGENT_TOPIC[type(msg)]
        if not isinstance(msg, StateMsg):
            if msg.frame > self.frame:
                self._keep_early(key, msg, nbytes)  # a frame this agent has not started
                return
            # arrived, even if it is out of radio range, the injected loss drops it or its
            # sender is quarantined: nobody waits for a message that is not taken
            self._mark(topic, msg)
        if not self.hears(msg.drone):  # the radio did not carry it: not late, not metered
            self.counters.out_of_range += 1
            return
        if not isinstance(msg, StateMsg) and msg.frame < self.frame:
            self.counters.late += 1
        newest = self._newest.get((msg.drone, topic), -1)
        if msg.frame < newest:
            self.counters.reordered += 1
        self._newest[(msg.drone, topic)] = max(newest, msg.frame)
        if self.trust.quarantined(msg.drone, max(self.frame, 0)):
            self.counters.quarantined += 1
            return
        if self.loss.dropped(msg.drone, self.drone, topic, msg.frame):
            self.counters.dropped += 1
            return
        self.meter.rx(topic, key, nbytes)
        if isinstance(msg, PvoMsg):
            amendment = self.neighbours.on_pvo(msg)
            if amendment is not None:
                self._amendments.append(amendment)
        elif isinstance(msg, PosesMsg):
            self.neighbours.on_poses(msg)
        else:
            self.states[msg.drone] = msg

    def _keep_early(self, key: str, msg: PvoMsg | PosesMsg, nbytes: int) -> None:
        """Keep a message of a frame not started yet, dropping the oldest if the buffer is
        full (it holds EARLY_PER_NEIGHBOUR messages per neighbour)."""
        self._future.append((key, msg, nbytes))
        limit = EARLY_PER_NEIGHBOUR * max(self.scenario.n_drones - 1, 1)
        while len(self._future) > limit:
            self._future.pop(0)
            self.counters.overflow += 1


def heard_mask(msg: SensorsMsg, n: int) -> np.ndarray | None:
    """(n,) bool: the drones ``msg``'s observer hears (its ``heard_ids``); None: every
    drone, no radio range (an empty ``heard_ids``, as older recordings have it)."""
    if msg.heard_ids.size == 0:
        return None
    heard = np.zeros(n, dtype=bool)
    ids = np.asarray(msg.heard_ids, dtype=np.int64)
    heard[ids[ids < n]] = True
    return heard


_AGENT_TOPIC = {PvoMsg: Topic.PVO, PosesMsg: Topic.POSES, StateMsg: Topic.STATE}
_TOPIC: dict[type, Topic] = {
    **_AGENT_TOPIC,
    SensorsMsg: Topic.SENSORS,
    ControlMsg: Topic.CONTROL,
}
