"""Formation and path: shapes, geometry of the ring and the lattice, heading and wobble,
breathing, determinism."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimator.geometry import make_pose
from swarm_runtime.scenario import Scenario, load_scenario
from swarm_runtime.scenario.formation import (
    ALTITUDE_PHASE_HZ,
    TILT_DEG,
    TILT_HZ,
    centre_path_w,
    drone_poses_w,
    formation_poses_w,
    frame_times_s,
    lattice_offsets,
    lattice_shape,
    lattice_spacing_m,
    rotation_ypr,
    takeoff_poses,
)

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"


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


# ---- the lattice ---------------------------------------------------------------------------


def _lattice(n: int = 16, **formation: object) -> Scenario:
    form = {"drones": n, "layout": "lattice", "spacing_m": 14.0, **formation}
    return Scenario.model_validate(
        {"formation": form, "duration_s": 26, "network": {"encoding": "float32"}}
    )


def _ring_poses_before_the_lattice(sc: Scenario, times_s: np.ndarray) -> np.ndarray:
    """formation_poses_w as it was before layouts (the ring alone), for the ring's
    bit-identity."""
    form = sc.formation
    t = np.asarray(times_s, dtype=float).reshape(-1, 1)
    phase_k = 2.0 * np.pi * np.arange(form.drones) / form.drones
    phase_k = phase_k[None, :]
    centre, heading = centre_path_w(sc, t[:, 0])
    angle = phase_k + form.spin_rad_s * t
    alt_phase = 2.0 * np.pi * ALTITUDE_PHASE_HZ * t
    pos = np.empty(angle.shape + (3,))
    pos[..., 0] = centre[:, 0:1] + form.radius_m * np.cos(angle)
    pos[..., 1] = centre[:, 1:2] + form.radius_m * np.sin(angle)
    pos[..., 2] = form.altitude_m + form.altitude_spread_m * np.sin(phase_k + alt_phase)
    wobble = np.deg2rad(form.yaw_wobble_deg) * np.sin(
        2.0 * np.pi * form.yaw_wobble_hz * t + phase_k
    )
    tilt = np.deg2rad(TILT_DEG)
    roll = tilt * np.sin(2.0 * np.pi * TILT_HZ[0] * t + phase_k)
    pitch = tilt * np.cos(2.0 * np.pi * TILT_HZ[1] * t + 2.0 * phase_k)
    base = heading[:, None] if form.facing == "path" else angle + np.pi
    return make_pose(rotation_ypr(base + wobble, pitch, roll), pos)


@pytest.mark.parametrize("facing", ["centre", "path"])
def test_the_ring_is_bit_identical_to_the_ring_before_layouts(facing: str) -> None:
    for path in sorted(SCENARIOS.glob("*.yaml")):
        sc = load_scenario(path, [f"formation.facing={facing}"])
        if sc.formation.layout != "ring":
            continue
        times = frame_times_s(sc)
        np.testing.assert_array_equal(
            formation_poses_w(sc, times), _ring_poses_before_the_lattice(sc, times)
        )
    assert Scenario().formation.layout == "ring"


@pytest.mark.parametrize(
    ("n", "shape"), [(1, (1, 1)), (2, (1, 2)), (5, (2, 3)), (16, (4, 4)), (32, (5, 7)),
                     (64, (8, 8)), (128, (11, 12))],
)  # fmt: skip
def test_lattice_shape_is_near_square_with_every_row_full_but_the_last(
    n: int, shape: tuple[int, int]
) -> None:
    assert lattice_shape(n) == shape
    rows, cols = shape
    assert (rows - 1) * cols < n <= rows * cols
    off = lattice_offsets(n)
    assert off.shape == (n, 2)
    ys = np.unique(off[:, 1])
    assert len(ys) == rows  # no empty row
    assert [int(np.sum(off[:, 1] == y)) for y in ys[::-1]] == [cols] * (rows - 1) + [
        n - (rows - 1) * cols
    ]


@pytest.mark.parametrize("n", [4, 7, 16, 32, 64, 128])
def test_lattice_is_centred_with_the_spacing_between_neighbours(n: int) -> None:
    sc = _lattice(n, spin_rad_s=0.05)
    times = frame_times_s(sc)[::13]
    pos = formation_poses_w(sc, times)[..., :3, 3]
    centre, _ = centre_path_w(sc, times)
    assert pos.shape == (len(times), n, 3)
    np.testing.assert_allclose(pos[..., :2].mean(axis=1), centre, atol=1e-9)
    for p in pos:
        d = np.linalg.norm(p[None, :, :2] - p[:, None, :2], axis=-1)
        np.fill_diagonal(d, np.inf)
        nearest = d.min(axis=1)
        full_rows = lattice_offsets(n)[:, 1] > lattice_offsets(n)[:, 1].min()
        np.testing.assert_allclose(nearest[full_rows], 14.0, atol=1e-9)  # a row neighbour
        assert nearest.min() >= 14.0 - 1e-9  # a short last row is offset by half a step


def test_lattice_is_rigid_and_turns_with_the_spin() -> None:
    sc = _lattice(16, spin_rad_s=0.1)
    times = np.array([0.0, 5.0, 12.5])
    pos = formation_poses_w(sc, times)[..., :2, 3]
    centre, _ = centre_path_w(sc, times)
    rel = pos - centre[:, None, :]
    d = np.linalg.norm(pos[:, None] - pos[:, :, None], axis=-1)
    np.testing.assert_allclose(d[1], d[0], atol=1e-9)
    np.testing.assert_allclose(d[2], d[0], atol=1e-9)
    for k, t in enumerate(times):
        c, s = np.cos(0.1 * t), np.sin(0.1 * t)
        np.testing.assert_allclose(rel[k], 14.0 * lattice_offsets(16) @ [[c, s], [-s, c]],
                                   atol=1e-9)  # fmt: skip


def test_lattice_bobs_wobbles_and_tilts_as_the_ring() -> None:
    lat, ring = _lattice(16), _scenario(drones=16)
    times = frame_times_s(lat)
    a, b = formation_poses_w(lat, times), formation_poses_w(ring, times)
    np.testing.assert_array_equal(a[..., 2, 3], b[..., 2, 3])  # the same altitudes
    # the same pitch and roll (and so the same yaw offsets from each drone's base yaw)
    np.testing.assert_allclose(a[..., 2, :3], b[..., 2, :3], atol=1e-12)


@pytest.mark.parametrize("n", [9, 16])
def test_lattice_faces_its_centre_or_the_path(n: int) -> None:
    sc = _lattice(n, yaw_wobble_deg=0.0, spin_rad_s=0.02)
    times = frame_times_s(sc)[:40]
    poses = formation_poses_w(sc, times)
    centre, heading = centre_path_w(sc, times)
    to_centre = centre[:, None, :2] - poses[..., :2, 3]
    dist = np.linalg.norm(to_centre, axis=-1)
    forward = poses[..., :2, 0] / np.linalg.norm(poses[..., :2, 0], axis=-1, keepdims=True)
    off = dist > 1e-9
    cos = np.sum(to_centre * forward, axis=-1)[off] / dist[off]
    assert np.all(cos > np.cos(np.deg2rad(3.0)))  # within the 2-degree tilt
    if n == 9:  # the middle drone of a 3 x 3 lattice is on the centre: the path heading
        assert not off[:, 4].any() and off[:, np.arange(n) != 4].all()
        yaw = np.arctan2(poses[:, 4, 1, 0], poses[:, 4, 0, 0])
        np.testing.assert_allclose(yaw, heading, atol=np.deg2rad(3.0))
    path = formation_poses_w(_lattice(n, yaw_wobble_deg=0.0, facing="path"), times)
    yaw = np.arctan2(path[..., 1, 0], path[..., 0, 0])
    np.testing.assert_allclose(yaw, np.broadcast_to(heading[:, None], yaw.shape),
                               atol=np.deg2rad(3.0))  # fmt: skip


def test_breathing_lattice_spacing_follows_its_sine() -> None:
    sc = _lattice(16, breathe_m=4.0, breathe_period_s=26.0, spin_rad_s=0.0)
    times = frame_times_s(sc)
    spacing = lattice_spacing_m(sc, times)
    np.testing.assert_allclose(spacing, 14.0 + 4.0 * np.sin(2.0 * np.pi * times / 26.0))
    assert spacing.max() == pytest.approx(18.0, abs=0.01)
    assert spacing.min() == pytest.approx(10.0, abs=0.01)
    pos = formation_poses_w(sc, times)[..., :2, 3]
    d01 = np.linalg.norm(pos[:, 1] - pos[:, 0], axis=-1)  # row neighbours
    np.testing.assert_allclose(d01, spacing, atol=1e-9)
    rigid = lattice_spacing_m(_lattice(16), times)
    np.testing.assert_array_equal(rigid, np.full(len(times), 14.0))


@pytest.mark.parametrize(
    ("formation", "match"),
    [
        ({"layout": "lattice", "spacing_m": 5.0, "breathe_m": 5.0}, "below spacing_m"),
        ({"breathe_m": 1.0}, "lattice only"),
        ({"layout": "hexagon"}, "layout"),
        ({"layout": "lattice", "spacing_m": 0.0}, "spacing_m"),
    ],
)
def test_bad_lattices_are_refused(formation: dict[str, object], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Scenario.model_validate({"formation": formation})
