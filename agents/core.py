"""The agent's per-frame logic without any I/O: messages in, messages out.

The networked agent (:mod:`agents.agent`) and offline drivers run this same code, so a
networked lockstep run and an in-process run of one scenario give identical estimates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.neighbours import NeighbourTable, pvo_to_pose
from agents.pacing import staggered
from estimator.geometry import pose_from_rotvec, rotvec_of, so3_exp
from estimator.local import EstimatorConfig, FrameEstimate, FrameInput, LocalEstimator, Share
from estimator.matching import Matcher, build_matcher, parse_matcher_spec
from estimator.pgo import PgoConfig
from estimator.propagation import ProcessNoise
from estimator.relocalize import align_rotation, level, rotate_view_by
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire.messages import PosesMsg, PvoMsg, SensorsMsg, StateMsg
from swarm_runtime.world.trajectory import planned_initial_poses

INIT_ROT_SIGMA_RAD = float(np.deg2rad(1.0))  # [rad] take-off plan heading uncertainty
REJOIN_ROT_SIGMA_RAD = float(np.deg2rad(10.0))  # [rad] a neighbour's stale view of us


def estimator_config(scenario: Scenario, drone: int, pgo: bool | None = None) -> EstimatorConfig:
    """The estimator settings of ``drone`` from the scenario (``pgo`` overrides it)."""
    s = scenario
    return EstimatorConfig(
        n_drones=s.n_drones,
        self_id=drone,
        noise=ProcessNoise(
            trans_sigma_m=s.sensors.pvo.trans_noise_m,
            rot_sigma_rad=float(np.deg2rad(s.sensors.pvo.rot_noise_deg)),
        ),
        uwb_sigma_m=s.sensors.uwb.noise_m if s.pgo.range_sigma_m is None else s.pgo.range_sigma_m,
        use_observations=s.matcher != "none",
        pgo_enabled=s.pgo.enabled if pgo is None else pgo,
        use_ranges=s.pgo.use_ranges,
        use_shares=s.pgo.use_shares,
        use_pair_ranges=s.pgo.use_pair_ranges,
        prior_inflation=s.pgo.prior_inflation,
        observation_var_scale=observation_var_scale(s),
        ego=s.pgo.ego,
        joint_prior=s.pgo.joint_prior,
        share_inflation=s.pgo.share_inflation,
        pgo=PgoConfig(
            huber_delta=s.pgo.huber_delta,
            huber_curvature=s.pgo.huber_curvature,
            max_nfev=max_nfev(s),
            tol=s.pgo.tolerance,
            solver=s.pgo.solver,
            warm_steps=s.pgo.warm_steps,
        ),
    )


SIMPLE_MATCH_VAR_SCALE = 0.03  # see PgoSettings.observation_var_scale


def max_nfev(scenario: Scenario) -> int:
    """The PGO's cap on scipy evaluations: ``pgo.max_nfev``, and in realtime mode at most
    ``pgo.realtime_max_nfev``."""
    p = scenario.pgo
    if scenario.mode == "realtime" and p.realtime_max_nfev is not None:
        return min(p.max_nfev, p.realtime_max_nfev)
    return p.max_nfev


def observation_var_scale(scenario: Scenario) -> float:
    """The PGO's factor on matcher variances: the scenario's, else the matcher default."""
    if scenario.pgo.observation_var_scale is not None:
        return scenario.pgo.observation_var_scale
    return SIMPLE_MATCH_VAR_SCALE if scenario.matcher.startswith("simple") else 1.0


def initial_state(scenario: Scenario, drone: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Take-off plan relative poses with seeded noise: (N,4,4) T_i_j, (N,) var_t, var_r."""
    n = scenario.n_drones
    T_W = planned_initial_poses(scenario)
    T_W_i_inv = np.linalg.inv(T_W[drone])
    rng = np.random.default_rng([scenario.seed, 7919, drone])
    sigma = scenario.estimator.init_noise_m
    T = T_W_i_inv[None] @ T_W
    T[:, :3, 3] += rng.normal(0.0, sigma, (n, 3))
    T[:, :3, :3] = T[:, :3, :3] @ so3_exp(rng.normal(0.0, INIT_ROT_SIGMA_RAD, (n, 3)))
    T[drone] = np.eye(4)
    var_t = np.full(n, max(sigma**2, 1e-4))
    var_r = np.full(n, INIT_ROT_SIGMA_RAD**2)
    return T, var_t, var_r


def make_matcher(scenario: Scenario) -> Matcher:
    return build_matcher(parse_matcher_spec(scenario.matcher), scenario.estimator.learned_weights)


@dataclass(frozen=True)
class FrameOutput:
    """The frame's full estimate (for telemetry)."""

    estimate: FrameEstimate


class AgentCore:
    """Drone ``drone``'s estimator fed with decoded messages.

    Per frame: :meth:`on_sensors` (returns the PVO to publish), then, once the
    neighbours' PVO of the frame arrived, :meth:`front_end` (returns the poses message to
    publish), then, once their poses of the frame arrived, :meth:`estimate`.
    """

    def __init__(
        self,
        scenario: Scenario,
        drone: int,
        pgo: bool | None = None,
        matcher: Matcher | None = None,
    ) -> None:
        """matcher: the scenario's matcher, if one is built already (matchers keep no
        state between frames, so cores may share one); else it is built here."""
        self.scenario = scenario
        self.drone = drone
        self.neighbours = NeighbourTable(scenario.n_drones, drone)
        T, var_t, var_r = initial_state(scenario, drone)
        config = estimator_config(scenario, drone, pgo)
        matcher = make_matcher(scenario) if matcher is None else matcher
        self.estimator = LocalEstimator(config, matcher, T, var_t, var_r)
        self.sensors: SensorsMsg | None = None
        self._realign = False

    @property
    def frame(self) -> int:
        return -1 if self.sensors is None else self.sensors.frame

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

    def on_sensors(self, msg: SensorsMsg) -> PvoMsg:
        """Store the frame's sensors; return the PVO increment to publish at once."""
        self.sensors = msg
        return PvoMsg(frame=msg.frame, drone=self.drone, pvo=msg.pvo.copy())

    def front_end(self) -> PosesMsg:
        """Propagate and match with whatever neighbours' PVO arrived; the message to share."""
        msg = self.sensors
        if msg is None:
            raise RuntimeError("front_end() called before on_sensors()")
        n = self.scenario.n_drones
        dT_others, fresh = self.neighbours.increments(msg.frame)
        ranges = np.full(n, np.nan)
        ids = msg.range_ids
        ok = (ids >= 0) & (ids < n) & (ids != self.drone)
        ranges[ids[ok]] = msg.ranges_m[ok]
        if self._realign and len(msg.bearings):
            self._realign_view(msg.bearings, span_deg=180.0)
        fe = self.estimator.predict(
            FrameInput(
                dT_self=pvo_to_pose(msg.pvo),
                dT_others=dT_others,
                fresh=fresh,
                ranges_m=ranges,
                bearings=msg.bearings,
            )
        )
        return PosesMsg(
            frame=msg.frame,
            drone=self.drone,
            ids=fe.ids.copy(),
            t=fe.t_i_j.copy(),
            var=fe.var.copy(),
            observed=fe.match.matched.copy(),
            ranges_m=np.where(np.isfinite(fe.ranges_m), fe.ranges_m, -1.0),
        )

    def pgo_due(self) -> bool:
        """Whether this frame is one of this drone's PGO frames: every
        ``pgo.period_frames``-th, staggered by drone id so the swarm's solves spread
        evenly over the frames."""
        return staggered(self.frame, self.drone, self.scenario.pgo.period_frames)

    def estimate(self, optimize: bool = True) -> FrameOutput:
        """Optimize the frame with whatever neighbours' poses of this frame arrived, on the
        PGO's frames (:meth:`pgo_due`); ``optimize`` False, or not due: finish it with the
        Kalman update instead (LocalEstimator.update)."""
        optimize = optimize and self.pgo_due()
        shares = tuple(
            Share(
                src=p.drone,
                ids=p.ids,
                t=p.t,
                var=p.var,
                observed=p.observed if p.observed.size else np.zeros(p.ids.size, dtype=bool),
                ranges_m=np.where(p.ranges_m >= 0, p.ranges_m, np.nan) if p.ranges_m.size else None,
            )
            for p in self.neighbours.shares(self.frame)
        )
        return FrameOutput(estimate=self.estimator.update(shares, optimize))


__all__ = ["AgentCore", "FrameOutput", "estimator_config", "initial_state"]
