"""A rehearsal frame: the agent's whole per-frame path once, on synthetic sensors, before
the flight.

A fresh process pays for its first frame far more than for the next ones: numpy's, scipy's
and the matcher's first calls build caches and look up LAPACK routines. Measured in one
process on the 16-drone forest of ``benchmarks/frame.py``: the first PGO solve took 20 ms
with the solver's modules already imported, the next drones' first solves 9-12 ms, and a
warm solve 5 ms. Paid on frame 0 by every agent at once, that made the first frames late
(docs/performance-log.md). The rehearsal pays it before the agent declares itself ready, on a
frame of the take-off plan that involves no ground truth, and then is thrown away.
"""

from __future__ import annotations

import numpy as np

from agents.core import AgentCore
from agents.lockstep import LockstepSwarm, through_wire
from estimator.matching import Matcher
from swarm_runtime.faults.links import NoLoss
from swarm_runtime.scenario import Scenario
from swarm_runtime.scenario.formation import takeoff_poses
from swarm_runtime.wire import SensorsMsg


def planned_sensors(scenario: Scenario, drone: int, frame: int = 0) -> SensorsMsg:
    """The sensors ``drone`` would read at take-off if the plan were exact: no motion, the
    planned ranges to every other drone and bearings to the nearest ones (as many as the
    camera has slots). Synthetic: built from the take-off plan the agent knows."""
    T_W = takeoff_poses(scenario)
    T = np.linalg.inv(T_W[drone])[None] @ T_W  # (N, 4, 4) T_i_j in drone's body frame
    others = np.array([j for j in range(scenario.n_drones) if j != drone], dtype=np.int64)
    t = T[others, :3, 3]
    d = np.linalg.norm(t, axis=1)
    seen = np.argsort(d)[: scenario.sensors.camera.slots]
    bearings = t[seen] / np.maximum(d[seen], 1e-9)[:, None]
    return SensorsMsg(
        frame=frame,
        time_s=frame * scenario.dt_s,
        drone=drone,
        pvo=np.zeros(6),
        range_ids=others,
        ranges_m=d,
        bearings=bearings,
    )


def rehearse(scenario: Scenario, drone: int, matcher: Matcher | None = None) -> float:
    """Run one synthetic frame through throwaway cores of ``drone`` and one neighbour (so
    the neighbours' shares are in the graph), with the PGO and every message through the
    wire format, as in flight (no injected loss); ``matcher``: the agent's own (loading
    the learned one again costs 4-10 ms), else one is built. Returns the estimate's wall
    time [s], 0.0 with one drone."""
    n = scenario.n_drones
    if n < 2:
        return 0.0
    drones = (drone, (drone + 1) % n)
    cores = [AgentCore(scenario, j, matcher=matcher, loss=NoLoss()) for j in drones]
    wire = through_wire(scenario.network.encoding)
    swarm = LockstepSwarm(cores, "rehearsal", lambda key, msg: (0, wire(key, msg)[1]))
    frame = swarm.frame([planned_sensors(scenario, j) for j in drones])
    wire("", cores[0].state())
    return frame[0].seconds["finish"]
