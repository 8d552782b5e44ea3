"""SO(3) / SE(3) helpers, batched over leading dimensions.

Conventions: rotations are (..., 3, 3) matrices, rotation vectors are axis-angle (..., 3)
[rad], poses are (..., 4, 4) homogeneous matrices. ``T_a_b`` is the pose of frame b
expressed in frame a, so ``p_a = T_a_b @ p_b``.
"""

from __future__ import annotations

import numpy as np

SMALL_ANGLE = 1e-4  # [rad] below this, Taylor expansions are used


def skew(v: np.ndarray) -> np.ndarray:
    """Skew-symmetric cross-product matrix.

    v: (..., 3) vector [any unit, any frame].
    Returns (..., 3, 3) with ``skew(v) @ w == cross(v, w)``.
    """
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    out[..., 0, 1], out[..., 0, 2] = -z, y
    out[..., 1, 0], out[..., 1, 2] = z, -x
    out[..., 2, 0], out[..., 2, 1] = -y, x
    return out


def _angle_coeffs(theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3) with small-angle Taylor fallback.

    theta: (...,) rotation angle [rad], non-negative.
    """
    small = theta < SMALL_ANGLE
    t2 = theta * theta
    if not small.any():  # the common cases first: no where() over the three coefficients
        s = np.sin(theta)
        return s / theta, (1.0 - np.cos(theta)) / t2, (theta - s) / (t2 * theta)
    if small.all():
        return 1.0 - t2 / 6.0, 0.5 - t2 / 24.0, 1.0 / 6.0 - t2 / 120.0
    t = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - t2 / 6.0, np.sin(t) / t)
    b = np.where(small, 0.5 - t2 / 24.0, (1.0 - np.cos(t)) / (t * t))
    c = np.where(small, 1.0 / 6.0 - t2 / 120.0, (t - np.sin(t)) / (t * t * t))
    return a, b, c


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Exponential map (Rodrigues).

    phi: (..., 3) rotation vector [rad].
    Returns (..., 3, 3) rotation matrix.
    """
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    a, b, _ = _angle_coeffs(theta)
    K = skew(phi)
    K2 = K @ K
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * K2


def so3_log(R: np.ndarray) -> np.ndarray:
    """Logarithm map, robust at small angles and near pi.

    Through the unit quaternion (Shepperd's method: the largest of w, x, y, z is taken
    from the diagonal, the others from the off-diagonal terms), then
    phi = 2 atan2(|v|, w) v / |v|. Avoids importing scipy.spatial (0.3 s at agent start).

    R: (..., 3, 3) rotation matrix.
    Returns (..., 3) rotation vector [rad], angle in [0, pi].
    """
    R = np.asarray(R, dtype=float)
    lead = R.shape[:-2]
    m = R.reshape(-1, 3, 3)
    if m.shape[0] == 0:
        return np.zeros(lead + (3,))
    tr = np.trace(m, axis1=1, axis2=2)
    diag = np.stack([tr, m[:, 0, 0], m[:, 1, 1], m[:, 2, 2]], axis=1)
    k = np.argmax(diag, axis=1)
    q = np.empty((m.shape[0], 4))  # w, x, y, z
    r = np.arange(m.shape[0])
    # pivot on whichever of 4w^2, 4x^2, 4y^2, 4z^2 is largest
    big = np.sqrt(np.maximum(1.0 + 2.0 * diag[r, k] - tr, 0.0)) / 2.0
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s01, s02, s12 = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    inv = 1.0 / (4.0 * big)
    cases = [
        np.stack([big, d21 * inv, d02 * inv, d10 * inv], 1),
        np.stack([d21 * inv, big, s01 * inv, s02 * inv], 1),
        np.stack([d02 * inv, s01 * inv, big, s12 * inv], 1),
        np.stack([d10 * inv, s02 * inv, s12 * inv, big], 1),
    ]
    for c in range(4):
        q[k == c] = cases[c][k == c]
    q[q[:, 0] < 0] *= -1.0  # w >= 0: angle in [0, pi]
    v = q[:, 1:]
    n = np.linalg.norm(v, axis=1)
    angle = 2.0 * np.arctan2(n, q[:, 0])
    # angle / n -> 2 / w for small angles (series of 2 atan2(n, w) / n)
    scale = np.where(n > 1e-12, angle / np.maximum(n, 1e-300), 2.0 / q[:, 0])
    out: np.ndarray = (v * scale[:, None]).reshape(lead + (3,))
    return out


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """SO(3) right Jacobian: ``Exp(phi + d) ~= Exp(phi) @ Exp(Jr(phi) @ d)``.

    phi: (..., 3) rotation vector [rad].
    Returns (..., 3, 3).
    """
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    _, b, c = _angle_coeffs(theta)
    K = skew(phi)
    return np.eye(3) - b[..., None, None] * K + c[..., None, None] * (K @ K)


def so3_exp_and_right_jacobian(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`so3_exp` and :func:`right_jacobian` of the same phi (..., 3), sharing the
    angle, its coefficients and skew(phi). Returns two (..., 3, 3)."""
    phi = np.asarray(phi, dtype=float)
    theta = np.linalg.norm(phi, axis=-1)
    a, b, c = _angle_coeffs(theta)
    K = skew(phi)
    K2 = K @ K
    b_ = b[..., None, None]
    R = np.eye(3) + a[..., None, None] * K + b_ * K2
    Jr = np.eye(3) - b_ * K + c[..., None, None] * K2
    return R, Jr


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Homogeneous pose from rotation and translation.

    R: (..., 3, 3) rotation of the child frame in the parent frame.
    t: (..., 3) position of the child origin in the parent frame [m].
    Returns (..., 4, 4).
    """
    R = np.asarray(R, dtype=float)
    t = np.asarray(t, dtype=float)
    lead = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(lead + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def pose_inv(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid pose.

    T: (..., 4, 4) pose T_a_b.
    Returns (..., 4, 4) pose T_b_a.
    """
    T = np.asarray(T, dtype=float)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    t = -(Rt @ T[..., :3, 3, None])[..., 0]
    return make_pose(Rt, t)


def pose_from_rotvec(rotvec: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Pose from a rotation vector and translation.

    rotvec: (..., 3) rotation vector [rad].
    t: (..., 3) translation [m], parent frame.
    Returns (..., 4, 4).
    """
    return make_pose(so3_exp(rotvec), t)


def rotvec_of(T: np.ndarray) -> np.ndarray:
    """Rotation vector of a pose.

    T: (..., 4, 4) pose.
    Returns (..., 3) rotation vector [rad].
    """
    return so3_log(np.asarray(T, dtype=float)[..., :3, :3])


def propagate_relative(T_i_j: np.ndarray, dT_i: np.ndarray, dT_j: np.ndarray) -> np.ndarray:
    """Propagate relative poses with odometry: ``T_i_j(t) = inv(dT_i) @ T_i_j(t-1) @ dT_j``.

    T_i_j: (P, 4, 4) pose of each neighbour j in observer i's body frame at t-1.
    dT_i: (4, 4) observer's motion, pose of its body at t in its body frame at t-1.
    dT_j: (P, 4, 4) each neighbour's motion, pose at t in its own body frame at t-1.
    Returns (P, 4, 4) pose of each neighbour j in observer i's body frame at t.
    """
    return pose_inv(np.asarray(dT_i, dtype=float)) @ np.asarray(T_i_j, dtype=float) @ dT_j


def unit(v: np.ndarray) -> np.ndarray:
    """Normalize vectors along the last axis; zero vectors stay zero.

    v: (..., 3) vector [any unit, any frame].
    Returns (..., 3) unit vectors [-].
    """
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.divide(v, n, out=np.zeros_like(v), where=n > 0)
