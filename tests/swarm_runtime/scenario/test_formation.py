"""Formation and path: shapes, geometry of the ring, heading and wobble, determinism."""

from __future__ import annotations

import numpy as np

from swarm_runtime.scenario import Scenario
from swarm_runtime.scenario.formation import (
    centre_path_w,
    drone_poses_w,
    formation_poses_w,
    frame_times_s,
    rotation_ypr,
    takeoff_poses,
)


def _scenario(**formation: object) -> Scenario:
    return Scenario.model_validate({"formation": {"drones": 6, **formation}, "duration_s": 10})


def test_poses_are_rigid_transforms() -> None:
    poses = drone_poses_w(_scenario(), 3.7)
    assert poses.shape == (6, 4, 4)
    R = poses[:, :3, :3]
    np.testing.assert_allclose(
        R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    np.testing.assert_array_equal(poses[:, 3], np.broadcast_to([0, 0, 0, 1.0], (6, 4)))


def test_takeoff_poses_are_the_poses_at_take_off() -> None:
    sc = _scenario()
    np.testing.assert_array_equal(takeoff_poses(sc), drone_poses_w(sc, 0.0))


def test_ring_is_centred_on_the_path_with_the_formation_radius() -> None:
    sc = _scenario(radius_m=4.5)
    for t in (0.0, 2.5, 10.0):
        pos = drone_poses_w(sc, t)[:, :3, 3]
        centre, _ = centre_path_w(sc, np.array([t]))
        np.testing.assert_allclose(pos[:, :2].mean(axis=0), centre[0], atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(pos[:, :2] - centre[0], axis=1), 4.5)
    traj = sc.trajectory
    end, _ = centre_path_w(sc, np.array([sc.duration_s]))
    assert end[0, 0] == traj.start_m[0] + traj.length_m


def test_altitude_stays_within_the_spread() -> None:
    sc = _scenario(altitude_m=2.0, altitude_spread_m=0.5)
    z = formation_poses_w(sc, frame_times_s(sc))[..., 2, 3]
    assert z.min() >= 1.5 - 1e-12 and z.max() <= 2.5 + 1e-12
    assert z.max() - z.min() > 0.5


def test_yaw_is_heading_plus_bounded_wobble() -> None:
    sc = _scenario(yaw_wobble_deg=30.0, yaw_wobble_hz=0.2, facing="path")
    times = frame_times_s(sc)
    R = formation_poses_w(sc, times)[..., :3, :3]
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    _, heading = centre_path_w(sc, times)
    wobble = np.rad2deg(np.angle(np.exp(1j * (yaw - heading[:, None]))))
    assert np.abs(wobble).max() <= 30.0 + 1e-9
    assert np.abs(wobble).max() > 29.0


def test_no_wobble_on_a_straight_path_faces_plus_x() -> None:
    sc = Scenario.model_validate(
        {
            "formation": {"yaw_wobble_deg": 0.0, "facing": "path"},
            "trajectory": {"lateral_amplitude_m": 0.0},
        }
    )
    R = formation_poses_w(sc, frame_times_s(sc))[..., :3, :3]
    np.testing.assert_allclose(np.arctan2(R[..., 1, 0], R[..., 0, 0]), 0.0, atol=1e-12)


def test_rotation_ypr_matches_elementary_rotations() -> None:
    y, p, r = 0.3, -0.2, 0.1
    Rz = np.array([[np.cos(y), -np.sin(y), 0], [np.sin(y), np.cos(y), 0], [0, 0, 1]])
    Ry = np.array([[np.cos(p), 0, np.sin(p)], [0, 1, 0], [-np.sin(p), 0, np.cos(p)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]])
    np.testing.assert_allclose(rotation_ypr(np.array(y), np.array(p), np.array(r)), Rz @ Ry @ Rx)


def test_single_drone_and_determinism() -> None:
    sc = Scenario.model_validate({"formation": {"drones": 1}})
    assert drone_poses_w(sc, 1.0).shape == (1, 4, 4)
    np.testing.assert_array_equal(drone_poses_w(sc, 1.0), drone_poses_w(sc, 1.0))


def test_frame_times_are_k_dt() -> None:
    sc = Scenario.model_validate({"duration_s": 2.0, "rate_hz": 5.0})
    np.testing.assert_array_equal(frame_times_s(sc), np.arange(10) * 0.2)


def test_facing_centre_points_every_camera_at_the_formation_centre() -> None:
    sc = _scenario(yaw_wobble_deg=0.0, facing="centre")
    times = frame_times_s(sc)[:20]
    poses = formation_poses_w(sc, times)
    centre, _ = centre_path_w(sc, times)
    to_centre = centre[:, None, :2] - poses[..., :2, 3]
    forward = poses[..., :2, 0]
    cos = np.sum(to_centre * forward, axis=-1) / np.linalg.norm(to_centre, axis=-1)
    assert np.all(cos > np.cos(np.deg2rad(3.0)))  # within the 2-degree tilt
