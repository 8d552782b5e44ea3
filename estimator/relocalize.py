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


def best_yaw(t_i_j: np.ndarray, bearings: np.ndarray, span_deg: float = 180.0) -> float:
    """Yaw [rad] about the body z axis that best aligns the priors with detections (sum of
    each detection's angle to its nearest prior, capped at 10 degrees).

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
    # each detection should be explained by some prior; fakes cost the cap at every yaw
    angle = np.arccos(np.clip((rotated @ b.T).max(axis=1), -1.0, 1.0))  # (Y, D) [rad]
    cost = np.minimum(angle, CAP_RAD).sum(axis=1)
    k = int(np.argmin(cost))
    return float(yaws[k]) if cost[k] < cost[len(yaws) // 2] else 0.0


def align_rotation(
    t_i_j: np.ndarray,
    bearings: np.ndarray,
    iterations: int = 3,
    gate_deg: float = 15.0,
    span_deg: float = 180.0,
    min_explained: int = 2,
) -> np.ndarray:
    """Rotation R (3, 3) with R @ prior directions ~ detection bearings: a yaw search, then
    a few rounds of nearest-detection correspondences and Kabsch (SVD) over all 3 axes.

    t_i_j: (P, 3) prior positions [m; body frame]. bearings: (D, 3) [-; body frame].
    Returns the yaw-only rotation when the 3-axis refinement would not explain the
    detections better, and the identity when fewer than ``min_explained`` detections end
    up within 2 degrees of a prior. span_deg: the yaw search range (+-).
    """
    if len(t_i_j) == 0 or len(bearings) == 0:
        return np.eye(3)
    yaw = best_yaw(t_i_j, bearings, span_deg)
    R = so3_exp(np.array([0.0, 0.0, yaw]))
    prior, b = unit(np.asarray(t_i_j, dtype=float)), unit(np.asarray(bearings, dtype=float))
    gate = np.cos(np.deg2rad(gate_deg))
    for _ in range(iterations):
        cos = b @ (prior @ R.T).T  # (D, P)
        nearest = cos.argmax(axis=1)
        ok = cos[np.arange(len(b)), nearest] > gate
        if ok.sum() < 2:
            break
        H = prior[nearest[ok]].T @ b[ok]  # (3, 3): sum of p b^T
        U, _, Vt = np.linalg.svd(H)
        d = np.sign(np.linalg.det(Vt.T @ U.T))
        R_new = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
        if _cost(prior, b, R_new) >= _cost(prior, b, R):
            break
        R = R_new
    if _explained(prior, b, R) < min(min_explained, len(b)):
        return np.eye(3)  # too little evidence (fakes only?): leave the view alone
    return R


def _explained(prior: np.ndarray, b: np.ndarray, R: np.ndarray) -> int:
    """Detections within 2 degrees of a rotated prior."""
    return int(((b @ (prior @ R.T).T).max(axis=1) > np.cos(np.deg2rad(2.0))).sum())


def _cost(prior: np.ndarray, b: np.ndarray, R: np.ndarray) -> float:
    """Sum over detections of the capped angle to the nearest rotated prior [rad]."""
    angle = np.arccos(np.clip((b @ (prior @ R.T).T).max(axis=1), -1.0, 1.0))
    return float(np.minimum(angle, CAP_RAD).sum())


def rotate_view_by(T_i_j: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Left-multiply every pose of the view by the rotation R: (N, 4, 4) -> (N, 4, 4)."""
    M = np.eye(4)
    M[:3, :3] = R
    out: np.ndarray = M[None] @ np.asarray(T_i_j, dtype=float)
    return out


def level(T: np.ndarray) -> np.ndarray:
    """Keep only the yaw of each pose's rotation: (N, 4, 4) -> (N, 4, 4).

    Multirotors in cruise fly nearly level (their IMU knows gravity), so a relative
    rotation is mostly a yaw; a neighbour's stale view of us often has tens of degrees of
    roll and pitch that no drone really has.
    """
    out = np.array(T, dtype=float, copy=True)
    yaw = np.arctan2(out[:, 1, 0], out[:, 0, 0])
    rv = np.zeros((len(out), 3))
    rv[:, 2] = yaw
    out[:, :3, :3] = so3_exp(rv)
    return out
