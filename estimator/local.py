"""One drone's relative localization of its neighbours, one frame at a time.

:class:`LocalEstimator` is pure (no I/O). A frame has two halves, with one exchange
between them:

1. :meth:`LocalEstimator.predict`: propagate the priors with both odometry increments and
   run the matcher; the result (:class:`FrontEnd`) is what the agent shares with its
   neighbours: every neighbour's front-end position, its variance and whether it was
   matched to a detection this frame.
2. :meth:`LocalEstimator.update`: pose-graph optimization with prior factors, own
   mutual-state (matched detection) factors, UWB range factors and the neighbours'
   front-end observations of the *same* frame as mutual-state factors.

Sharing same-frame front-end observations (rather than last frame's optimized poses) is
what the paper's centralized PGO does with every observer's matches; it avoids feeding an
agent's own past estimates back to it (no double counting) and one frame of odometry noise
on every shared factor. With matcher ``none`` (the paper's PVO baseline) there are no
inter-robot observations: the result is the odometry propagation alone. With
``pgo_enabled=False`` (the paper's ablation) matched positions replace the priors.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from estimator.frame import FrameEstimate, FrameInput, FrontEnd, Share
from estimator.geometry import make_pose, pose_from_rotvec, rotvec_of
from estimator.kalman import kalman_update
from estimator.matching.base import Matcher, MatchInput, MatchResult
from estimator.neighbour_set import carried_joint, diagonal_covariances, neighbour_ids
from estimator.pgo.factors import DetectionFactors, PairRangeFactors, RangeFactors, ShareFactors
from estimator.pgo.graph import PgoConfig, PoseGraph, SolveResult
from estimator.propagation import (
    ProcessNoise,
    block_diagonal,
    bound_covariance,
    bound_joint_covariance,
    diagonal_blocks,
    observer_noise,
    propagate_covariance,
    propagate_joint_covariance,
    propagate_priors,
    sqrt_information,
)

MIN_VAR_M2 = 1e-4  # [m^2] floor of any position variance
MIN_VAR_RAD2 = 1e-6  # [rad^2] floor of any rotation variance
# Caps: a neighbour unobserved for long keeps a bounded prior, so one bad frame's nearly
# singular information matrix cannot blow the next prior up (seen: variances of 1e7 m^2).
MAX_VAR_M2 = 100.0  # [m^2]
MAX_VAR_RAD2 = 0.25  # [rad^2], about 29 degrees standard deviation
SELF = -1  # the observer's entry in the drone -> variable table
UNTRACKED = -2  # a drone outside the observer's neighbourhood
_LO = np.array([MIN_VAR_RAD2] * 3 + [MIN_VAR_M2] * 3)
_HI = np.array([MAX_VAR_RAD2] * 3 + [MAX_VAR_M2] * 3)


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of one agent's estimator (built from the scenario at the edge).

    use_observations: False for matcher ``none`` (no detections, ranges or shares).
    uwb_sigma_m: UWB range std the PGO assumes [m] (calibrated 0.15: NLOS-biased ranges,
    see the scenario's ``pgo.range_sigma_m``). share_inflation: variance factor on shared
    observations [-]. prior_inflation: variance factor on the propagated priors in the PGO.
    observation_var_scale: factor on the matcher's variances (own and shared) in the PGO.
    use_pair_ranges: the neighbours' own UWB ranges (shared with their front ends) as
    rotation-free pair-range factors (needs use_shares and use_ranges).
    ego: estimate the observer's own odometry error of the frame as one variable shared by
    all priors (see :class:`estimator.pgo.PoseGraph` ``ego_sigma``).
    joint_prior: keep the neighbours' joint (6P, 6P) covariance from frame to frame (the
    PGO's posterior correlates them, through the shares and the ego variable) and use it
    as one joint prior; False keeps only each neighbour's 6 x 6 block.
    """

    n_drones: int
    self_id: int
    noise: ProcessNoise = field(default_factory=ProcessNoise)
    uwb_sigma_m: float = 0.15
    use_observations: bool = True
    pgo_enabled: bool = True
    use_ranges: bool = True
    use_shares: bool = True
    use_pair_ranges: bool = False
    share_inflation: float = 1.0
    prior_inflation: float = 1.0
    observation_var_scale: float = 1.0
    ego: bool = True
    joint_prior: bool = True
    pgo: PgoConfig = field(default_factory=PgoConfig)


class LocalEstimator:
    """Observer i's filter over the poses of the N-1 other drones."""

    def __init__(
        self,
        config: EstimatorConfig,
        matcher: Matcher,
        T_i_j: np.ndarray,
        var_t: np.ndarray,
        var_r: np.ndarray,
        neighbours: Sequence[int] | np.ndarray | None = None,
    ) -> None:
        """T_i_j: (N, 4, 4) initial poses; var_t: (N,) [m^2]; var_r: (N,) [rad^2];
        neighbours: the drones estimated (the neighbourhood; default every other drone)."""
        n, i = config.n_drones, config.self_id
        if not 0 <= i < n:
            raise ValueError(f"self_id {i} outside [0, {n})")
        self.config = config
        self.matcher = matcher
        self._slot = np.full(n, UNTRACKED, dtype=np.int64)  # drone id -> variable index
        self._index(neighbour_ids(n, i, neighbours))
        self.T: np.ndarray  # (P, 4, 4) T_i_j of the neighbours estimated
        self.cov: np.ndarray  # (P, 6, 6) their covariances' diagonal blocks
        self.cov_joint: np.ndarray | None  # (6P, 6P) their joint covariance, if kept
        self.reset(T_i_j, var_t, var_r)
        self._front: FrontEnd | None = None
        # (P,) position variance after / before the last frame's update, in [0, 1]
        self.gain = np.ones(self.others.size)

    def set_neighbours(
        self,
        neighbours: Sequence[int] | np.ndarray,
        T_i_j: np.ndarray,
        var_t: np.ndarray,
        var_r: np.ndarray,
    ) -> None:
        """Change the set of drones estimated, between frames: a drone that stays keeps
        its pose, its covariance and its correlations with the others that stay; one that
        leaves is dropped from the state and its joint covariance; one that enters starts
        from ``T_i_j[j]`` (N, 4, 4) with the variances ``var_t[j]`` [m^2] and
        ``var_r[j]`` [rad^2] (N,), uncorrelated with the rest. Rows of drones that stay are
        not read."""
        if self._front is not None:
            raise RuntimeError("set_neighbours() between predict() and update()")
        n = self.config.n_drones
        new = neighbour_ids(n, self.config.self_id, neighbours)
        if np.array_equal(new, self.others):
            return
        old_slot = self._slot[new]  # (P',) the old variable of each, < 0 if it enters
        kept = old_slot >= 0
        T = np.asarray(T_i_j, dtype=float).reshape(n, 4, 4)[new].copy()
        T[kept] = self.T[old_slot[kept]]
        fresh = diagonal_covariances(np.reshape(var_t, n)[new], np.reshape(var_r, n)[new])
        if self.cov_joint is not None:
            self.cov_joint = carried_joint(self.cov_joint, old_slot, fresh)
        fresh[kept] = self.cov[old_slot[kept]]
        gain = np.ones(new.size)
        gain[kept] = self.gain[old_slot[kept]]
        self.T, self.cov, self.gain = T, fresh, gain
        self._index(new)

    def _index(self, ids: np.ndarray) -> None:
        """Make ``ids`` (P,) the drones estimated: the drone id -> variable table (SELF for
        the observer, UNTRACKED outside the set)."""
        self.others = ids
        self._slot[:] = UNTRACKED
        self._slot[self.config.self_id] = SELF
        self._slot[ids] = np.arange(ids.size)

    def reset(self, T_i_j: np.ndarray, var_t: np.ndarray, var_r: np.ndarray) -> None:
        """Restart from new poses (N, 4, 4) and variances (N,) [m^2], (N,) [rad^2]."""
        n = self.config.n_drones
        self.T = np.asarray(T_i_j, dtype=float).reshape(n, 4, 4)[self.others].copy()
        o = self.others
        self.cov = diagonal_covariances(np.reshape(var_t, n)[o], np.reshape(var_r, n)[o])
        self.cov_joint = block_diagonal(self.cov) if self.config.joint_prior else None
        self._front = None

    @property
    def var_t(self) -> np.ndarray:
        """(P,) isotropic position variance of each neighbour [m^2]."""
        return np.trace(self.cov[:, 3:, 3:], axis1=1, axis2=2) / 3.0

    @property
    def var_r(self) -> np.ndarray:
        """(P,) isotropic rotation variance of each neighbour [rad^2]."""
        return np.trace(self.cov[:, :3, :3], axis1=1, axis2=2) / 3.0

    @property
    def _pairs_on(self) -> bool:
        c = self.config
        return c.use_shares and c.use_ranges and c.use_pair_ranges

    @property
    def _ego_on(self) -> bool:
        c = self.config
        return c.ego and c.pgo_enabled and c.use_observations

    @property
    def tracked(self) -> np.ndarray:
        """(N,) bool: the drones this observer estimates (its neighbourhood)."""
        out = np.zeros(self.config.n_drones, dtype=bool)
        out[self.others] = True
        return out

    def estimate(self, match: MatchResult | None = None) -> FrameEstimate:
        """The current state as a :class:`FrameEstimate` over all N drones."""
        n, i, o = self.config.n_drones, self.config.self_id, self.others
        T = np.tile(np.eye(4), (n, 1, 1))
        T[o] = self.T
        var_t, var_r = np.zeros(n), np.zeros(n)
        var_t[o], var_r[o] = self.var_t, self.var_r
        assignment, score = np.full(n, -1, dtype=np.int64), np.zeros(n)
        if match is not None:
            assignment[o], score[o] = match.assignment, match.score
        assignment[i] = -1
        return FrameEstimate(T, var_t, var_r, assignment, score)

    def predict(self, inp: FrameInput) -> FrontEnd:
        """Propagate and match; keep the result for :meth:`update`."""
        cfg, o = self.config, self.others
        stale = ~np.asarray(inp.fresh, dtype=bool)[o]
        dT_j = np.asarray(inp.dT_others, dtype=float)[o]
        T = propagate_priors(self.T, inp.dT_self, dT_j)
        joint = None
        if self.cov_joint is not None:
            joint = propagate_joint_covariance(
                self.cov_joint, self.T, T, inp.dT_self, dT_j, cfg.noise, stale, not self._ego_on
            )
            joint = bound_joint_covariance(joint, _LO, _HI)
            cov = diagonal_blocks(joint)
        else:
            cov = propagate_covariance(
                self.cov, self.T, T, inp.dT_self, dT_j, cfg.noise, stale, not self._ego_on
            )
            cov = bound_covariance(cov, _LO, _HI)
        ranges = np.asarray(inp.ranges_m, dtype=float)[o]
        if cfg.use_observations:
            var_t = np.trace(cov[:, 3:, 3:], axis1=1, axis2=2) / 3.0
            match = self.matcher.match(MatchInput(T[:, :3, 3], o, ranges, inp.bearings, var_t))
        else:
            match = _no_match(T)
        self._front = FrontEnd(o.copy(), T, cov, ranges, match, joint)
        return self._front

    def update(self, shares: tuple[Share, ...] = (), optimize: bool = True) -> FrameEstimate:
        """Optimize the frame predicted last with the neighbours' same-frame shares.

        optimize: False finishes the frame without the PGO (the frames between
        ``pgo.period_frames``, or an agent behind in realtime): the observer's own
        odometry noise that the PGO's ego variable would have taken is added to the
        covariance, then the frame's own matches and ranges are fused with the prior by
        a Kalman update (:mod:`estimator.kalman`; measured offline on forest-16 with the
        PGO every 2nd / 4th frame: RPE 0.165 / 0.505 m, against 0.296 / 1.095 m when the
        matches replaced their priors, as with the PGO off).
        """
        fe, cfg = self._front, self.config
        if fe is None:
            raise RuntimeError("update() called before predict()")
        self._front = None
        T, cov = fe.T_prior.copy(), fe.cov.copy()
        joint = fe.cov_joint
        if not optimize and self._ego_on:
            extra = observer_noise(fe.T_prior, cfg.noise)
            joint = None if joint is None else joint + extra
            cov = cov + diagonal_blocks(extra)
        if cfg.use_observations and cfg.pgo_enabled and optimize:
            graph = self._graph(
                fe,
                self._share_factors(shares) if cfg.use_shares else None,
                self._pair_factors(shares) if self._pairs_on else None,
            )
            sol = solve(graph, cfg.pgo)
            T = make_pose(sol.R, sol.t)
            assert sol.cov is not None
            cov, joint = sol.cov, sol.cov_joint
        elif cfg.use_observations and cfg.pgo_enabled:  # the PGO skipped: a Kalman update
            T, joint_k = self._kalman(fe, joint if joint is not None else block_diagonal(cov))
            if joint is not None:
                joint = joint_k
            else:
                cov = diagonal_blocks(joint_k)
        elif cfg.use_observations:
            m = fe.match.matched
            T[m, :3, 3] = fe.match.position[m]
            cov[m, 3:, :] = 0.0
            cov[m, :, 3:] = 0.0
            cov[m, 3:, 3:] = fe.match.variance[m, None, None] * np.eye(3)
            joint = None if joint is None else block_diagonal(cov)  # matches replace priors
        out = self._keep(T, cov, joint, fe.match)
        self.gain = np.clip(self.var_t / np.maximum(fe.var_t, MIN_VAR_M2), 0.0, 1.0)
        return out

    def fall_back(self, fe: FrontEnd) -> FrameEstimate:
        """End the frame of ``fe`` with its propagated prior alone, as if nothing had been
        measured (what an agent does when the frame's PGO or update failed)."""
        self._front = None
        self.gain = np.ones(self.others.size)
        return self._keep(fe.T_prior.copy(), fe.cov.copy(), fe.cov_joint, fe.match)

    def amend(self, drones: Sequence[int], corrections: np.ndarray, weights: np.ndarray) -> None:
        """Right-multiply each neighbour ``drones[k]``'s pose by ``weights[k]`` of
        ``corrections[k]`` ((K, 4, 4); its rotation vector and translation scaled), in
        that order: a change of the neighbour's own motion since the state's frame was
        propagated (a late odometry increment replacing the one held for it:
        :class:`agents.neighbours.Amendment`). One batch for all of a frame's amendments
        (a rotation's log and exp cost about 0.1 ms each, one at a time).

        ``weights`` (K,): the part of the error the updates since have not removed; for a
        Kalman update, the error after it is (I - K H) times the error before, and for
        an isotropic variance that factor is the ratio of the variances after and before
        (:attr:`gain`), so the weight of a correction k frames old is the product of the
        k + 1 ratios since. The covariance is kept: the held increment's extra noise stays
        as a margin."""
        C = np.asarray(corrections, dtype=float).reshape(-1, 4, 4)
        w = np.asarray(weights, dtype=float).reshape(-1)
        scaled = w != 1.0
        if scaled.any():
            C = C.copy()
            ws = w[scaled, None]
            C[scaled] = pose_from_rotvec(ws * rotvec_of(C[scaled]), ws * C[scaled, :3, 3])
        for drone, Ck in zip(drones, C, strict=True):
            v = self._variable(int(drone))
            if v is not None:
                self.T[v] = self.T[v] @ Ck

    def finite(self) -> bool:
        """Whether the state (poses and covariances) holds only finite numbers."""
        ok = bool(np.isfinite(self.T).all() and np.isfinite(self.cov).all())
        return ok and (self.cov_joint is None or bool(np.isfinite(self.cov_joint).all()))

    def _keep(
        self, T: np.ndarray, cov: np.ndarray, joint: np.ndarray | None, match: MatchResult
    ) -> FrameEstimate:
        """Make the frame's poses (P, 4, 4) and covariances (blocks or joint) the state."""
        self.T = T
        if joint is not None:
            self.cov_joint = bound_joint_covariance(0.5 * (joint + joint.T), _LO, _HI)
            self.cov = diagonal_blocks(self.cov_joint)
        else:
            self.cov = bound_covariance(0.5 * (cov + np.swapaxes(cov, 1, 2)), _LO, _HI)
        return self.estimate(match)

    def _kalman(self, fe: FrontEnd, joint: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The frame's own matches and ranges fused with ``joint`` (6P, 6P), the PGO's
        factors and variances (:func:`estimator.kalman.kalman_update`)."""
        cfg = self.config
        delta = cfg.pgo.huber_delta if cfg.pgo.robust else np.inf
        return kalman_update(fe.T_prior, joint, *self._own_factors(fe), huber_delta=delta)

    def step(self, inp: FrameInput, shares: tuple[Share, ...] = ()) -> FrameEstimate:
        """:meth:`predict` then :meth:`update` (shares must be of this frame)."""
        self.predict(inp)
        return self.update(shares)

    def _own_factors(self, fe: FrontEnd) -> tuple[DetectionFactors, RangeFactors]:
        """The frame's matched detections and own UWB ranges as factors."""
        cfg, match, ranges = self.config, fe.match, fe.ranges_m
        m = np.flatnonzero(match.matched)
        r = np.flatnonzero(np.isfinite(ranges)) if cfg.use_ranges else np.zeros(0, np.int64)
        return (
            DetectionFactors(
                idx=m,
                t=match.position[m],
                var=np.maximum(match.variance[m] * cfg.observation_var_scale, MIN_VAR_M2),
            ),
            RangeFactors(idx=r, d=ranges[r], var=np.full(r.size, _uwb_var(cfg))),
        )

    def _graph(
        self,
        fe: FrontEnd,
        shares: ShareFactors | None = None,
        pairs: PairRangeFactors | None = None,
    ) -> PoseGraph:
        """The frame's pose graph: the priors, then detections, ranges, shares and pair
        ranges (that order: the residual rows' order), and the ego variable."""
        cfg = self.config
        blocks = (*self._own_factors(fe), shares, pairs)
        return PoseGraph(
            prior_R=fe.T_prior[:, :3, :3],
            prior_t=fe.T_prior[:, :3, 3],
            prior_var_t=fe.var_t,
            prior_var_r=np.trace(fe.cov[:, :3, :3], axis1=1, axis2=2) / 3.0,
            factors=tuple(b for b in blocks if b is not None),
            prior_sqrt_info=sqrt_information(_inflate(fe.cov, cfg.prior_inflation))
            if fe.cov_joint is None
            else None,
            prior_cov_joint=None
            if fe.cov_joint is None
            else _inflate(fe.cov_joint, cfg.prior_inflation),
            ego_sigma=np.array([cfg.noise.rot_sigma_rad] * 3 + [cfg.noise.trans_sigma_m] * 3)
            if self._ego_on
            else None,
        )

    def slot(self, drone: int) -> int | None:
        """The index of neighbour ``drone`` in the state's (P, ...) arrays; None for the
        observer itself or an unknown id."""
        return self._variable(drone)

    def _variable(self, drone: int) -> int | None:
        """The variable index of a neighbour's drone id; None for us or an unknown id."""
        d = int(drone)
        v = int(self._slot[d]) if 0 <= d < self._slot.size else -1
        return v if v >= 0 else None

    def _targets(self, sh: Share) -> tuple[int, np.ndarray, np.ndarray] | None:
        """The sender's variable, the share's target ids (K,) and which of them are other
        drones of the swarm (K,) bool; None if the sender is us or unknown."""
        s = self._variable(sh.src)
        if s is None:
            return None
        ids = np.asarray(sh.ids, dtype=np.int64).reshape(-1)
        ok = (ids != sh.src) & (ids >= 0) & (ids < self.config.n_drones)
        ok[ok] = self._slot[ids[ok]] != UNTRACKED  # of the observer and its neighbourhood
        return s, ids, ok

    def _pair_factors(self, shares: tuple[Share, ...]) -> PairRangeFactors | None:
        """Neighbours' own UWB ranges as pair-range factors; None if there are none."""
        src_l, dst_l, d_l = [], [], []
        for sh in shares:
            found = self._targets(sh)
            if found is None or sh.ranges_m is None:
                continue
            s, ids, ok = found
            d = np.asarray(sh.ranges_m, dtype=float).reshape(-1)
            if d.size != ids.size:
                continue
            ok &= np.isfinite(d) & (d > 0)
            src_l.append(np.full(int(ok.sum()), s))
            dst_l.append(self._slot[ids[ok]])
            d_l.append(d[ok])
        if not src_l or sum(a.size for a in src_l) == 0:
            return None
        d_all = np.concatenate(d_l)
        var = np.full(d_all.size, _uwb_var(self.config))
        return PairRangeFactors(np.concatenate(src_l), np.concatenate(dst_l), d_all, var)

    def _share_factors(self, shares: tuple[Share, ...]) -> ShareFactors:
        """Neighbours' observed same-frame positions as share factors (maybe none)."""
        cfg = self.config
        src_l, dst_l, t_l, var_l = [], [], [], []
        for sh in shares:
            found = self._targets(sh)
            if found is None or found[1].size == 0:
                continue
            s, ids, ok = found
            ok &= np.asarray(sh.observed, dtype=bool).reshape(-1)
            if not ok.any():
                continue
            src_l.append(np.full(int(ok.sum()), s))
            dst_l.append(self._slot[ids[ok]])
            t_l.append(np.asarray(sh.t, dtype=float).reshape(-1, 3)[ok])
            var_l.append(np.asarray(sh.var, dtype=float).reshape(-1)[ok] * cfg.share_inflation)
        if not src_l:
            e = np.zeros(0, dtype=np.int64)
            return ShareFactors(e, e, np.zeros((0, 3)), np.zeros(0))
        var = np.maximum(np.concatenate(var_l), MIN_VAR_M2)
        return ShareFactors(
            src=np.concatenate(src_l),
            dst=np.concatenate(dst_l),
            t=np.concatenate(t_l),
            var=np.maximum(var * cfg.observation_var_scale, MIN_VAR_M2),
        )


def solve(graph: PoseGraph, config: PgoConfig) -> SolveResult:
    """:func:`estimator.pgo.solver.solve`, imported on first use (scipy.optimize takes about
    0.25 s to import; an agent loads it before it declares itself ready)."""
    from estimator.pgo.solver import solve as solve_graph

    return solve_graph(graph, config)


def _uwb_var(cfg: EstimatorConfig) -> float:
    """The UWB range variance the PGO and the Kalman update assume [m^2]."""
    return max(cfg.uwb_sigma_m**2, MIN_VAR_M2)


def _inflate(cov: np.ndarray, factor: float) -> np.ndarray:
    """Scale the position rows and columns (with their correlations) by sqrt(factor):
    of (P, 6, 6) blocks, or of a joint (6P, 6P) covariance."""
    s = np.array([1.0, 1.0, 1.0] + [np.sqrt(factor)] * 3)
    if cov.ndim == 2:
        s = np.tile(s, cov.shape[0] // 6)
    out: np.ndarray = cov * s[:, None] * s[None, :]
    return out


def _no_match(T: np.ndarray) -> MatchResult:
    p = T.shape[0]
    return MatchResult(
        assignment=np.full(p, -1, dtype=np.int64),
        position=T[:, :3, 3].copy(),
        variance=np.full(p, 10.0),
        score=np.zeros(p),
    )
