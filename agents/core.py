"""The agent's whole frame protocol without any I/O: messages in, messages out.

:class:`AgentCore` is the agent's door and its frame: every message that reaches the
agent goes through :meth:`AgentCore.receive` (identity from the key, frame checks,
injected link loss, metering, the neighbour table), and a frame is

1. :meth:`~AgentCore.start` with the frame's sensors: the PVO to publish;
2. once the neighbours' PVO of the frame arrived (:meth:`~AgentCore.complete`, or the
   driver's wait ran out): :meth:`~AgentCore.share`, the front end to publish;
3. once their front ends arrived: :meth:`~AgentCore.finish`, the PGO (or the Kalman
   update), then :meth:`~AgentCore.telemetry` and, every ``STATE_PERIOD_FRAMES``-th
   frame, :meth:`~AgentCore.state`.

The networked agent (:mod:`agents.agent`: waits, deadlines, realtime pacing) and the
in-process drivers (:mod:`agents.lockstep`: offline runs, training data, benchmarks) only
move messages, so a networked lockstep run and an in-process run of one scenario give
identical estimates.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, replace
from enum import StrEnum

import numpy as np

from agents.coldstart import cold_start
from agents.neighbours import NeighbourTable, pvo_to_pose
from agents.pacing import staggered
from agents.settings import estimator_config, initial_state, make_matcher
from agents.trust import Trust, credible_shares, gross_odometry
from estimator.geometry import pose_from_rotvec, rotvec_of
from estimator.local import FrameEstimate, FrameInput, FrontEnd, LocalEstimator, Share
from estimator.matching import Matcher
from estimator.relocalize import align_rotation, level, rotate_view_by
from swarm_runtime.faults.links import LossModel, NoLoss
from swarm_runtime.net.metering import Meter
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import (
    ControlMsg,
    Message,
    PosesMsg,
    PvoMsg,
    SensorsMsg,
    StateMsg,
    TelemetryMsg,
    keys,
)
from swarm_runtime.wire.fields import counters
from swarm_runtime.wire.keys import Topic

log = logging.getLogger(__name__)

REJOIN_ROT_SIGMA_RAD = float(np.deg2rad(10.0))  # [rad] a neighbour's stale view of us
STATE_PERIOD_FRAMES = 10  # full-state broadcast period (and on a neighbour's (re)join)
FUTURE_FRAMES = 10  # a neighbour's message at most this many frames ahead is kept for later
EARLY_PER_NEIGHBOUR = 6  # the early buffer holds this many messages per neighbour at most
ESTIMATOR_ERRORS = (ValueError, ArithmeticError, np.linalg.LinAlgError)  # a failed frame
TELEMETRY_COUNTERS = tuple(counters(TelemetryMsg))  # the counters telemetry carries


def state_due(frame: int, drone: int) -> bool:
    """Whether ``drone`` broadcasts its full state after ``frame``: every
    ``STATE_PERIOD_FRAMES``-th frame, staggered by drone id (measured at 16 drones on 2
    cores: every agent's state on the same frames made those frames late together)."""
    return (frame - drone) % STATE_PERIOD_FRAMES == 0


class Phase(StrEnum):
    """Where the agent is in its frame: waiting for the neighbours' PVO, for their front
    ends, or between frames."""

    IDLE = "idle"
    PVO = "pvo"
    POSES = "poses"


class Event(StrEnum):
    """What a received message asks of the driver."""

    SENSORS = "sensors"  # a new frame's sensors: start it (AgentCore.start)
    END = "end"  # the run is over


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


@dataclass(frozen=True)
class FrameOutput:
    """The frame's full estimate, and whether it ran the PGO."""

    estimate: FrameEstimate
    ran_pgo: bool = True


class AgentCore:
    """Drone ``drone``'s estimator fed with decoded messages.

    meter: where received messages are counted (the networked agent passes its bus's,
    whose puts count the sent ones); loss: the injected link loss applied at the door
    (default the scenario's).
    """

    def __init__(
        self,
        scenario: Scenario,
        drone: int,
        pgo: bool | None = None,
        matcher: Matcher | None = None,
        meter: Meter | None = None,
        loss: LossModel | NoLoss | None = None,
    ) -> None:
        """matcher: the scenario's matcher, if one is built already (matchers keep no
        state between frames, so cores may share one); else it is built here."""
        self.scenario = scenario
        self.drone = drone
        self.neighbours = NeighbourTable(scenario.n_drones, drone)
        T, var_t, var_r = initial_state(scenario, drone)
        config = estimator_config(scenario, drone, pgo)
        self.coldstart = cold_start(scenario, drone)
        matcher = self.coldstart.matcher(make_matcher(scenario) if matcher is None else matcher)
        self.estimator = LocalEstimator(config, matcher, T, var_t, var_r)
        self.meter = Meter() if meter is None else meter
        self.loss: LossModel | NoLoss = LossModel(scenario) if loss is None else loss
        self.counters = AgentCounters()
        self.phase = Phase.IDLE
        self.sensors: SensorsMsg | None = None
        self.states: dict[int, StateMsg] = {}  # each neighbour's latest full state
        self.trust = Trust()
        self._front: FrontEnd | None = None
        self._arrived: dict[tuple[Topic, int], set[int]] = {}
        self._future: list[tuple[str, PvoMsg | PosesMsg, int]] = []
        self._realign = False

    @property
    def frame(self) -> int:
        return -1 if self.sensors is None else self.sensors.frame

    # -- the door ---------------------------------------------------------------------
    def receive(self, key: str, msg: Message, nbytes: int) -> Event | None:
        """A decoded message that arrived on ``key`` (``nbytes`` of payload). The drone it
        is from (or for) is the key's: a payload that names another is rejected. Returns
        what the driver must do, if anything."""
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
                return Event.SENSORS if msg.frame > self.frame else None
            self.reject(key, f"sensors of drone {msg.drone} on {key}")
        elif src != self.drone:
            self._from_neighbour(key, msg, nbytes)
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

    def _strike(self, drone: int) -> None:
        """A strike against neighbour ``drone``; quarantined, it is forgotten: held still."""
        if self.trust.strike(drone, max(self.frame, 0)):
            log.warning(
                "agent %d: neighbour %d quarantined at frame %d", self.drone, drone, self.frame
            )
            self.neighbours.forget(drone)
            self.states.pop(drone, None)

    def _from_neighbour(self, key: str, msg: PvoMsg | PosesMsg | StateMsg, nbytes: int) -> None:
        topic = _AGENT_TOPIC[type(msg)]
        if not isinstance(msg, StateMsg):
            if msg.frame > self.frame + FUTURE_FRAMES and self.frame >= 0:
                self.reject(key, f"frame {msg.frame}, this agent is at {self.frame}", True)
                return
            if msg.frame > self.frame:
                self._keep_early(key, msg, nbytes)  # a frame this agent has not started
                return
            if msg.frame < self.frame:
                self.counters.late += 1
                return
            # arrived, even if the injected loss drops it or its sender is quarantined:
            # nobody waits for a message that is not taken
            self._arrived.setdefault((topic, msg.frame), set()).add(msg.drone)
        if self.trust.quarantined(msg.drone, max(self.frame, 0)):
            self.counters.quarantined += 1
            return
        if self.loss.dropped(msg.drone, self.drone, topic, msg.frame):
            self.counters.dropped += 1
            return
        self.meter.rx(topic, key, nbytes)
        if isinstance(msg, PvoMsg):
            self.neighbours.on_pvo(msg)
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

    # -- the frame --------------------------------------------------------------------
    def start(self, msg: SensorsMsg) -> PvoMsg:
        """Start the frame of ``msg`` (the previous one finished); return the PVO
        increment to publish at once. Messages that came early for it are taken now."""
        if self.phase is not Phase.IDLE:
            raise RuntimeError(f"start() in phase {self.phase}: finish the frame first")
        self.sensors = msg
        self.phase = Phase.PVO
        future, self._future = self._future, []
        for key, early, nbytes in future:
            self._from_neighbour(key, early, nbytes)
        return PvoMsg(frame=msg.frame, drone=self.drone, pvo=msg.pvo.copy())

    def waiting_for(self) -> Topic | None:
        """The neighbours' topic the current phase waits for (None between frames)."""
        return _WAITS.get(self.phase)

    def arrived(self) -> set[int]:
        """The neighbours whose message of the current phase arrived this frame."""
        topic = self.waiting_for()
        return set() if topic is None else self._arrived.get((topic, self.frame), set())

    def complete(self, alive: set[int]) -> bool:
        """Whether every neighbour in ``alive`` sent the current phase's message."""
        return alive <= self.arrived()

    def share(self) -> PosesMsg:
        """Propagate and match with whatever neighbours' PVO arrived; the message to share."""
        msg = self.sensors
        if msg is None or self.phase is not Phase.PVO:
            raise RuntimeError(f"share() in phase {self.phase}: start a frame first")
        self.phase = Phase.POSES
        inp = self.coldstart.frame_input(msg.frame, self._frame_input(msg))
        try:
            fe = self.estimator.predict(inp)
        except ESTIMATOR_ERRORS as err:  # the matcher failed: the frame goes on unmatched
            self._failed("matcher", err)
            fe = self.estimator.predict(replace(inp, bearings=np.zeros((0, 3))))
        self._front = fe
        for drone in gross_odometry(fe, inp.fresh, self.estimator.config.uwb_sigma_m):
            self._strike(drone)
        ranges = self.coldstart.ranges(fe.ids, fe.ranges_m)
        return PosesMsg(
            frame=msg.frame,
            drone=self.drone,
            ids=fe.ids.copy(),
            t=fe.t_i_j.copy(),
            var=fe.var.copy(),
            observed=fe.match.matched.copy(),
            ranges_m=np.where(np.isfinite(ranges), ranges, -1.0),
            bearings=self.coldstart.bearings(),
        )

    def _failed(self, what: str, err: Exception) -> None:
        self.counters.failures += 1
        log.warning("agent %d frame %d: the %s failed (%s); the frame ends with the prior",
                    self.drone, self.frame, what, err)  # fmt: skip

    def _frame_input(self, msg: SensorsMsg) -> FrameInput:
        n = self.scenario.n_drones
        dT_others, fresh = self.neighbours.increments(msg.frame)
        ranges = np.full(n, np.nan)
        ids = msg.range_ids
        ok = (ids >= 0) & (ids < n) & (ids != self.drone)
        ranges[ids[ok]] = msg.ranges_m[ok]
        if self._realign and len(msg.bearings):
            self._realign_view(msg.bearings, span_deg=180.0)
        return FrameInput(
            dT_self=pvo_to_pose(msg.pvo),
            dT_others=dT_others,
            fresh=fresh,
            ranges_m=ranges,
            bearings=msg.bearings,
        )

    def pgo_due(self) -> bool:
        """Whether this frame is one of this drone's PGO frames: every
        ``pgo.period_frames``-th, staggered by drone id so the swarm's solves spread
        evenly over the frames."""
        return staggered(self.frame, self.drone, self.scenario.pgo.period_frames)

    def finish(self, optimize: bool = True) -> FrameOutput:
        """Optimize the frame with whatever neighbours' front ends of this frame arrived,
        on the PGO's frames (:meth:`pgo_due`); ``optimize`` False (a realtime agent short
        of time), or not due: finish it with the Kalman update instead (a due PGO not
        run counts as ``pgo_skipped``)."""
        if self.phase is not Phase.POSES:
            raise RuntimeError(f"finish() in phase {self.phase}: share() first")
        due = self.pgo_due()
        if due and not optimize:
            self.counters.pgo_skipped += 1
        ran = optimize and due
        heard = self.coldstart.shares(self.neighbours.shares(self.frame))
        shares = tuple(_share(p) for p in self._credible(heard))
        est, ran = self._update(shares, ran)
        self.coldstart.finish(self.frame, self.estimator)
        self.counters.initializing = self.coldstart.initializing()
        self.counters.frames += 1
        self.counters.quarantine = self.trust.count(self.frame)
        self.phase = Phase.IDLE
        for k in [k for k in self._arrived if k[1] < self.frame]:
            del self._arrived[k]
        return FrameOutput(estimate=est, ran_pgo=ran)

    def _credible(self, shares: list[PosesMsg]) -> list[PosesMsg]:
        """The neighbours' front ends without those grossly off this drone's own
        estimates (a strike against each of their senders)."""
        if self._front is None:
            return shares
        keep, liars = credible_shares(self._front, shares)
        for drone in liars:
            self._strike(drone)
        return keep

    def _update(self, shares: tuple[Share, ...], ran: bool) -> tuple[FrameEstimate, bool]:
        """The estimator's update; if it fails, or leaves a non-finite state, the frame
        ends with the prior (counted in ``failures``)."""
        fe = self._front
        try:
            est = self.estimator.update(shares, ran)
            if self.estimator.finite():
                return est, ran
            err: Exception = FloatingPointError("a non-finite state")
        except ESTIMATOR_ERRORS as e:
            err = e
        self._failed("PGO" if ran else "update", err)
        assert fe is not None
        return self.estimator.fall_back(fe), False

    def telemetry(self, out: FrameOutput, latency_ms: float) -> TelemetryMsg:
        """What this agent reports about the frame it finished: ``out`` and the counters;
        the frame's message counts are taken from the meter."""
        c, est = self.counters, out.estimate
        c.missing = self.neighbours.stale_count(
            self.frame, self.scenario.estimator.stale_after_frames
        )
        return TelemetryMsg(
            frame=self.frame,
            drone=self.drone,
            t_est=est.t_i_j,
            var=est.var_t,
            assignment=est.assignment,
            latency_ms=latency_ms,
            comm=self.meter.take(),
            **{name: getattr(c, name) for name in TELEMETRY_COUNTERS},
        )

    def state_due(self) -> bool:
        """Whether this agent broadcasts its full state after the frame (:func:`state_due`)."""
        return state_due(self.frame, self.drone)

    # -- (re)joining ------------------------------------------------------------------
    def state(self) -> StateMsg:
        """The current full estimate, for (re)joining neighbours."""
        est = self.estimator.estimate()
        o = self.estimator.others
        return StateMsg(
            frame=max(self.frame, 0),
            drone=self.drone,
            ids=o.copy(),
            rotvec=rotvec_of(est.T_i_j[o]),
            t=est.t_i_j[o],
            var=est.var_t[o],
        )

    def rejoin(self, alive: set[int]) -> int | None:
        """Once every neighbour in ``alive`` sent its state: (re)start from the best one
        (newest, then most certain about this drone; a reproducible choice). Returns the
        drone it started from, None while states are missing or none has this drone."""
        if not alive <= set(self.states):
            return None
        for st in sorted(self.states.values(), key=self._state_quality):
            if self.initialize_from(st):
                return st.drone
        return None

    def _state_quality(self, state: StateMsg) -> tuple[int, float]:
        """Sort key: newest first, then the neighbour most certain about this drone."""
        mine = [v for j, v in zip(state.ids, state.var, strict=True) if int(j) == self.drone]
        return (-state.frame, mine[0] if mine else float("inf"))

    def initialize_from(self, state: StateMsg) -> bool:
        """(Re)start from neighbour s's estimates: T_i_j = inv(T_s_i) T_s_j. False if s's
        state has no estimate of this drone."""
        ids = [int(j) for j in state.ids]
        if self.drone not in ids:
            return False
        n, s = self.scenario.n_drones, state.drone
        T_s = np.tile(np.eye(4), (n, 1, 1))
        var_s = np.zeros(n)
        for k, j in enumerate(ids):
            if 0 <= j < n:
                T_s[j] = pose_from_rotvec(state.rotvec[k], state.t[k])
                var_s[j] = state.var[k]
        T_s = level(T_s)
        T_i_s = np.linalg.inv(T_s[self.drone])
        T = T_i_s[None] @ T_s
        T[self.drone] = np.eye(4)
        d = np.linalg.norm(T[:, :3, 3], axis=1)
        var_r = np.full(n, REJOIN_ROT_SIGMA_RAD**2)
        var_t = var_s + var_s[self.drone] + (REJOIN_ROT_SIGMA_RAD * d) ** 2 + 0.05
        var_t[s] = var_s[self.drone] + 0.05
        self.estimator.reset(T, var_t, var_r)
        self._realign = True
        return True

    def _realign_view(self, bearings: np.ndarray, span_deg: float) -> None:
        """After a restart: remove the common rotation error of the borrowed view.

        (Tried also when detections matched nothing for 5 frames, e.g. after a blackout:
        it made blackout-5 worse, 1.01 m vs 0.35 m, so it is used only on rejoin.)"""
        est = self.estimator
        R = align_rotation(est.T[:, :3, 3], bearings, span_deg=span_deg)
        if np.allclose(R, np.eye(3)):
            self._realign = False
            return
        n = self.scenario.n_drones
        T = np.tile(np.eye(4), (n, 1, 1))
        T[est.others] = est.T
        T = rotate_view_by(T, R)
        T[self.drone] = np.eye(4)
        full = est.estimate()
        est.reset(T, full.var_t, full.var_r)
        self._realign = False


_AGENT_TOPIC = {PvoMsg: Topic.PVO, PosesMsg: Topic.POSES, StateMsg: Topic.STATE}
_TOPIC: dict[type, Topic] = {
    **_AGENT_TOPIC,
    SensorsMsg: Topic.SENSORS,
    ControlMsg: Topic.CONTROL,
}
_WAITS = {Phase.PVO: Topic.PVO, Phase.POSES: Topic.POSES}


def _share(p: PosesMsg) -> Share:
    """A neighbour's front-end message as the estimator's :class:`Share`."""
    return Share(
        src=p.drone,
        ids=p.ids,
        t=p.t,
        var=p.var,
        observed=p.observed if p.observed.size else np.zeros(p.ids.size, dtype=bool),
        ranges_m=np.where(p.ranges_m >= 0, p.ranges_m, np.nan) if p.ranges_m.size else None,
    )


__all__ = ["AgentCore", "AgentCounters", "Event", "FrameOutput", "Phase", "state_due"]
