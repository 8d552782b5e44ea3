"""The pose graph of one reference drone, the solver settings and the result (no scipy).

Kept apart from :mod:`estimator.pgo.solver` so that the estimator can be built without
importing scipy.optimize (about 0.25 s); the solver module is loaded on first use (an agent
loads it before it declares itself ready, see ``agents.agent.join``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimator.pgo.block import FactorBlock, as_float

ROBUST_METHODS = ("trf", "dogbox")
SOLVERS = ("preconditioned", "exact", "gauss-newton")


@dataclass(frozen=True)
class PoseGraph:
    """Factor graph of one reference drone k over its P neighbours.

    prior_R: (P, 3, 3) prior rotations R_k_j.
    prior_t: (P, 3) prior positions t_k_j [m; k's body frame].
    prior_var_t: (P,) isotropic prior position variance [m^2].
    prior_var_r: (P,) isotropic prior rotation variance [rad^2].
    factors: the measurement factor blocks (:class:`estimator.pgo.block.FactorBlock`, e.g.
        the kinds of :mod:`estimator.pgo.factors`), in the order of their residual rows.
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

    The residual rows: the priors (6P), each block's (N dim), the ego variable's (6).
    """

    prior_R: np.ndarray
    prior_t: np.ndarray
    prior_var_t: np.ndarray
    prior_var_r: np.ndarray
    factors: tuple[FactorBlock, ...] = ()
    prior_sqrt_info: np.ndarray | None = None
    ego_sigma: np.ndarray | None = None
    prior_cov_joint: np.ndarray | None = None

    def __post_init__(self) -> None:
        p = np.asarray(self.prior_t).reshape(-1, 3).shape[0]
        fields = {
            "prior_R": as_float(self.prior_R, (p, 3, 3)),
            "prior_t": as_float(self.prior_t, (p, 3)),
            "prior_var_t": as_float(self.prior_var_t, (p,)),
            "prior_var_r": as_float(self.prior_var_r, (p,)),
            "factors": tuple(self.factors),
            "prior_sqrt_info": None
            if self.prior_sqrt_info is None
            else as_float(self.prior_sqrt_info, (p, 6, 6)),
            "ego_sigma": None if self.ego_sigma is None else as_float(self.ego_sigma, (6,)),
            "prior_cov_joint": None
            if self.prior_cov_joint is None
            else as_float(self.prior_cov_joint, (6 * p, 6 * p)),
        }
        for name, value in fields.items():
            object.__setattr__(self, name, value)
        for block in self.factors:
            _check_variables(block, p)
        no_prior = self.prior_sqrt_info is None and self.prior_cov_joint is None
        if self.ego_sigma is not None and no_prior:
            raise ValueError("ego_sigma needs prior_sqrt_info or prior_cov_joint")

    @property
    def n_vars(self) -> int:
        return int(self.prior_t.shape[0])

    @property
    def n_x(self) -> int:
        """Unknowns: the P 6-blocks [phi, t], then the ego variable's 6 if there is one."""
        return 6 * self.n_vars + (6 if self.ego_sigma is not None else 0)

    def robust_rows(self) -> np.ndarray:
        """(n_res,) bool, the residual rows the Huber loss may apply to: those of the
        robust kinds' blocks, never the priors' or the ego variable's."""
        rows = [np.zeros(6 * self.n_vars, dtype=bool)]
        rows += [np.full(b.size * b.dim, b.robust) for b in self.factors]
        rows.append(np.zeros(self.n_x - 6 * self.n_vars, dtype=bool))
        return np.concatenate(rows)

    def with_factors(self, *blocks: FactorBlock) -> PoseGraph:
        """This graph with ``blocks`` appended to its factors."""
        return dataclasses.replace(self, factors=self.factors + blocks)


def _check_variables(block: FactorBlock, p: int) -> None:
    """Every slot's indices in [0, p), or [-1, p) where the slot allows the reference
    drone, one per factor; a factor's variables differ."""
    name, var = type(block).__name__, block.variables
    for slot, (idx, ref) in enumerate(zip(var, block.reference, strict=True)):
        lo = -1 if ref else 0
        if idx.size != block.size or (idx.size and (idx.min() < lo or idx.max() >= p)):
            raise ValueError(f"{name} variable {slot} index out of range [{lo}, {p})")
    for a in range(len(var)):
        for b in range(a + 1, len(var)):
            if np.any(var[a] == var[b]):
                raise ValueError(f"{name}: a factor's variables {a} and {b} must differ")


@dataclass(frozen=True)
class PgoConfig:
    """huber_delta: Huber threshold [sigmas] on non-prior residuals; inf/<=0 disables it.

    huber_curvature: the fraction of Huber's second derivative in scipy's step model, in
    [0, 1) (0: IRLS steps; see :func:`estimator.pgo.robust.masked_huber`). 0.9 measured
    (docs/performance.md): fewer evaluations and a solution closer to the converged one
    than 0 on 4-32 drone graphs, e.g. at 32 drones 5.9 evaluations instead of 8.9, within
    0.32 instead of 1.37 posterior sigmas.

    method: scipy's "trf", "dogbox" or "lm" (no robust loss; not used by "gauss-newton").
    solver: "preconditioned" (whitened coordinates, LSMR trust-region steps for
    trf/dogbox), "exact" (the SVD trust-region solver in the original coordinates) or
    "gauss-newton" (robust Gauss-Newton with Levenberg-Marquardt damping, no
    scipy.optimize: :mod:`estimator.pgo.gauss_newton`); see :mod:`estimator.pgo.solver`.

    warm_steps: robust Gauss-Newton steps taken before least_squares ("preconditioned"
    only), each kept if it lowers the cost: the first from the whitening (one product),
    the others in scipy's step model of the loss. 0 starts least_squares at x0. Measured
    on 16-drone graphs (docs/performance.md): 3 takes scipy from 4.65 to 2.93
    evaluations, 6.0 -> 4.9 ms a solve, equally close to the converged minimum.
    "gauss-newton" has a budget of warm_steps + max_nfev evaluations, the first at x0.
    """

    huber_delta: float = 2.0
    huber_curvature: float = 0.9
    max_nfev: int = 20
    method: str = "trf"
    tol: float = 1e-8  # scipy's ftol = xtol = gtol
    solver: str = "gauss-newton"
    warm_steps: int = 3

    @property
    def robust(self) -> bool:
        """Whether the Huber loss is on (a finite, positive ``huber_delta``)."""
        return bool(np.isfinite(self.huber_delta) and self.huber_delta > 0)

    def least_squares_options(
        self, loss: Callable[[np.ndarray], np.ndarray] | None
    ) -> dict[str, Any]:
        """The keyword arguments both solver paths give scipy's least_squares: the method,
        the loss (a callable, or None for "linear"), the evaluation budget and tolerances."""
        tol = self.tol
        return {
            "method": self.method,
            "loss": loss or "linear",
            "max_nfev": self.max_nfev,
            "ftol": tol,
            "xtol": tol,
            "gtol": tol,
        }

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
