"""Every Zenoh key expression of a run, built in one place.

Keys are short on purpose: the router forwards the key string with every sample it
delivers (a declared publisher sends only a key id), so ``s/<run>/<i>/p`` would be cheaper
on receive still, but readable keys are worth their few bytes here; their cost is metered
(see :mod:`swarm_runtime.net.metering`).

Namespaces: ``sim/`` is the simulator feed (world -> agents, truth -> recorder), ``swarm/``
is the inter-agent traffic (the method's communication load), ``tele/`` is telemetry for
the recorder and the lockstep barrier (not communication load).
"""

from __future__ import annotations

TOPIC_PVO = "pvo"
TOPIC_POSES = "poses"
TOPIC_STATE = "state"
TOPIC_SENSORS = "sensors"
SWARM_TOPICS = (TOPIC_PVO, TOPIC_POSES)  # the per-frame exchange
LOAD_TOPICS = (TOPIC_PVO, TOPIC_POSES, TOPIC_STATE)  # everything counted as comm load


def sensors(run: str, drone: int) -> str:
    """Simulator -> agent ``drone``: one frame of its sensors."""
    return f"sim/{run}/drone/{drone}/sensors"


def truth(run: str) -> str:
    """Simulator -> recorder: ground truth of one frame."""
    return f"sim/{run}/truth"


def control(run: str) -> str:
    """World/launcher -> everyone: run control (``end``)."""
    return f"sim/{run}/control"


def swarm(run: str, drone: int, topic: str) -> str:
    """Agent ``drone`` -> other agents: ``pvo`` or ``poses``."""
    return f"swarm/{run}/drone/{drone}/{topic}"


def swarm_all(run: str, topic: str) -> str:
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


def drone_of(key: str) -> int | None:
    """The drone id in a ``.../drone/<i>/...`` or ``.../alive/<i>`` key, or None."""
    parts = key.split("/")
    for marker in ("drone", "alive"):
        if marker in parts:
            idx = parts.index(marker) + 1
            if idx < len(parts) and parts[idx].isdigit():
                return int(parts[idx])
    return None
