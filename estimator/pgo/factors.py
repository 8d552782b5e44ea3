"""Whitened residuals and analytic Jacobians of the relative-pose-graph factors.

All functions are vectorized over factors. Every variable is a neighbour j != k of the
reference drone k, parametrized as x_j = [phi_j (3) [rad], t_j (3) [m]] with
``R_k_j = R0_j @ so3_exp(phi_j)`` (R0_j: fixed linearization rotation, the prior) and
``t_k_j = t_j``. The reference drone k is a fixed node (R = I, t = 0). Residuals are divided
by their standard deviation sigma, so each is in units of sigma.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.geometry import right_jacobian, skew, so3_exp, unit


@dataclass(frozen=True)
class PriorEval:
    """residual: (P, 6) [phi / sigma_r, (t - t_prior) / sigma_t]; jac_diag: (P, 6) dr/dx."""

    residual: np.ndarray
    jac_diag: np.ndarray


@dataclass(frozen=True)
class PointEval:
    """residual: (M, 3) whitened position error; jac_t: (M, 3, 3) dr/dt_j."""

    residual: np.ndarray
    jac_t: np.ndarray


@dataclass(frozen=True)
class RangeEval:
    """residual: (K,) whitened range error; jac_t: (K, 3) dr/dt_j."""

    residual: np.ndarray
    jac_t: np.ndarray


@dataclass(frozen=True)
class ShareEval:
    """residual: (S, 3); jac_phi_i, jac_t_i, jac_t_j: (S, 3, 3) dr/dphi_i, dr/dt_i, dr/dt_j."""

    residual: np.ndarray
    jac_phi_i: np.ndarray
    jac_t_i: np.ndarray
    jac_t_j: np.ndarray


def prior_factor(
    phi: np.ndarray,
    t: np.ndarray,
    t_prior: np.ndarray,
    sigma_r: np.ndarray,
    sigma_t: np.ndarray,
) -> PriorEval:
    """Prior on each variable; R0 is the prior rotation, so the rotation residual is phi.

    phi: (P, 3) rotation increment of neighbour j w.r.t. its prior rotation [rad].
    t: (P, 3) position of neighbour j in the reference body frame [m].
    t_prior: (P, 3) prior position of neighbour j in the reference body frame [m].
    sigma_r: (P,) prior rotation standard deviation [rad].
    sigma_t: (P,) prior position standard deviation [m].
    """
    inv_s = np.concatenate(
        [np.repeat(1.0 / sigma_r[:, None], 3, 1), np.repeat(1.0 / sigma_t[:, None], 3, 1)], 1
    )
    residual = np.concatenate([phi, t - t_prior], axis=1) * inv_s
    return PriorEval(residual=residual, jac_diag=inv_s)


def detection_factor(t: np.ndarray, z: np.ndarray, sigma: np.ndarray) -> PointEval:
    """Own mutual-state measurement of a neighbour position, r = (t_j - z) / sigma.

    t: (M, 3) current position of the observed neighbour [m; reference body frame].
    z: (M, 3) measured position of that neighbour [m; reference body frame].
    sigma: (M,) isotropic measurement standard deviation [m].
    """
    inv_s = 1.0 / sigma
    residual = (t - z) * inv_s[:, None]
    jac_t = np.eye(3)[None] * inv_s[:, None, None]
    return PointEval(residual=residual, jac_t=jac_t)


def range_factor(t: np.ndarray, d: np.ndarray, sigma: np.ndarray) -> RangeEval:
    """UWB range to a neighbour, r = (||t_j|| - d) / sigma.

    t: (K, 3) current position of the ranged neighbour [m; reference body frame].
    d: (K,) measured range [m].
    sigma: (K,) range standard deviation [m].
    """
    inv_s = 1.0 / sigma
    residual = (np.linalg.norm(t, axis=1) - d) * inv_s
    return RangeEval(residual=residual, jac_t=unit(t) * inv_s[:, None])


def share_factor(
    R0_i: np.ndarray,
    phi_i: np.ndarray,
    t_i: np.ndarray,
    t_j: np.ndarray,
    z: np.ndarray,
    sigma: np.ndarray,
) -> ShareEval:
    """Neighbour i's shared estimate of target j, r = (z - R_i^T (t_j - t_i)) / sigma.

    With u = R_i^T (t_j - t_i) and R_i = R0_i Exp(phi_i):
    du/dphi_i = skew(u) Jr(phi_i), du/dt_j = R_i^T, du/dt_i = -R_i^T.

    R0_i: (S, 3, 3) linearization rotation of neighbour i in the reference body frame.
    phi_i: (S, 3) rotation increment of neighbour i [rad].
    t_i: (S, 3) position of neighbour i [m; reference body frame].
    t_j: (S, 3) position of target j [m; reference body frame]; zeros for the reference drone.
    z: (S, 3) neighbour i's estimate of t_i_j [m; neighbour i's body frame].
    sigma: (S,) isotropic standard deviation of z [m].
    """
    R_i = R0_i @ so3_exp(phi_i)
    return share_factor_at(R_i, right_jacobian(phi_i), t_i, t_j, z, sigma)


def share_factor_at(
    R_i: np.ndarray,
    Jr_i: np.ndarray,
    t_i: np.ndarray,
    t_j: np.ndarray,
    z: np.ndarray,
    sigma: np.ndarray,
) -> ShareEval:
    """:func:`share_factor` given R_i = R0_i Exp(phi_i) (S, 3, 3) and Jr(phi_i) (S, 3, 3),
    so a solver computes both once per variable rather than once per share."""
    Rt = np.swapaxes(R_i, 1, 2)
    u = (Rt @ (t_j - t_i)[:, :, None])[:, :, 0]
    inv_s = (1.0 / sigma)[:, None, None]
    residual = (z - u) * inv_s[:, :, 0]
    jac_phi_i = -(skew(u) @ Jr_i) * inv_s
    jac_t_j = -Rt * inv_s
    return ShareEval(residual=residual, jac_phi_i=jac_phi_i, jac_t_i=-jac_t_j, jac_t_j=jac_t_j)


@dataclass(frozen=True)
class PairRangeEval:
    """residual: (Q,); jac_a, jac_b: (Q, 3) dr/dt_a, dr/dt_b."""

    residual: np.ndarray
    jac_a: np.ndarray
    jac_b: np.ndarray


def pair_range_factor(
    t_a: np.ndarray, t_b: np.ndarray, d: np.ndarray, sigma: np.ndarray
) -> PairRangeEval:
    """A neighbour's UWB range between two drones, r = (||t_b - t_a|| - d) / sigma.

    It needs no rotation: the distance is the same in every frame.
    t_a: (Q, 3) position of the ranging neighbour [m; reference body frame].
    t_b: (Q, 3) position of the ranged drone [m; reference body frame] (zeros = reference).
    d: (Q,) measured range [m]. sigma: (Q,) range standard deviation [m].
    """
    inv_s = 1.0 / sigma
    diff = t_b - t_a
    u = unit(diff) * inv_s[:, None]
    return PairRangeEval(residual=(np.linalg.norm(diff, axis=1) - d) * inv_s, jac_a=-u, jac_b=u)
