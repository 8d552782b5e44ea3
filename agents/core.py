"""The agent's whole frame protocol without any I/O: messages in, messages out.

:class:`AgentCore` is the agent's door (:class:`agents.door.Door`: every message that
reaches the agent goes through :meth:`~agents.door.Door.receive`) and its frame:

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
from agents.counters import TELEMETRY_COUNTERS, AgentCounters, Ages
from agents.door import Door, Event
from agents.neighbourhood import Change, Neighbourhood
from agents.neighbours import AMEND_FRAMES, pvo_to_pose
from agents.pacing import staggered
from agents.rejoin import (
    REJOIN_ROT_SIGMA_RAD,
    STATE_PERIOD_FRAMES,
    best_first,
    realigned,
    start_from,
    state_due,
    state_of,
)
from agents.settings import estimator_config, initial_state, make_matcher
from agents.shares import Aged, usable_shares
from agents.trust import credible_shares, gross_odometry
from estimator.frame import FrameEstimate, FrameInput, FrontEnd, Share
from estimator.geometry import pose_from_rotvec
from estimator.local import MAX_VAR_M2, MAX_VAR_RAD2, LocalEstimator
from estimator.matching import Matcher
from swarm_runtime.faults.links import LossModel, NoLoss
from swarm_runtime.net.metering import Meter
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import (
    AgentMessage,
    PosesMsg,
    PvoMsg,
    SensorsMsg,
    StateMsg,
    TelemetryMsg,
)
from swarm_runtime.wire.keys import Topic

log = logging.getLogger(__name__)

ESTIMATOR_ERRORS = (ValueError, ArithmeticError, np.linalg.LinAlgError)  # a failed frame
ENTER_SPEED_M_S = 1.0  # [m/s] relative motion assumed of an entering neighbour's state
STATES_KEPT = 3  # a member's newest full states kept for starting newcomers


class Phase(StrEnum):
    """Where the agent is in its frame: waiting for the neighbours' PVO, for their front
    ends, or between frames."""

    IDLE = "idle"
    PVO = "pvo"
    POSES = "poses"


@dataclass(frozen=True)
class FrameOutput:
    """The frame's full estimate, and whether it ran the PGO."""

    estimate: FrameEstimate
    ran_pgo: bool = True


class AgentCore(Door):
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
        super().__init__(scenario, drone, meter, loss)
        T, var_t, var_r = initial_state(scenario, drone)
        config = estimator_config(scenario, drone, pgo)
        self.coldstart = cold_start(scenario, drone)
        matcher = self.coldstart.matcher(make_matcher(scenario) if matcher is None else matcher)
        self.hood = Neighbourhood.start(
            drone,
            scenario.n_drones,
            scenario.estimator.max_neighbours,
            scenario.rate_hz,
            np.linalg.norm(T[:, :3, 3], axis=1),
        )
        members = None if self.hood.everyone else self.hood.ids()
        self.estimator = LocalEstimator(config, matcher, T, var_t, var_r, members)
        self.phase = Phase.IDLE
        self._front: FrontEnd | None = None
        self._coasted = False  # the current frame was coasted (:meth:`skip_share`)
        self._realign = False
        self._gains: dict[int, np.ndarray] = {}  # frame -> the estimator's gain then, (N,)
        self._states_seen: dict[int, list[StateMsg]] = {}  # each member's latest states
        self.ages = Ages(scenario.n_drones, scenario.dt_s)  # in_frame_s: the driver's

    # -- the frame --------------------------------------------------------------------
    def start(self, msg: SensorsMsg) -> PvoMsg:
        """Start the frame of ``msg`` (the previous one finished); return the PVO
        increment to publish at once. Messages that came early for it are taken now."""
        if self.phase is not Phase.IDLE:
            raise RuntimeError(f"start() in phase {self.phase}: finish the frame first")
        self._regroup(msg.frame, self.hood.update(msg.frame, msg.range_ids, msg.ranges_m))
        self.sensors = msg
        self.phase = Phase.PVO
        self.ages.clear()
        self.neighbours.on_own(msg.frame, msg.pvo)
        if not self.realtime:  # what the emulated network delivers by this frame
            self.release((msg.frame + 1e-6) * self.scenario.dt_s)
        future, self._future = self._future, []
        for key, early, nbytes in future:
            self._deliver(key, early, nbytes)
        return PvoMsg(frame=msg.frame, drone=self.drone, pvo=msg.pvo.copy())

    def waiting_for(self) -> Topic | None:
        """The neighbours' topic the current phase waits for (None between frames)."""
        return _WAITS.get(self.phase)

    def arrived(self) -> set[int]:
        """The neighbours whose message of the current phase arrived this frame."""
        topic = self.waiting_for()
        return set() if topic is None else self._arrived.get((topic, self.frame), set())

    def complete(self, alive: set[int]) -> bool:
        """Whether every neighbour in ``alive`` that is in the neighbourhood sent the
        current phase's message."""
        return (alive & self.hood.heard_since_before(self.frame)) <= self.arrived()

    def _deliver(self, key: str, msg: AgentMessage, nbytes: int) -> None:
        """The door's delivery, of the neighbourhood's messages only
        (:meth:`agents.neighbourhood.Neighbourhood.takes`): the networked agent may still
        hold a sample of a drone that just left, or catch one of the frame a drone
        entered on; neither is taken, so networked and offline runs agree."""
        frame = None if isinstance(msg, StateMsg) else msg.frame
        if (frame is None or frame <= self.frame) and not self.hood.takes(msg.drone, frame):
            return
        super()._deliver(key, msg, nbytes)
        if isinstance(msg, StateMsg) and self.states.get(msg.drone) is msg:
            kept = self._states_seen.setdefault(msg.drone, [])
            kept.append(msg)
            del kept[:-STATES_KEPT]

    def members(self) -> set[int]:
        """The drones this agent estimates now (its neighbourhood)."""
        return set(self.hood.members)

    def _regroup(self, frame: int, change: Change) -> None:
        """The neighbourhood changed before ``frame``: the estimator drops those that left
        and starts those that entered (:meth:`_entering`)."""
        if not change:
            return
        n = self.scenario.n_drones
        T, var_t, var_r = np.tile(np.eye(4), (n, 1, 1)), np.zeros(n), np.zeros(n)
        for j in change.entered:
            T[j], var_t[j], var_r[j] = self._entering(j, frame)
        self.estimator.set_neighbours(self.hood.ids(), T, var_t, var_r)
        self.counters.regrouped += 1
        log.debug("agent %d frame %d: neighbours %s entered, %s left",
                  self.drone, frame, change.entered, change.left)  # fmt: skip

    def _strike(self, drone: int) -> None:
        """The door's strike; a neighbour quarantined for it leaves no state behind."""
        super()._strike(drone)
        if drone not in self.states:
            self._states_seen.pop(drone, None)

    def _settled_state(self, drone: int, frame: int) -> StateMsg | None:
        """``drone``'s newest full state of a frame before ``frame - 1``: a state goes out
        after its frame's telemetry, so the one of ``frame - 1`` may come before or after
        the next frame starts over the network; offline it is always there. Using only
        older ones keeps networked lockstep and offline runs equal."""
        settled = [st for st in self._states_seen.get(drone, ()) if st.frame <= frame - 2]
        return max(settled, key=lambda st: st.frame) if settled else None

    def _entering(self, j: int, frame: int) -> tuple[np.ndarray, float, float]:
        """A first pose of drone ``j`` entering the neighbourhood at ``frame``: (4, 4)
        T_i_j, var_t [m^2], var_r [rad^2], through the members that estimate j:

        - a member k's latest settled full state (:meth:`_settled_state`): T_i_k (this
          agent's estimate) times k's T_k_j;
        - a member k's latest front end (fresher, a position only): T_i_k times t_k_j.

        Each variance is grown by k's heading error over the distance (as a rejoin's,
        ``REJOIN_ROT_SIGMA_RAD``) and by ``ENTER_SPEED_M_S`` of relative motion over the
        message's age. The position is the least uncertain one; the rotation the best
        state's (the identity at the rotation cap without one). With no member that
        estimates j: at its last UWB range straight ahead, at the variance caps (the
        PGO's range factor and the matcher take it from there)."""
        est, rate = self.estimator, self.scenario.rate_hz
        positions: list[tuple[float, np.ndarray]] = []  # (var_t, t_i_j)
        rotation: tuple[float, float, np.ndarray] | None = None  # the best state's (var_t,
        # var_r, R_i_j)

        def grown(v: int, var: float, d: float, age: int) -> float:
            age_s = max(age, 0) / rate
            return float(
                est.var_t[v] + var + (REJOIN_ROT_SIGMA_RAD * d) ** 2
                + (ENTER_SPEED_M_S * age_s) ** 2
            )  # fmt: skip

        for k in sorted(self.hood.members):
            v = est.slot(k)
            if v is None:
                continue
            T_i_k = est.T[v]
            st = self._settled_state(k, frame)
            h = None if st is None else _index_of(st.ids, j)
            if st is not None and h is not None:
                T = T_i_k @ pose_from_rotvec(st.rotvec[h], st.t[h])
                vt = grown(v, float(st.var[h]), float(np.linalg.norm(st.t[h])), frame - st.frame)
                positions.append((vt, T[:3, 3]))
                if rotation is None or vt < rotation[0]:
                    vr = float(est.var_r[v]) + REJOIN_ROT_SIGMA_RAD**2
                    rotation = (vt, vr, T[:3, :3])
            sh = self.neighbours.table[k].share if k in self.neighbours.table else None
            h = None if sh is None else _index_of(sh.ids, j)
            if sh is not None and h is not None:
                t = T_i_k[:3, :3] @ sh.t[h] + T_i_k[:3, 3]
                d = float(np.linalg.norm(sh.t[h]))
                positions.append((grown(v, float(sh.var[h]), d, frame - sh.frame), t))
        T = np.eye(4)
        if not positions:
            r = self.hood.last_range_m[j]
            T[0, 3] = r if np.isfinite(r) else 0.0
            return T, MAX_VAR_M2, MAX_VAR_RAD2
        vt, T[:3, 3] = min(positions, key=lambda c: c[0])
        vr = MAX_VAR_RAD2
        if rotation is not None:
            T[:3, :3] = rotation[2]
            vr = min(rotation[1], MAX_VAR_RAD2)
        return T, min(vt, MAX_VAR_M2), vr

    def share(self) -> PosesMsg:
        """Propagate and match with whatever neighbours' PVO arrived; the message to share."""
        msg, inp = self._leave_pvo("share")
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

    def skip_share(self) -> None:
        """Leave the PVO phase without matching or sharing: a realtime agent behind (a
        newer frame's sensors are here) sheds the frame's detections. The neighbours'
        motion (the increments that came) still propagates them and :meth:`finish` still
        fuses the frame's UWB ranges; nothing is published for the frame but its PVO."""
        _, inp = self._leave_pvo("skip_share")
        self._front = self.estimator.predict(replace(inp, bearings=np.zeros((0, 3))))
        self.counters.coasted += 1
        self._coasted = True

    def _leave_pvo(self, caller: str) -> tuple[SensorsMsg, FrameInput]:
        """Enter the poses phase from the PVO phase: the late increments amended, the
        frame's input (through the cold start's filter)."""
        msg = self.sensors
        if msg is None or self.phase is not Phase.PVO:
            raise RuntimeError(f"{caller}() in phase {self.phase}: start a frame first")
        self.phase = Phase.POSES
        self._amend()
        return msg, self.coldstart.frame_input(msg.frame, self._frame_input(msg))

    def _failed(self, what: str, err: Exception) -> None:
        self.counters.failures += 1
        log.warning("agent %d frame %d: the %s failed (%s); the frame ends with the prior",
                    self.drone, self.frame, what, err)  # fmt: skip

    def _amend(self) -> None:
        """Apply the neighbours' late increments to the propagated state (out-of-sequence
        odometry, :class:`agents.neighbours.Amendment`)."""
        weights = []
        for a in self._amendments:
            g = [self._gains[k][a.drone] for k in range(a.frame, self.frame) if k in self._gains]
            weights.append(float(np.prod(g)))
            self.ages.used_pvo(a.drone, self.ages.of(self.frame, a.frame))
        if self._amendments:
            corrections = np.stack([a.correction for a in self._amendments])
            self.estimator.amend(
                [a.drone for a in self._amendments], corrections, np.array(weights)
            )
        self._amendments = []

    def _frame_input(self, msg: SensorsMsg) -> FrameInput:
        n = self.scenario.n_drones
        among = None if self.hood.everyone else self.hood.members
        dT_others, fresh = self.neighbours.increments(msg.frame, among)
        used = fresh.copy()
        used[self.drone] = False
        self.ages.used_pvo(used, self.ages.of(msg.frame, msg.frame))
        ranges = np.full(n, np.nan)
        ids = msg.range_ids
        ok = (ids >= 0) & (ids < n) & (ids != self.drone)
        ranges[ids[ok]] = msg.ranges_m[ok]
        if self._realign and len(msg.bearings):
            realigned(self.estimator, self.drone, msg.bearings, span_deg=180.0)
            self._realign = False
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
        coasted, self._coasted = self._coasted, False
        if coasted and not ran and not self.coldstart.initializing():
            # a coasted frame without a PGO uses no share (the Kalman update fuses this
            # drone's own ranges): the shares wait, in the table, for the next frame that
            # matches, where they are brought forward and checked (shed work: 1.4 ms a
            # coasted frame at 16 drones)
            shares: list[Aged] = []
        else:
            noise = self.estimator.config.noise
            heard = usable_shares(
                self.neighbours, self.frame, self._front, noise, self.coldstart.shares
            )
            shares = self._credible(heard)
        for sh in shares:
            self.ages.share[sh.share.src] = self.ages.of(self.frame, self.frame - sh.age)
        est, ran = self._update(tuple(sh.share for sh in shares), ran)
        gain = np.ones(self.scenario.n_drones)
        gain[self.estimator.others] = self.estimator.gain
        self._gains[self.frame] = gain
        for old in [k for k in self._gains if k <= self.frame - AMEND_FRAMES]:
            del self._gains[old]
        self.coldstart.finish(self.frame, self.estimator)
        self.counters.initializing = self.coldstart.initializing()
        self.counters.frames += 1
        self.counters.quarantine = self.trust.count(self.frame)
        self.phase = Phase.IDLE
        for k in [k for k in self._arrived if k[1] < self.frame]:
            del self._arrived[k]
        return FrameOutput(estimate=est, ran_pgo=ran)

    def _credible(self, shares: list[Aged]) -> list[Aged]:
        """The neighbours' front ends without those grossly off this drone's own
        estimates (a strike against each of their senders)."""
        if self._front is None:
            return shares
        _, liars = credible_shares(self._front, [a.share for a in shares], self.drone)
        for drone in liars:
            self._strike(drone)
        return [a for a in shares if a.share.src not in liars]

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

    def telemetry(self, out: FrameOutput, latency_ms: float, cpu_ms: float = 0.0) -> TelemetryMsg:
        """What this agent reports about the frame it finished: ``out``, the counters and
        the CPU time its driver measured for the frame (``cpu_ms``; 0: not measured); the
        frame's message counts are taken from the meter."""
        c, est = self.counters, out.estimate
        c.missing = self.neighbours.stale_count(
            self.frame, self.scenario.estimator.stale_after_frames, self.hood.members
        )
        return TelemetryMsg(
            frame=self.frame,
            drone=self.drone,
            t_est=est.t_i_j,
            var=est.var_t,
            assignment=est.assignment,
            latency_ms=latency_ms,
            comm=self.meter.take(),
            # cpu_ms has a frames.csv column too, but it is the driver's measurement
            **{name: getattr(c, name) for name in TELEMETRY_COUNTERS if name != "cpu_ms"},
            cpu_ms=cpu_ms,
            pvo_age_ms=self.ages.pvo.copy(),
            share_age_ms=self.ages.share.copy(),
            tracked=np.zeros(0, dtype=bool) if self.hood.everyone else self.estimator.tracked,
        )

    def state_due(self) -> bool:
        """Whether this agent broadcasts its full state after the frame (:func:`state_due`)."""
        return state_due(self.frame, self.drone)

    # -- (re)joining ------------------------------------------------------------------
    def state(self) -> StateMsg:
        """The current full estimate, for (re)joining neighbours."""
        return state_of(self.estimator, self.drone, self.frame)

    def rejoin(self, alive: set[int]) -> int | None:
        """Once every neighbour in ``alive`` (and the neighbourhood) sent its state:
        (re)start from the best one
        (:func:`agents.rejoin.best_first`). Returns the drone it started from, None while
        states are missing or none has this drone."""
        if not (alive & self.hood.members) <= set(self.states):
            return None
        for st in best_first(list(self.states.values()), self.drone):
            if self.initialize_from(st):
                return st.drone
        return None

    def initialize_from(self, state: StateMsg) -> bool:
        """(Re)start from neighbour s's estimates (:func:`agents.rejoin.start_from`); the
        first detections then re-anchor the view. False if s's state has no estimate of
        this drone."""
        start = start_from(state, self.drone, self.scenario.n_drones)
        if start is None:
            return False
        self.estimator.reset(*start)
        self._realign = True
        return True


_WAITS = {Phase.PVO: Topic.PVO, Phase.POSES: Topic.POSES}


def _index_of(ids: np.ndarray, drone: int) -> int | None:
    """The index of ``drone`` in ``ids`` (K,), None if it is not there."""
    hits = np.flatnonzero(np.asarray(ids) == drone)
    return int(hits[0]) if hits.size else None


__all__ = [
    "STATE_PERIOD_FRAMES",
    "AgentCore",
    "AgentCounters",
    "Event",
    "FrameOutput",
    "Phase",
    "state_due",
]
