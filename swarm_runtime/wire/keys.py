"""Every Zenoh key expression of a run and every topic, built in one place.

Keys are short on purpose: the router forwards the key string with every sample it
delivers (a declared publisher sends only a key id), so ``s/<run>/<i>/p`` would be cheaper
on receive still, but readable keys are worth their few bytes here; their cost is metered
(see :mod:`swarm_runtime.net.metering`).

Namespaces: ``sim/`` is the simulator feed (world -> agents, truth -> recorder), ``swarm/``
is the inter-agent traffic (the method's communication load), ``tele/`` is telemetry for
the recorder and the lockstep barrier (not communication load).
"""

from __future__ import annotations

import functools
from enum import StrEnum


class Topic(StrEnum):
    """What a message is about; the label under which it is metered and reported.

    A topic compares equal to its string value (``Topic.PVO == "pvo"``), which is what
    comm.csv and metrics.json carry.
    """

    PVO = "pvo"  # agent -> agents: the frame's odometry increment
    POSES = "poses"  # agent -> agents: the frame's front-end relative positions
    STATE = "state"  # agent -> agents: the full estimate, for (re)joining neighbours
    SENSORS = "sensors"  # world -> agent: one frame of sensors (the simulator feed)
    TRUTH = "truth"  # world -> recorder: ground truth (never to agents)
    TELEMETRY = "telemetry"  # agent -> recorder, world: what the agent did in a frame
    CONTROL = "control"  # world -> everyone: run control (``end``)

    @property
    def load(self) -> bool:
        """Inter-agent traffic: the method's communication load (``swarm/`` keys)."""
        return self in LOAD_TOPICS

    @property
    def loss_id(self) -> int:
        """The topic's number in the seeded loss draws (:mod:`swarm_runtime.faults.links`);
        part of every lossy scenario's reproducible outcome, so never renumbered."""
        return _LOSS_IDS.get(self, 0)


EXCHANGE_TOPICS = (Topic.PVO, Topic.POSES)  # the per-frame exchange between agents
LOAD_TOPICS = (Topic.PVO, Topic.POSES, Topic.STATE)  # everything counted as comm load
_LOSS_IDS = {Topic.PVO: 1, Topic.POSES: 2}


def sensors(run: str, drone: int) -> str:
    """Simulator -> agent ``drone``: one frame of its sensors."""
    return f"sim/{run}/drone/{drone}/sensors"


def sensors_all(run: str) -> str:
    """Subscription to every drone's sensors."""
    return f"sim/{run}/drone/*/sensors"


def truth(run: str) -> str:
    """Simulator -> recorder: ground truth of one frame."""
    return f"sim/{run}/truth"


def control(run: str) -> str:
    """World/launcher -> everyone: run control (``end``)."""
    return f"sim/{run}/control"


def swarm(run: str, drone: int, topic: Topic) -> str:
    """Agent ``drone`` -> other agents: one of the :data:`LOAD_TOPICS`."""
    return f"swarm/{run}/drone/{drone}/{topic}"


def swarm_all(run: str, topic: Topic) -> str:
    """Subscription to one swarm topic of every agent."""
    return f"swarm/{run}/drone/*/{topic}"


def alive(run: str, drone: int) -> str:
    """Liveliness token of agent ``drone``."""
    return f"swarm/{run}/alive/{drone}"


def alive_all(run: str) -> str:
    return f"swarm/{run}/alive/*"


def telemetry(run: str, drone: int) -> str:
    """Agent -> recorder / lockstep barrier: what the agent did this frame."""
    return f"tele/{run}/drone/{drone}/frame"


def telemetry_all(run: str) -> str:
    return f"tele/{run}/drone/*/frame"


@functools.lru_cache(maxsize=4096)  # a run has a few keys per drone; each sample asks
def topic_of(key: str) -> Topic | None:
    """The topic a key of this layout carries, or None for any other key."""
    parts = key.split("/")
    if len(parts) == 3 and parts[0] == "sim":
        return {"truth": Topic.TRUTH, "control": Topic.CONTROL}.get(parts[2])
    if len(parts) != 5 or parts[2] != "drone":
        return None
    if parts[0] == "sim" and parts[4] == "sensors":
        return Topic.SENSORS
    if parts[0] == "tele" and parts[4] == "frame":
        return Topic.TELEMETRY
    if parts[0] == "swarm" and parts[4] in LOAD_TOPICS:
        return Topic(parts[4])
    return None


@functools.lru_cache(maxsize=4096)
def drone_of(key: str) -> int | None:
    """The drone id in a ``.../drone/<i>/...`` or ``.../alive/<i>`` key, or None."""
    parts = key.split("/")
    for marker in ("drone", "alive"):
        if marker in parts:
            idx = parts.index(marker) + 1
            if idx < len(parts) and parts[idx].isdigit():
                return int(parts[idx])
    return None
