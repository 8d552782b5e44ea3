"""The pose graph of one reference drone, the solver settings and the result (no scipy).

Kept apart from :mod:`estimator.pgo.solver` so that the estimator can be built without
importing scipy.optimize (about 0.25 s); the solver module is loaded on first use (an agent
loads it before it declares itself ready, see ``agents.agent.join``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

ROBUST_METHODS = ("trf", "dogbox")
SOLVERS = ("preconditioned", "exact")


def _f(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    return np.asarray(a, dtype=float).reshape(shape)


def _i(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.int64).reshape(-1)


@dataclass(frozen=True)
class PoseGraph:
    """Factor graph of one reference drone k over its P neighbours.

    prior_R: (P, 3, 3) prior rotations R_k_j.
    prior_t: (P, 3) prior positions t_k_j [m; k's body frame].
    prior_var_t: (P,) isotropic prior position variance [m^2].
    prior_var_r: (P,) isotropic prior rotation variance [rad^2].
    obs_idx: (M,) variable index of each detection (mutual-state) measurement.
    obs_t: (M, 3) measured t_k_j [m; k's body frame].
    obs_var: (M,) isotropic detection variance [m^2].
    range_idx: (K,) variable index of each UWB range.
    range_m: (K,) measured range from k [m].
    range_var: (K,) range variance [m^2].
    share_src: (S,) variable index of the sharing neighbour i.
    share_dst: (S,) variable index of target j, or -1 for the reference drone k.
    share_t: (S, 3) neighbour i's estimate of t_i_j [m; neighbour i's body frame].
    share_var: (S,) isotropic variance of share_t [m^2].
    prior_sqrt_info: (P, 6, 6) optional full prior: residual W_j [phi_j, t_j - t_prior_j]
        with W_j^T W_j = inv(cov_j) over [phi (rad), t (m)]; replaces the isotropic
        variances (its cross-covariance couples rotation and position).
    ego_sigma: (6,) optional [rad x 3, m x 3] std of the reference drone's own odometry
        error this frame. It adds one 6-DoF variable e = [d, eps], shared by every prior:
        the priors move as T_prior(e) = Exp(-e) T_prior (to first order), so a detection of
        one neighbour also corrects the others (their priors share the reference's
        odometry error). Needs prior_sqrt_info.
    prior_cov_joint: (6P, 6P) optional joint prior covariance of all the variables'
        [phi (rad), t (m)] errors, which keeps the correlations between neighbours (see
        :func:`estimator.propagation.propagate_joint_covariance`): the prior residual is
        W d with d the stacked [phi_j, t_j - t_prior_j] and W^T W its inverse. Replaces
        prior_sqrt_info's blocks.
    pair_src: (Q,) variable index of a neighbour that measured a UWB range; pair_dst: (Q,)
        the ranged drone's variable index or -1 for the reference; pair_m: (Q,) range [m];
        pair_var: (Q,) its variance [m^2]. Optional (None = none).
    """

    prior_R: np.ndarray
    prior_t: np.ndarray
    prior_var_t: np.ndarray
    prior_var_r: np.ndarray
    obs_idx: np.ndarray
    obs_t: np.ndarray
    obs_var: np.ndarray
    range_idx: np.ndarray
    range_m: np.ndarray
    range_var: np.ndarray
    share_src: np.ndarray
    share_dst: np.ndarray
    share_t: np.ndarray
    share_var: np.ndarray
    prior_sqrt_info: np.ndarray | None = None
    ego_sigma: np.ndarray | None = None
    prior_cov_joint: np.ndarray | None = None
    pair_src: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pair_dst: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    pair_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    pair_var: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        p = np.asarray(self.prior_t).reshape(-1, 3).shape[0]
        m, k, s = (_i(a).size for a in (self.obs_idx, self.range_idx, self.share_src))
        fields = {
            "prior_R": _f(self.prior_R, (p, 3, 3)),
            "prior_t": _f(self.prior_t, (p, 3)),
            "prior_var_t": _f(self.prior_var_t, (p,)),
            "prior_var_r": _f(self.prior_var_r, (p,)),
            "obs_idx": _i(self.obs_idx),
            "obs_t": _f(self.obs_t, (m, 3)),
            "obs_var": _f(self.obs_var, (m,)),
            "range_idx": _i(self.range_idx),
            "range_m": _f(self.range_m, (k,)),
            "range_var": _f(self.range_var, (k,)),
            "share_src": _i(self.share_src),
            "share_dst": _f(self.share_dst, (s,)).astype(np.int64),
            "share_t": _f(self.share_t, (s, 3)),
            "share_var": _f(self.share_var, (s,)),
            "prior_sqrt_info": None
            if self.prior_sqrt_info is None
            else _f(self.prior_sqrt_info, (p, 6, 6)),
            "ego_sigma": None if self.ego_sigma is None else _f(self.ego_sigma, (6,)),
            "prior_cov_joint": None
            if self.prior_cov_joint is None
            else _f(self.prior_cov_joint, (6 * p, 6 * p)),
        }
        q = _i(self.pair_src).size
        fields["pair_src"] = _i(self.pair_src)
        fields["pair_dst"] = _i(self.pair_dst)
        fields["pair_m"] = _f(self.pair_m, (q,))
        fields["pair_var"] = _f(self.pair_var, (q,))
        for name, value in fields.items():
            object.__setattr__(self, name, value)
        idx = np.concatenate([self.obs_idx, self.range_idx, self.share_src])
        if idx.size and (idx.min() < 0 or idx.max() >= p):
            raise ValueError(f"factor variable index out of range [0, {p})")
        if s and (self.share_dst.min() < -1 or self.share_dst.max() >= p):
            raise ValueError(f"share_dst out of range [-1, {p})")
        if np.any(self.share_src == self.share_dst):
            raise ValueError("share_src and share_dst must differ")
        pidx = np.concatenate([self.pair_src, self.pair_dst[self.pair_dst >= 0]])
        if pidx.size and (pidx.min() < 0 or pidx.max() >= p or self.pair_dst.size != q):
            raise ValueError(f"pair range variable index out of range [0, {p})")
        no_prior = self.prior_sqrt_info is None and self.prior_cov_joint is None
        if self.ego_sigma is not None and no_prior:
            raise ValueError("ego_sigma needs prior_sqrt_info or prior_cov_joint")

    @property
    def n_vars(self) -> int:
        return int(self.prior_t.shape[0])

    @classmethod
    def from_priors(
        cls,
        prior_R: np.ndarray,
        prior_t: np.ndarray,
        prior_var_t: np.ndarray,
        prior_var_r: np.ndarray,
    ) -> PoseGraph:
        """Graph with priors only (arguments as the fields of the same name)."""
        e = np.zeros(0, dtype=np.int64)
        z, z3 = np.zeros(0), np.zeros((0, 3))
        return cls(prior_R, prior_t, prior_var_t, prior_var_r, e, z3, z, e, z, z, e, e, z3, z)


@dataclass(frozen=True)
class PgoConfig:
    """huber_delta: Huber threshold [sigmas] on non-prior residuals; inf/<=0 disables it.

    huber_curvature: the fraction of Huber's second derivative in scipy's step model, in
    [0, 1) (0: IRLS steps; see :func:`estimator.pgo.solver.masked_huber`). 0.9 measured
    (docs/performance.md): fewer evaluations and a solution closer to the converged one
    than 0 on 4-32 drone graphs, e.g. at 32 drones 5.9 evaluations instead of 8.9, within
    0.32 instead of 1.37 posterior sigmas.

    method: scipy's "trf", "dogbox" or "lm" (no robust loss). solver: "preconditioned"
    (whitened coordinates, LSMR trust-region steps for trf/dogbox) or "exact" (the SVD
    trust-region solver in the original coordinates); see the module docstring.

    warm_steps: robust Gauss-Newton steps taken before least_squares ("preconditioned"
    only), each kept if it lowers the cost: the first from the whitening (one product),
    the others in scipy's step model of the loss. 0 starts least_squares at x0. Measured
    on 16-drone graphs (docs/performance.md): 3 takes scipy from 4.65 to 2.93
    evaluations, 6.0 -> 4.9 ms a solve, equally close to the converged minimum.
    """

    huber_delta: float = 2.0
    huber_curvature: float = 0.9
    max_nfev: int = 20
    method: str = "trf"
    tol: float = 1e-8  # scipy's ftol = xtol = gtol
    solver: str = "preconditioned"
    warm_steps: int = 3

    @property
    def robust(self) -> bool:
        """Whether the Huber loss is on (a finite, positive ``huber_delta``)."""
        return bool(np.isfinite(self.huber_delta) and self.huber_delta > 0)

    def __post_init__(self) -> None:
        if not 0.0 <= self.huber_curvature < 1.0:
            raise ValueError(f"huber_curvature {self.huber_curvature} outside [0, 1)")
        if self.warm_steps < 0:
            raise ValueError(f"warm_steps {self.warm_steps} must be >= 0")
        if self.solver not in SOLVERS:
            raise ValueError(f"solver {self.solver!r} is not one of {SOLVERS}")


@dataclass(frozen=True)
class SolveResult:
    """Optimized poses of the P neighbours in the reference body frame.

    R: (P, 3, 3) rotations R_k_j.
    t: (P, 3) positions t_k_j [m; k's body frame].
    var_t: (P,) posterior isotropic position variance, trace of the 3x3 block / 3 [m^2].
    var_r: (P,) posterior isotropic rotation variance, same definition [rad^2].
    cost: final robust cost 0.5 * sum(rho(r^2)) [-]; nfev: evaluations; success: scipy status.
    """

    R: np.ndarray
    t: np.ndarray
    var_t: np.ndarray
    var_r: np.ndarray
    cost: float
    nfev: int
    success: bool
    cov: np.ndarray | None = None  # (P, 6, 6) posterior blocks over [phi (rad), t (m)]
    cov_joint: np.ndarray | None = None  # (6P, 6P) the joint posterior, blocks as cov
