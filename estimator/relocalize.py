"""Re-anchoring a drone's whole view after a restart: the heading that best explains its
anonymous detections.

A restarted agent starts from a neighbour's estimates, T_i_j = inv(T_s_i) T_s_j. An error
in the neighbour's view of our orientation rotates every prior about us by the same angle,
often more than Simple Match's gate, so nothing would ever match again. Searching the yaw
that aligns the most prior bearings with detections removes that common rotation.
"""

from __future__ import annotations

import numpy as np

from estimator.geometry import so3_exp, unit

CAP_RAD = float(np.deg2rad(10.0))  # robust cap on a prior's angle to its nearest detection


def best_yaw(t_i_j: np.ndarray, bearings: np.ndarray, span_deg: float = 45.0) -> float:
    """Yaw [rad] about the body z axis that best aligns the priors with detections (sum of
    each prior's angle to its nearest detection, capped at 10 degrees).

    t_i_j: (P, 3) prior positions of the neighbours [m; body frame].
    bearings: (D, 3) detection bearings [-; body frame].
    Returns 0.0 when nothing can be aligned (no priors or no detections).
    """
    if len(t_i_j) == 0 or len(bearings) == 0:
        return 0.0
    yaws = np.deg2rad(np.arange(-span_deg, span_deg + 0.25, 0.5))
    R = so3_exp(np.stack([np.zeros_like(yaws), np.zeros_like(yaws), yaws], axis=1))
    prior = unit(np.asarray(t_i_j, dtype=float))
    b = unit(np.asarray(bearings, dtype=float))
    rotated = np.einsum("yab,pb->ypa", R, prior)  # (Y, P, 3)
    angle = np.arccos(np.clip((rotated @ b.T).max(axis=2), -1.0, 1.0))  # (Y, P) [rad]
    cost = np.minimum(angle, CAP_RAD).sum(axis=1)  # truncated: unseen priors cost the cap
    k = int(np.argmin(cost))
    return float(yaws[k]) if cost[k] < cost[len(yaws) // 2] else 0.0


def align_rotation(
    t_i_j: np.ndarray, bearings: np.ndarray, iterations: int = 3, gate_deg: float = 15.0
) -> np.ndarray:
    """Rotation R (3, 3) with R @ prior directions ~ detection bearings: a yaw search, then
    a few rounds of nearest-detection correspondences and Kabsch (SVD) over all 3 axes.

    t_i_j: (P, 3) prior positions [m; body frame]. bearings: (D, 3) [-; body frame].
    Returns the identity when fewer than two priors can be paired.
    """
    yaw = best_yaw(t_i_j, bearings)
    R = so3_exp(np.array([0.0, 0.0, yaw]))
    if len(t_i_j) == 0 or len(bearings) == 0:
        return R
    prior, b = unit(np.asarray(t_i_j, dtype=float)), unit(np.asarray(bearings, dtype=float))
    gate = np.cos(np.deg2rad(gate_deg))
    for _ in range(iterations):
        cos = (prior @ R.T) @ b.T  # (P, D)
        nearest = cos.argmax(axis=1)
        ok = cos[np.arange(len(prior)), nearest] > gate
        if ok.sum() < 2:
            break
        H = prior[ok].T @ b[nearest[ok]]  # (3, 3): sum of p b^T
        U, _, Vt = np.linalg.svd(H)
        d = np.sign(np.linalg.det(Vt.T @ U.T))
        R = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    return R


def rotate_view_by(T_i_j: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Left-multiply every pose of the view by the rotation R: (N, 4, 4) -> (N, 4, 4)."""
    M = np.eye(4)
    M[:3, :3] = R
    out: np.ndarray = M[None] @ np.asarray(T_i_j, dtype=float)
    return out
