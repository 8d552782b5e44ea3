"""SO(3) / SE(3) helpers: exp/log, right Jacobian, poses, odometry propagation, unit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from estimator.geometry import (
    make_pose,
    pose_from_rotvec,
    pose_inv,
    propagate_relative,
    right_jacobian,
    rotvec_of,
    skew,
    so3_exp,
    so3_log,
    unit,
)
from tests.helpers import assert_jacobian_close, numeric_jacobian, random_rotations


def _rotvecs(rng: np.random.Generator) -> np.ndarray:
    """(N, 3) rotation vectors: generic angles, tiny angles around the Taylor switch, near pi."""
    axis = rng.normal(size=(60, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angles = np.concatenate(
        [
            rng.uniform(0.0, np.pi - 1e-3, 30),
            [0.0, 1e-12, 1e-9, 1e-6, 5e-5, 0.99e-4, 1.01e-4, 2e-4, 1e-3, 1e-2],
            np.pi - np.logspace(-7, -2, 20),
        ]
    )
    return axis * angles[:, None]


def test_skew_is_cross_product() -> None:
    rng = np.random.default_rng(0)
    v, w = rng.normal(size=(2, 10, 3))
    np.testing.assert_allclose((skew(v) @ w[..., None])[..., 0], np.cross(v, w), atol=1e-12)
    np.testing.assert_allclose(skew(v), -np.swapaxes(skew(v), -1, -2))


def test_exp_matches_scipy_and_is_a_rotation() -> None:
    phi = _rotvecs(np.random.default_rng(1))
    R = so3_exp(phi)
    np.testing.assert_allclose(R, Rotation.from_rotvec(phi).as_matrix(), atol=1e-12)
    np.testing.assert_allclose(
        R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)


def test_exp_log_round_trip() -> None:
    phi = _rotvecs(np.random.default_rng(2))
    back = so3_log(so3_exp(phi))
    # Near pi the rotation vector is only as well conditioned as the matrix is (~1e-8 rad).
    np.testing.assert_allclose(back, phi, atol=1e-7, rtol=0)
    small = np.linalg.norm(phi, axis=1) < 1e-3
    np.testing.assert_allclose(back[small], phi[small], atol=1e-15, rtol=1e-9)


def test_log_exp_round_trip_of_random_rotations() -> None:
    R = random_rotations(np.random.default_rng(3), 50)
    np.testing.assert_allclose(so3_exp(so3_log(R)), R, atol=1e-12)
    assert np.all(np.linalg.norm(so3_log(R), axis=1) <= np.pi + 1e-12)


def test_exp_log_keep_leading_dimensions() -> None:
    phi = np.random.default_rng(4).normal(size=(2, 4, 3))
    assert so3_exp(phi).shape == (2, 4, 3, 3)
    assert so3_log(so3_exp(phi)).shape == (2, 4, 3)
    assert so3_exp(np.zeros(3)).shape == (3, 3)
    assert so3_log(np.eye(3)).shape == (3,)
    assert so3_log(np.zeros((0, 3, 3))).shape == (0, 3)


@pytest.mark.parametrize("angle", [0.0, 1e-7, 0.99e-4, 1.01e-4, 0.3, 1.5, 3.0, np.pi - 1e-3])
def test_right_jacobian_matches_finite_differences(angle: float) -> None:
    rng = np.random.default_rng(5)
    axis = rng.normal(size=3)
    phi = axis / np.linalg.norm(axis) * angle
    R_inv = so3_exp(phi).T

    def local(d: np.ndarray) -> np.ndarray:
        # Exp(phi + d) = Exp(phi) Exp(Jr d)  =>  Log(Exp(phi)^T Exp(phi + d)) ~= Jr d
        return so3_log(R_inv @ so3_exp(phi + d))

    assert_jacobian_close(right_jacobian(phi), numeric_jacobian(local, np.zeros(3)))


def test_right_jacobian_batched_and_identity_at_zero() -> None:
    phi = np.random.default_rng(6).normal(size=(5, 3))
    J = right_jacobian(phi)
    assert J.shape == (5, 3, 3)
    for k in range(5):
        np.testing.assert_allclose(J[k], right_jacobian(phi[k]))
    np.testing.assert_allclose(right_jacobian(np.zeros(3)), np.eye(3))


def test_pose_inv_and_make_pose() -> None:
    rng = np.random.default_rng(7)
    R = random_rotations(rng, 8)
    t = rng.normal(size=(8, 3))
    T = make_pose(R, t)
    assert T.shape == (8, 4, 4)
    np.testing.assert_allclose(T[:, 3], np.broadcast_to([0, 0, 0, 1.0], (8, 4)))
    eye = np.broadcast_to(np.eye(4), T.shape)
    np.testing.assert_allclose(T @ pose_inv(T), eye, atol=1e-12)
    np.testing.assert_allclose(pose_inv(T) @ T, eye, atol=1e-12)
    np.testing.assert_allclose(pose_inv(T), np.linalg.inv(T), atol=1e-12)
    np.testing.assert_allclose(pose_inv(pose_inv(T)), T, atol=1e-12)
    # p_b = T_b_a p_a for a point given in frame a
    p_b = rng.normal(size=3)
    p_a = R[0] @ p_b + t[0]
    np.testing.assert_allclose((pose_inv(T[0]) @ np.append(p_a, 1.0))[:3], p_b, atol=1e-12)


def test_pose_from_rotvec_and_rotvec_of() -> None:
    rng = np.random.default_rng(8)
    rv = rng.normal(size=(6, 3))
    rv *= (rng.uniform(0.0, 3.0, 6) / np.linalg.norm(rv, axis=1))[:, None]
    t = rng.normal(size=(6, 3))
    T = pose_from_rotvec(rv, t)
    np.testing.assert_allclose(T[:, :3, :3], so3_exp(rv))
    np.testing.assert_allclose(T[:, :3, 3], t)
    np.testing.assert_allclose(rotvec_of(T), rv, atol=1e-12)


def test_propagate_relative_matches_world_frame() -> None:
    rng = np.random.default_rng(9)
    n = 5

    def random_poses(m: int, rot: float, trans: float) -> np.ndarray:
        return make_pose(random_rotations(rng, m, rot), rng.normal(scale=trans, size=(m, 3)))

    T_W_prev = random_poses(n, np.pi, 10.0)
    dT = random_poses(n, 0.3, 0.5)
    T_W_now = T_W_prev @ dT  # T_W(t) = T_W(t-1) dT
    i, js = 0, np.arange(1, n)
    T_i_j_prev = pose_inv(T_W_prev[i]) @ T_W_prev[js]
    expected = pose_inv(T_W_now[i]) @ T_W_now[js]
    got = propagate_relative(T_i_j_prev, dT[i], dT[js])
    assert got.shape == (n - 1, 4, 4)
    np.testing.assert_allclose(got, expected, atol=1e-10)


def test_propagate_relative_identity_motion_is_a_no_op() -> None:
    rng = np.random.default_rng(10)
    T = make_pose(random_rotations(rng, 3), rng.normal(size=(3, 3)))
    eye = np.broadcast_to(np.eye(4), (3, 4, 4))
    np.testing.assert_allclose(propagate_relative(T, np.eye(4), eye), T, atol=1e-12)
    assert propagate_relative(np.zeros((0, 4, 4)), np.eye(4), np.zeros((0, 4, 4))).shape == (
        0,
        4,
        4,
    )


def test_unit() -> None:
    rng = np.random.default_rng(11)
    v = rng.normal(size=(4, 6, 3))
    u = unit(v)
    np.testing.assert_allclose(np.linalg.norm(u, axis=-1), 1.0)
    np.testing.assert_allclose(u * np.linalg.norm(v, axis=-1, keepdims=True), v)


def test_unit_of_zero_vector_is_zero_without_warnings() -> None:
    with np.errstate(all="raise"):
        np.testing.assert_array_equal(unit(np.zeros(3)), np.zeros(3))
        out = unit(np.array([[0.0, 0.0, 0.0], [0.0, 3.0, 4.0]]))
    np.testing.assert_allclose(out, [[0, 0, 0], [0, 0.6, 0.8]])
    assert unit(np.zeros((0, 3))).shape == (0, 3)


def test_so3_log_equals_scipy_everywhere_including_near_pi() -> None:
    rng = np.random.default_rng(7)
    axis = rng.normal(size=(2000, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.concatenate([rng.uniform(0, np.pi, 1900), np.pi - rng.uniform(0, 1e-6, 100)])
    phi = np.concatenate([axis * angle[:, None], [[0, 0, 0], [1e-10, 0, 0], [np.pi, 0, 0]]])
    R = so3_exp(phi)
    ours = so3_log(R)
    np.testing.assert_allclose(so3_exp(ours), R, atol=1e-12)
    ref = Rotation.from_matrix(R).as_rotvec()
    same = np.linalg.norm(ours - ref, axis=1) < 1e-9
    flipped = np.linalg.norm(ours + ref, axis=1) < 1e-9  # at pi, phi and -phi are one rotation
    assert np.all(same | (flipped & (np.linalg.norm(ref, axis=1) > np.pi - 1e-5)))
