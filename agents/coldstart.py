"""The agent's side of the cold start (``estimator.init`` coarse or unknown): what
:class:`~agents.core.AgentCore` hands it in a frame and what it gets back. The math is in
:mod:`estimator.coldstart`; this module only moves arrays between the frame, the wire
messages and the estimator.

A neighbour is *initializing* until the cold start localizes it, *localized* after. While
initializing it is left out of the matcher (:class:`LocalizedOnly`), its ranges out of
the frame's input, and its shares (and every share's observations of it) out of the PGO;
its estimate keeps its prior at the variance caps. The agent shares its anonymous
bearings (``PosesMsg.bearings``) while it initializes a neighbour or a neighbour still
shares its own (which means that one still initializes), so that every drone can fix
every heading. AgentCore calls it from three places: its constructor
(:func:`cold_start`, the matcher), :meth:`~agents.core.AgentCore.share` (the frame's
input and the bearings) and :meth:`~agents.core.AgentCore.finish` (the shares, then the
step). With the plan (:class:`NoColdStart`) every call hands back what it is given.
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np

from estimator.coldstart import ColdStart, ColdStartConfig, SharedView
from estimator.coldstart.seat import seat
from estimator.local import FrameInput, LocalEstimator
from estimator.matching import Matcher
from estimator.matching.base import UNMATCHED_VARIANCE_M2, MatchInput, MatchResult
from estimator.propagation import ProcessNoise
from swarm_runtime.scenario import Scenario
from swarm_runtime.scenario.settings import InitMode
from swarm_runtime.wire import PosesMsg

log = logging.getLogger(__name__)

NO_BEARINGS = np.zeros((0, 3))
SHARING_FRAMES = 5  # a neighbour that sent bearings this recently still initializes


class LocalizedOnly:
    """A matcher over the localized neighbours only; the others come back unmatched.
    With every neighbour localized it is the wrapped matcher itself (same call, same
    result)."""

    def __init__(self, inner: Matcher, localized: np.ndarray) -> None:
        """localized: (N,) bool by drone id, shared with (and updated by) the cold start."""
        self.inner = inner
        self.localized = localized
        self.name = inner.name

    def match(self, inp: MatchInput) -> MatchResult:
        keep = self.localized[inp.prior_ids]
        if keep.all():
            return self.inner.match(inp)
        p = inp.n_priors
        out = MatchResult(
            assignment=np.full(p, -1, dtype=np.int64),
            position=inp.prior_t.copy(),
            variance=np.full(p, UNMATCHED_VARIANCE_M2),
            score=np.zeros(p),
        )
        if not keep.any():
            return out
        var = None if inp.prior_var is None else inp.prior_var[keep]
        sub = self.inner.match(
            MatchInput(
                inp.prior_t[keep], inp.prior_ids[keep], inp.ranges_m[keep], inp.bearings, var
            )
        )
        out.assignment[keep], out.position[keep] = sub.assignment, sub.position
        out.variance[keep], out.score[keep] = sub.variance, sub.score
        return out


class NoColdStart:
    """``estimator.init: plan``: every neighbour localized from the start."""

    def initializing(self) -> int:
        return 0

    def matcher(self, matcher: Matcher) -> Matcher:
        return matcher

    def frame_input(self, frame: int, inp: FrameInput) -> FrameInput:
        return inp

    def bearings(self) -> np.ndarray:
        return NO_BEARINGS

    def ranges(self, ids: np.ndarray, ranges_m: np.ndarray) -> np.ndarray:
        return ranges_m

    def shares(self, msgs: list[PosesMsg]) -> list[PosesMsg]:
        return msgs

    def finish(self, frame: int, estimator: LocalEstimator) -> None:
        return None


class AgentColdStart(NoColdStart):
    """Drone ``drone``'s cold start in ``scenario`` (``estimator.init`` coarse or unknown)."""

    def __init__(self, scenario: Scenario, drone: int) -> None:
        cs, pvo = scenario.estimator.coldstart, scenario.sensors.pvo
        config = ColdStartConfig(
            n_drones=scenario.n_drones,
            self_id=drone,
            noise=ProcessNoise(pvo.trans_noise_m, float(np.deg2rad(pvo.rot_noise_deg))),
            window_frames=max(2, round(cs.window_s * scenario.rate_hz)),
            min_votes=cs.min_votes,
            range_max_age_frames=max(1, round(cs.range_max_age_s * scenario.rate_hz)),
        )
        self.drone = drone
        self._frame = -1
        self.solver = ColdStart(config, np.eye(scenario.n_drones, dtype=bool)[drone])
        self._inp: FrameInput | None = None
        self._heard: dict[int, np.ndarray] = {}  # neighbour -> its bearings of this frame
        self._views: list[SharedView] = []
        self._shared_at = -(10**9)  # the last frame a neighbour sent bearings

    def initializing(self) -> int:
        return int(self.solver.initializing.size)

    def matcher(self, matcher: Matcher) -> Matcher:
        return LocalizedOnly(matcher, self.solver.localized)

    def frame_input(self, frame: int, inp: FrameInput) -> FrameInput:
        """Keep the frame's own sensors for :meth:`finish`; the estimator gets no range
        to a neighbour still initializing."""
        self._frame, self._inp = frame, inp
        self.solver.ranges.record(frame, self.drone, np.arange(inp.ranges_m.size), inp.ranges_m)
        return replace(inp, ranges_m=np.where(self.solver.localized, inp.ranges_m, np.nan))

    def bearings(self) -> np.ndarray:
        """This frame's bearings to share: while anyone still initializes."""
        busy = self.initializing() > 0 or self._frame - self._shared_at < SHARING_FRAMES
        return self._inp.bearings if busy and self._inp is not None else NO_BEARINGS

    def ranges(self, ids: np.ndarray, ranges_m: np.ndarray) -> np.ndarray:
        """The ranges to share with the front end (K,) [m] of targets ``ids``: all of
        this frame's, those to neighbours still initializing too (the others' layouts need
        them; only this agent's estimator goes without)."""
        return ranges_m if self._inp is None else self._inp.ranges_m[ids]

    def shares(self, msgs: list[PosesMsg]) -> list[PosesMsg]:
        """Take the neighbours' ranges, bearings and matched positions of the frame; the
        PGO gets the shares of localized neighbours, without what they say of the others."""
        self._heard, self._views = {}, []
        localized, keep = self.solver.localized, []
        for p in msgs:
            self.solver.ranges.record(p.frame, p.drone, p.ids, p.ranges_m)
            if p.bearings.size:
                self._heard[p.drone] = p.bearings
                self._shared_at = p.frame
            observed = p.observed if p.observed.size else np.zeros(p.ids.size, dtype=bool)
            self._views.append(SharedView(p.drone, p.ids, p.t, observed))
            if localized[p.drone]:
                ok = localized[np.clip(p.ids, 0, localized.size - 1)]
                keep.append(p if ok.all() else replace(p, observed=observed & ok))
        return keep

    def finish(self, frame: int, estimator: LocalEstimator) -> None:
        """The cold start's step; a neighbour it localizes is seated in the estimator."""
        inp = self._inp
        if inp is None or not self.initializing():
            return
        bearings = {self.drone: inp.bearings, **self._heard}
        estimates = estimator.estimate().T_i_j
        found = self.solver.step(
            frame, inp.dT_self, inp.dT_others, bearings, estimates, self._views
        )
        for loc in found:
            seat(estimator, loc.drone, loc.T, loc.cov)
            log.info("agent %d frame %d: neighbour %d localized", self.drone, frame, loc.drone)


def cold_start(scenario: Scenario, drone: int) -> NoColdStart:
    """The cold start of ``drone`` for the scenario's ``estimator.init``."""
    if scenario.estimator.init is InitMode.PLAN:
        return NoColdStart()
    return AgentColdStart(scenario, drone)
