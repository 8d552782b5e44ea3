"""Membership faults: agents that crash (and restart) or join late, frame by frame.

The launcher kills and starts the agent processes (run/launch.py, its supervisor) one
frame before the change; the world waits for each change before it publishes the frame
(world/node.py), so lockstep runs with crashes and late joins are reproducible.
"""

from __future__ import annotations

import math

from swarm_runtime.scenario import Scenario


def membership_schedule(sc: Scenario) -> dict[int, list[tuple[int, bool]]]:
    """Frames at which an agent must be gone (crash) or present (restart, late join):
    frame -> [(drone, present)]."""
    out: dict[int, list[tuple[int, bool]]] = {}
    rate = sc.rate_hz
    for c in sc.faults.crashes:
        out.setdefault(int(math.ceil(c.at_s * rate)), []).append((c.drone, False))
        if c.restart_after_s is not None:
            at = int(math.ceil((c.at_s + c.restart_after_s) * rate))
            out.setdefault(at, []).append((c.drone, True))
    for lj in sc.faults.late_joins:
        out.setdefault(int(math.ceil(lj.at_s * rate)), []).append((lj.drone, True))
    return out


def expected_agents(sc: Scenario) -> list[frozenset[int]]:
    """(F,) the drones whose agents should report each frame: every drone, but for the
    crashed ones until they restart and the late joiners until they join."""
    present = set(range(sc.n_drones)) - {lj.drone for lj in sc.faults.late_joins}
    schedule = membership_schedule(sc)
    out = []
    for frame in range(sc.n_frames):
        for drone, here in schedule.get(frame, []):
            (present.add if here else present.discard)(drone)
        out.append(frozenset(present))
    return out
