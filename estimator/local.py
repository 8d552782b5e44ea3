"""One drone's relative localization of its neighbours, one frame at a time.

:class:`LocalEstimator` is pure (no I/O): each :meth:`LocalEstimator.step` takes the frame's
odometry, ranges, anonymous detections and the neighbours' shared estimates and returns
the poses T_i_j of every other drone j in this drone's (i's) body frame.

Per frame: propagate priors with both increments -> match -> pose-graph optimization
(prior, own mutual-state, UWB range and neighbours' shared-estimate factors). With matcher
``none`` (the paper's PVO baseline) there are no inter-robot observations: the result is the
odometry propagation alone. With ``pgo_enabled=False`` (the paper's ablation) the matched
front-end positions replace the priors directly.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from estimator.geometry import make_pose
from estimator.matching.base import Matcher, MatchInput, MatchResult
from estimator.pgo.solve import PgoConfig, PoseGraph, solve
from estimator.propagation import ProcessNoise, propagate_priors, propagate_share

MIN_VAR_M2 = 1e-4  # [m^2] floor of any position variance fed back as a prior
MIN_VAR_RAD2 = 1e-6  # [rad^2] floor of any rotation variance


@dataclass(frozen=True)
class EstimatorConfig:
    """Settings of one agent's estimator (built from the scenario at the edge).

    use_observations: False for matcher ``none`` (no detections, ranges or shares).
    uwb_sigma_m: UWB range std [m]. share_inflation: variance factor on shared estimates.
    """

    n_drones: int
    self_id: int
    noise: ProcessNoise = field(default_factory=ProcessNoise)
    uwb_sigma_m: float = 0.05
    use_observations: bool = True
    pgo_enabled: bool = True
    use_ranges: bool = True
    use_shares: bool = True
    share_inflation: float = 3.0
    prior_inflation: float = 1.0
    pgo: PgoConfig = field(default_factory=PgoConfig)


@dataclass(frozen=True)
class Share:
    """Neighbour ``src``'s estimates at frame t-1 (its PosesMsg).

    ids: (K,) targets. t: (K, 3) t_src_j [m; src's frame at t-1]. var: (K,) [m^2].
    observed: (K,) bool, src matched the target to a detection at t-1. Only observed
    targets become factors: an estimate src merely propagated (or took from us) would feed
    our own past estimates back to us and make the graph overconfident.
    """

    src: int
    ids: np.ndarray
    t: np.ndarray
    var: np.ndarray
    observed: np.ndarray


@dataclass(frozen=True)
class FrameInput:
    """One frame for observer i (N drones).

    dT_self: (4, 4) own increment. dT_others: (N, 4, 4) neighbours' increments (row i
    ignored). fresh: (N,) bool, False where a neighbour's increment was lost (held).
    ranges_m: (N,) UWB ranges [m], nan = none. bearings: (D, 3) detections [observer frame].
    shares: neighbours' estimates from frame t-1.
    """

    dT_self: np.ndarray
    dT_others: np.ndarray
    fresh: np.ndarray
    ranges_m: np.ndarray
    bearings: np.ndarray
    shares: tuple[Share, ...] = ()


@dataclass(frozen=True)
class FrameEstimate:
    """T_i_j: (N, 4, 4) (row i = identity); var_t: (N,) [m^2]; var_r: (N,) [rad^2];
    assignment: (N,) detection index per drone, -1 unmatched/self; score: (N,) [-]."""

    T_i_j: np.ndarray
    var_t: np.ndarray
    var_r: np.ndarray
    assignment: np.ndarray
    score: np.ndarray

    @property
    def t_i_j(self) -> np.ndarray:
        """(N, 3) positions of every drone [m; observer frame]."""
        return self.T_i_j[:, :3, 3]


class LocalEstimator:
    """Observer i's filter over the poses of the N-1 other drones."""

    def __init__(
        self,
        config: EstimatorConfig,
        matcher: Matcher,
        T_i_j: np.ndarray,
        var_t: np.ndarray,
        var_r: np.ndarray,
    ) -> None:
        """T_i_j: (N, 4, 4) initial poses; var_t: (N,) [m^2]; var_r: (N,) [rad^2]."""
        n, i = config.n_drones, config.self_id
        if not 0 <= i < n:
            raise ValueError(f"self_id {i} outside [0, {n})")
        self.config = config
        self.matcher = matcher
        self.others = np.array([j for j in range(n) if j != i], dtype=np.int64)
        self.T = np.asarray(T_i_j, dtype=float).reshape(n, 4, 4)[self.others].copy()
        self.var_t = np.asarray(var_t, dtype=float).reshape(n)[self.others].copy()
        self.var_r = np.asarray(var_r, dtype=float).reshape(n)[self.others].copy()
        self._index = {int(j): k for k, j in enumerate(self.others)}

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

    def step(self, inp: FrameInput) -> FrameEstimate:
        cfg, o = self.config, self.others
        stale = ~np.asarray(inp.fresh, dtype=bool)[o]
        dT_j = np.asarray(inp.dT_others, dtype=float)[o]
        prev_T = self.T
        T = propagate_priors(prev_T, inp.dT_self, dT_j)
        var_t = self.var_t + cfg.noise.relative_var_t(T[:, :3, 3], stale)
        var_r = self.var_r + cfg.noise.relative_var_r(stale)
        if not cfg.use_observations:
            self.T, self.var_t, self.var_r = T, var_t, var_r
            return self.estimate()
        ranges = np.asarray(inp.ranges_m, dtype=float)[o]
        match = self.matcher.match(MatchInput(T[:, :3, 3], o, ranges, inp.bearings))
        if cfg.pgo_enabled:
            shares = self._share_factors(inp, prev_T, dT_j) if cfg.use_shares else None
            lever = np.einsum("pba,pb->pa", dT_j[:, :3, :3], dT_j[:, :3, 3])
            graph = self._graph(T, var_t, var_r, match, ranges, shares)
            graph = replace(graph, prior_lever=lever)
            sol = solve(graph, cfg.pgo)
            T = make_pose(sol.R, sol.t)
            var_t, var_r = sol.var_t, sol.var_r
        else:
            m = match.matched
            T[m, :3, 3] = match.position[m]
            var_t = np.where(m, match.variance, var_t)
        self.T = T
        self.var_t = np.maximum(var_t, MIN_VAR_M2)
        self.var_r = np.maximum(var_r, MIN_VAR_RAD2)
        return self.estimate(match)

    def _graph(
        self,
        T: np.ndarray,
        var_t: np.ndarray,
        var_r: np.ndarray,
        match: MatchResult,
        ranges: np.ndarray,
        shares: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None,
    ) -> PoseGraph:
        cfg = self.config
        m = np.flatnonzero(match.matched)
        r = np.flatnonzero(np.isfinite(ranges)) if cfg.use_ranges else np.zeros(0, np.int64)
        if shares is None:
            e = np.zeros(0, dtype=np.int64)
            shares = (e, e, np.zeros((0, 3)), np.zeros(0))
        return PoseGraph(
            prior_R=T[:, :3, :3],
            prior_t=T[:, :3, 3],
            prior_var_t=var_t * cfg.prior_inflation,
            prior_var_r=var_r,
            obs_idx=m,
            obs_t=match.position[m],
            obs_var=np.maximum(match.variance[m], MIN_VAR_M2),
            range_idx=r,
            range_m=ranges[r],
            range_var=np.full(r.size, max(cfg.uwb_sigma_m**2, MIN_VAR_M2)),
            share_src=shares[0],
            share_dst=shares[1],
            share_t=shares[2],
            share_var=shares[3],
        )

    def _share_factors(
        self, inp: FrameInput, prev_T: np.ndarray, dT_j: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Neighbours' t-1 estimates propagated to t, as (src, dst, t, var) factor arrays.

        prev_T: (P, 4, 4) own estimates at t-1 (to rotate targets' increments into each
        sharer's frame). dT_j: (P, 4, 4) neighbours' increments this frame.
        """
        cfg = self.config
        src_l, dst_l, t_l, var_l = [], [], [], []
        dT_all = np.tile(np.eye(4), (cfg.n_drones, 1, 1))
        dT_all[self.others] = dT_j
        dT_all[cfg.self_id] = inp.dT_self
        R_prev = np.tile(np.eye(3), (cfg.n_drones, 1, 1))
        R_prev[self.others] = prev_T[:, :3, :3]
        for sh in inp.shares:
            s = self._index.get(int(sh.src))
            if s is None:
                continue
            keep = np.array([int(j) != sh.src and 0 <= int(j) < cfg.n_drones for j in sh.ids])
            keep = keep & np.asarray(sh.observed, dtype=bool) if keep.size else keep
            if not keep.any():
                continue
            ids = np.asarray(sh.ids, dtype=np.int64)[keep]
            R_s_j = prev_T[s, :3, :3].T @ R_prev[ids]
            z = propagate_share(np.asarray(sh.t)[keep], R_s_j, dT_all[sh.src], dT_all[ids])
            q = cfg.noise.relative_var_t(z, np.zeros(ids.size, dtype=bool))
            src_l.append(np.full(ids.size, s))
            dst_l.append(np.array([self._index.get(int(j), -1) for j in ids]))
            t_l.append(z)
            var_l.append((np.asarray(sh.var)[keep] + q) * cfg.share_inflation)
        if not src_l:
            e = np.zeros(0, dtype=np.int64)
            return e, e, np.zeros((0, 3)), np.zeros(0)
        return (
            np.concatenate(src_l),
            np.concatenate(dst_l),
            np.concatenate(t_l),
            np.maximum(np.concatenate(var_l), MIN_VAR_M2),
        )
