"""When a realtime agent runs its PGO: its stride and its prediction of the PGO's wall time.

On 2 cores, 16 agents cannot all run a PGO every frame at 10 Hz (docs/performance.md). An
agent that skips the PGO finishes the frame with the Kalman update of its own matches and
ranges. Which frames it skips decides how evenly the machine is loaded:

- Each agent runs its PGO every ``stride``-th frame, staggered by drone id, so the
  swarm's solves spread over the frames.
- A late frame (finished more than a period after its sensors, or cut short by the next
  frame's sensors), or one whose PGO was predicted to end too late, widens the stride by
  one.
- Each PGO that ends in time narrows it by one, down to the scenario's
  ``pgo.period_frames``.
- The first frames start at ``STRIDE_START``: every agent's first solves are cold (from
  the take-off plan) and were all late together.

Measured at 16 drones on the 2 cores, against skipping by the predicted wall time alone
(where every agent retried its PGO on the same frames and they ran late together): late
frames 6.0 and 5.3% against 30.2% twice, the stride alone; with the realtime PGO capped
at 3 evaluations, the PGO to end by 80% of the period and the states staggered,
0.2-0.5% (docs/performance-log.md has every run).
"""

from __future__ import annotations

from dataclasses import dataclass

STRIDE_START = 4  # the stride of the first frames: the first, cold solves spread
STRIDE_MAX = 8  # an agent short of time still runs its PGO every 8th frame
PGO_WALL_EMA = 0.3  # weight of the newest PGO wall time in the prediction
PGO_WALL_DECAY = 0.9  # each PGO skipped for time lowers the prediction: the agent retries


def staggered(frame: int, drone: int, every: int) -> bool:
    """Whether ``frame`` is one of ``drone``'s turns when it acts every ``every``-th frame,
    staggered by drone id so the swarm's turns spread evenly over the frames."""
    return (frame + drone) % every == 0


@dataclass
class PgoPacer:
    """One realtime agent's PGO pacing.

    period_frames: the scenario's ``pgo.period_frames``, the narrowest stride.
    stride: the PGO runs on frames with (frame + drone) % stride == 0.
    wall_s: predicted wall time of a PGO [s]; before the first one, the guess given to
    :meth:`start`.
    """

    period_frames: int
    stride: int
    wall_s: float = 0.0
    measured: bool = False  # wall_s is from this agent's PGOs, not the initial guess
    short: bool = False  # this frame's PGO was predicted to end too late
    last_frame: int = -1  # the frame of this agent's last PGO (-1: none yet)

    @classmethod
    def start(cls, period_frames: int, wall_s: float = 0.0) -> PgoPacer:
        """The pacer of the first frames; ``wall_s``: the PGO's wall time [s] assumed
        until the first one is measured."""
        return cls(period_frames, max(period_frames, STRIDE_START), wall_s)

    def turn(self, frame: int, drone: int) -> bool:
        """Whether ``frame`` is one of ``drone``'s PGO frames at the current stride."""
        return staggered(frame, drone, self.stride)

    def overdue(self, frame: int) -> bool:
        """Whether ``frame`` comes ``STRIDE_MAX`` frames or more after the last PGO (or
        the first ``STRIDE_MAX`` frames passed without one): the PGO then runs even on an
        agent that is behind, which would otherwise skip it on every frame and never run
        one (forest-16 learned on 2 cores, realtime: RPE 4.3-5.3 m with no PGO at all,
        0.6-0.7 m with one at least every 8th frame; docs/performance.md)."""
        return frame - self.last_frame >= STRIDE_MAX

    def fits(self, now: float, end: float) -> bool:
        """Whether a PGO started at ``now`` is predicted to end by ``end`` [s, one clock].
        If not, the prediction is lowered (so the agent retries) and the frame counts as
        short of time in :meth:`after_frame`."""
        if now + self.wall_s <= end:
            return True
        self.wall_s *= PGO_WALL_DECAY
        self.short = True
        return False

    def ran(self, wall_s: float, frame: int = -1) -> None:
        """A PGO of ``frame`` took ``wall_s`` [s]: the first one sets the prediction, later
        ones move it by ``PGO_WALL_EMA``."""
        self.last_frame = max(self.last_frame, frame)
        a = PGO_WALL_EMA if self.measured else 1.0
        self.wall_s += a * (wall_s - self.wall_s)
        self.measured = True

    def after_frame(self, late: bool, pgo_in_time: bool) -> None:
        """A frame ended: widen the stride by one if it was ``late`` or its PGO was
        predicted to end too late; else narrow it by one if it ran a PGO that ended in
        time (``pgo_in_time``)."""
        if late or self.short:
            self.stride = min(self.stride + 1, STRIDE_MAX)
        elif pgo_in_time:
            self.stride = max(self.stride - 1, self.period_frames)
        self.short = False
