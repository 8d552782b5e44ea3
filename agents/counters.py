"""What an agent counts: its cumulative counters and the ages at use of its neighbours'
messages, as telemetry carries them (declared in :class:`~swarm_runtime.wire.TelemetryMsg`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm_runtime.wire import TelemetryMsg
from swarm_runtime.wire.fields import counters
from swarm_runtime.wire.messages import MAX_AGE_MS

TELEMETRY_COUNTERS = tuple(counters(TelemetryMsg))  # the counters telemetry carries


@dataclass
class AgentCounters:
    """One agent's counts; those telemetry carries have its fields' names (declared with a
    frames.csv column in :class:`~swarm_runtime.wire.TelemetryMsg`).

    Cumulative: all but ``missing`` (neighbours with stale odometry now) and
    ``quarantine`` (neighbours quarantined now).
    """

    frames: int = 0
    rejected: int = 0  # malformed or misaddressed payloads
    missing: int = 0
    dropped: int = 0  # by injected link loss, at this agent's door
    late: int = 0  # neighbour messages of frames this agent had finished
    deadline_misses: int = 0  # realtime frames cut short or over a period late
    pgo_skipped: int = 0  # PGO frames finished with the Kalman update instead
    out_of_bounds: int = 0  # values outside physical bounds, frames outside the run
    overflow: int = 0  # early messages dropped from a full buffer
    quarantined: int = 0  # messages ignored from quarantined neighbours
    failures: int = 0  # frames whose matcher or PGO failed (ended with the prior)
    quarantine: int = 0  # neighbours quarantined now
    absent: int = 0  # neighbours whose message of a phase was still missing when it ended
    initializing: int = 0  # neighbours not localized yet (agents.coldstart)
    regrouped: int = 0  # frames the neighbourhood changed on (agents.neighbourhood)
    delayed: int = 0  # messages the emulated network held back (faults.delay)
    reordered: int = 0  # messages delivered after a later one of the same sender and topic
    throttled: int = 0  # messages the sender's emulated rate cap dropped (faults.rate_cap)
    coasted: int = 0  # realtime frames finished without their detections: the agent behind
    out_of_range: int = 0  # neighbour messages from drones out of radio range, at the door


class Ages:
    """The ages at use [ms] of the neighbours' messages one frame used, per neighbour
    (-1: none): the newest odometry increment (fresh or amending) and the front end.

    An age is the frames since the message's frame times the period, plus, in realtime,
    the time since the frame's sensors came (``in_frame_s``, the driver's)."""

    def __init__(self, n: int, dt_s: float) -> None:
        self.dt_s = dt_s
        self.pvo = np.full(n, -1, dtype=np.int64)
        self.share = np.full(n, -1, dtype=np.int64)
        self.in_frame_s = 0.0

    def clear(self) -> None:
        self.pvo[:] = -1
        self.share[:] = -1

    def of(self, now: int, frame: int) -> int:
        """The age at frame ``now`` of a message of ``frame`` [ms]."""
        age = ((now - frame) * self.dt_s + self.in_frame_s) * 1e3
        return min(int(round(age)), MAX_AGE_MS)

    def used_pvo(self, drones: np.ndarray | int, age_ms: int) -> None:
        """Increments of ``drones`` (ids or a (N,) mask) used at ``age_ms``: keep the
        oldest one used this frame for each."""
        self.pvo[drones] = np.maximum(self.pvo[drones], age_ms)
