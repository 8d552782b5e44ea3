"""Injected faults: what each one does and where it is applied.

Every fault is a setting of the scenario's ``faults`` section
(:mod:`swarm_runtime.scenario.faults`), seeded from the scenario, so lockstep runs with
faults are reproducible. :data:`FAULTS` is the one table of them:

=================  ============================  ===========================================
fault              module                        applied
=================  ============================  ===========================================
packet_loss        faults/links.py               at the receiving agent's door
topic_loss                                       (``AgentCore.receive``: pvo, poses, state),
link_loss                                        a seeded draw per (src, dst, topic, frame)
burst (G.-E.)
partitions
delay              faults/network.py             at the receiving agent's door, after the
topic_delay                                      rate cap and before the loss: held until
link_delay                                       sent + delay (lockstep: the first frame at
rate_cap                                         or after; realtime: wall time)
camera_blackouts   faults/sensors.py             by the simulator, to each frame's sensors
fake_bursts                                      (``World.frames``)
uwb_faults
crashes            faults/membership.py          by the launcher's supervisor (kill, start)
late_joins                                       and the world (waits for the change)
restart_on_failure run/supervisor.py             by the launcher's supervisor
=================  ============================  ===========================================
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FaultKind:
    """One injected fault: its ``faults.<setting>``, the module that decides it and the
    place in the run where it takes effect."""

    setting: str
    module: str
    applied: str


_LINK = "swarm_runtime.faults.links"
_SENSORS = "swarm_runtime.faults.sensors"
_MEMBERSHIP = "swarm_runtime.faults.membership"
_NETWORK = "swarm_runtime.faults.network"
_DOOR = "agents.core.AgentCore.receive"
_WORLD = "swarm_runtime.world.simulator.World.frames"
_SUPERVISOR = "swarm_runtime.run.supervisor.Supervisor.tick"
_LAUNCH = f"{_SUPERVISOR}; swarm_runtime.world.node.run_world"

FAULTS = (
    FaultKind("packet_loss", _LINK, _DOOR),
    FaultKind("topic_loss", _LINK, _DOOR),
    FaultKind("link_loss", _LINK, _DOOR),
    FaultKind("burst", _LINK, _DOOR),
    FaultKind("partitions", _LINK, _DOOR),
    FaultKind("delay", _NETWORK, _DOOR),
    FaultKind("topic_delay", _NETWORK, _DOOR),
    FaultKind("link_delay", _NETWORK, _DOOR),
    FaultKind("rate_cap", _NETWORK, _DOOR),
    FaultKind("camera_blackouts", _SENSORS, _WORLD),
    FaultKind("fake_bursts", _SENSORS, _WORLD),
    FaultKind("uwb_faults", _SENSORS, _WORLD),
    FaultKind("crashes", _MEMBERSHIP, _LAUNCH),
    FaultKind("late_joins", _MEMBERSHIP, _LAUNCH),
    FaultKind("restart_on_failure", "swarm_runtime.run.supervisor", _SUPERVISOR),
)
