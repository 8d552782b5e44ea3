"""What one frame of one drone's estimator takes and gives (plain data, no math).

:class:`FrameInput` (own and neighbours' increments, ranges, bearings) goes into
:meth:`estimator.local.LocalEstimator.predict`, which returns the :class:`FrontEnd`
(propagated priors and matches, what the agent shares); the neighbours' front ends come
back as :class:`Share` objects into :meth:`~estimator.local.LocalEstimator.update`, which
returns the :class:`FrameEstimate`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.matching.base import MatchResult


@dataclass(frozen=True)
class Share:
    """Neighbour ``src``'s front-end output of the same frame.

    ids: (K,) targets. t: (K, 3) t_src_j [m; src's body frame]. var: (K,) [m^2].
    observed: (K,) bool, src matched the target to a detection; only those become factors.
    ranges_m: (K,) src's own UWB range to each target [m], nan = none; these become
    rotation-free pair-range factors ||t_i_j - t_i_src|| = d.
    """

    src: int
    ids: np.ndarray
    t: np.ndarray
    var: np.ndarray
    observed: np.ndarray
    ranges_m: np.ndarray | None = None


@dataclass(frozen=True)
class FrameInput:
    """One frame for observer i (N drones).

    dT_self: (4, 4) own increment. dT_others: (N, 4, 4) neighbours' increments (row i
    ignored). fresh: (N,) bool, False where a neighbour's increment was lost (held).
    ranges_m: (N,) UWB ranges [m], nan = none. bearings: (D, 3) detections [observer frame].
    """

    dT_self: np.ndarray
    dT_others: np.ndarray
    fresh: np.ndarray
    ranges_m: np.ndarray
    bearings: np.ndarray


@dataclass(frozen=True)
class FrontEnd:
    """Propagated priors and matcher output over the P = N - 1 neighbours.

    ids: (P,). T_prior: (P, 4, 4). cov: (P, 6, 6) prior covariance over [phi (rad), t (m)].
    ranges_m: (P,) [m]. match: MatchResult. cov_joint: (6P, 6P) the joint prior covariance
    (its diagonal blocks are cov), with ``joint_prior``.
    """

    ids: np.ndarray
    T_prior: np.ndarray
    cov: np.ndarray
    ranges_m: np.ndarray
    match: MatchResult
    cov_joint: np.ndarray | None = None

    @property
    def var_t(self) -> np.ndarray:
        """(P,) isotropic prior position variance, trace / 3 [m^2]."""
        return np.trace(self.cov[:, 3:, 3:], axis1=1, axis2=2) / 3.0

    @property
    def t_i_j(self) -> np.ndarray:
        """(P, 3) front-end position: matched detection, else the prior [m]."""
        return np.where(self.match.matched[:, None], self.match.position, self.T_prior[:, :3, 3])

    @property
    def var(self) -> np.ndarray:
        """(P,) variance of :attr:`t_i_j` [m^2]."""
        return np.where(self.match.matched, self.match.variance, self.var_t)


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


__all__ = ["FrameEstimate", "FrameInput", "FrontEnd", "Share"]
