"""Visibility: hand-made cases for FOV, LED cone, range and tree occlusion; the occlusion
of many drones among many trees."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.geometry import make_pose
from swarm_runtime.scenario import CameraConfig, LedConfig
from swarm_runtime.scenario.formation import rotation_ypr
from swarm_runtime.world import visibility
from swarm_runtime.world.visibility import (
    blocked_matrix,
    in_fov,
    in_led_cone,
    segment_blocked,
    visible_matrix,
)


def _cam(**fields: object) -> CameraConfig:
    return CameraConfig.model_validate(fields)


def _led(**fields: object) -> LedConfig:
    return LedConfig.model_validate(fields)


CAMERA = _cam(fov_deg=180.0, range_m=15.0)
LED = _led(cone_half_angle_deg=150.0)
NO_TREES = np.zeros((0, 4))


def _poses(*drones: tuple[float, float, float, float]) -> np.ndarray:
    """(N, 4, 4) poses from (x, y, z [m; W], yaw [rad]) tuples, level flight."""
    arr = np.array(drones, dtype=float)
    R = rotation_ypr(arr[:, 3], np.zeros(len(arr)), np.zeros(len(arr)))
    return make_pose(R, arr[:, :3])


def test_tree_between_blocks_and_tree_beside_does_not() -> None:
    a, b = np.array([0.0, 0.0, 1.5]), np.array([10.0, 0.0, 1.5])
    assert segment_blocked(a, b, np.array([[5.0, 0.0, 0.3, 20.0]]))
    assert not segment_blocked(a, b, np.array([[5.0, 2.0, 0.3, 20.0]]))
    assert segment_blocked(a, b, np.array([[5.0, 0.29, 0.3, 20.0]]))


def test_tree_beyond_the_segment_ends_does_not_block() -> None:
    a, b = np.array([0.0, 0.0, 1.5]), np.array([10.0, 0.0, 1.5])
    assert not segment_blocked(a, b, np.array([[12.0, 0.0, 0.3, 20.0]]))


def test_trees_lower_than_the_segment_do_not_block() -> None:
    a, b = np.array([0.0, 0.0, 1.5]), np.array([10.0, 0.0, 1.5])
    assert not segment_blocked(a, b, np.array([[5.0, 0.0, 0.3, 1.0]]))
    # sloped segment: height 1.5 m at the closest approach (x = 5)
    a, b = np.array([0.0, 0.0, 0.5]), np.array([10.0, 0.0, 2.5])
    assert not segment_blocked(a, b, np.array([[5.0, 0.0, 0.3, 1.4]]))
    assert segment_blocked(a, b, np.array([[5.0, 0.0, 0.3, 1.6]]))


def test_segment_blocked_broadcasts_and_handles_no_obstacles() -> None:
    a = np.zeros(3)
    b = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [0.0, 0.0, 0.0]])
    tree = np.array([[5.0, 0.0, 0.5, 3.0]])
    np.testing.assert_array_equal(segment_blocked(a, b, tree), [True, False, False])
    assert segment_blocked(a, b, NO_TREES).shape == (3,)
    pts = np.array([[0.0, 0, 1], [10.0, 0, 1], [0.0, 10, 1]])
    pairwise = segment_blocked(pts[:, None], pts[None, :], tree)
    np.testing.assert_array_equal(pairwise, blocked_matrix(pts, tree))
    assert pairwise[0, 1] and pairwise[1, 0] and not pairwise[0, 2]


def test_in_fov_and_led_cone() -> None:
    v = np.array([[1.0, 0, 0], [0, 1.0, 0], [-1.0, 0, 0], [-1.0, 0.01, 0]])
    np.testing.assert_array_equal(in_fov(v, 180.0), [True, True, False, False])
    np.testing.assert_array_equal(in_fov(v, 360.0), [True] * 4)
    np.testing.assert_array_equal(in_fov(v * 7.0, 90.0), [True, False, False, False])
    np.testing.assert_array_equal(in_led_cone(v, 150.0), [False, True, True, True])
    np.testing.assert_array_equal(in_led_cone(v, 180.0), [True] * 4)


def test_follower_sees_leader_but_not_the_other_way() -> None:
    # both face +x; the target ahead is in the observer's FOV; the observer is behind the
    # target (its -x side, inside the LED cone). The one behind is outside a 180-deg FOV.
    vis = visible_matrix(_poses((0, 0, 1.5, 0), (5, 0, 1.5, 0)), NO_TREES, CAMERA, LED)
    np.testing.assert_array_equal(vis, [[False, True], [False, False]])


def test_beyond_range_unseen() -> None:
    poses = _poses((0, 0, 1.5, 0), (15.5, 0, 1.5, 0))
    assert not visible_matrix(poses, NO_TREES, CAMERA, LED).any()
    poses = _poses((0, 0, 1.5, 0), (14.5, 0, 1.5, 0))
    assert visible_matrix(poses, NO_TREES, CAMERA, LED)[0, 1]


def test_observer_outside_led_cone_unseen() -> None:
    # the target faces the observer: the observer is on its +x side, outside the cone
    poses = _poses((0, 0, 1.5, 0), (5, 0, 1.5, np.pi))
    assert not visible_matrix(poses, NO_TREES, CAMERA, LED)[0, 1]
    assert visible_matrix(poses, NO_TREES, CAMERA, _led(cone_half_angle_deg=180.0))[0, 1]


def test_tree_between_drones_hides_them() -> None:
    poses = _poses((0, 0, 1.5, 0), (5, 0, 1.5, 0), (5, 3, 1.5, 0))
    tree = np.array([[2.5, 0.0, 0.3, 20.0]])
    vis = visible_matrix(poses, tree, CAMERA, LED)
    assert not vis[0, 1] and vis[0, 2]
    assert not np.diag(vis).any()
    np.testing.assert_array_equal(
        vis, visible_matrix(poses, tree, CAMERA, LED, blocked_matrix(poses[:, :3, 3], tree))
    )


def test_single_drone_sees_nobody() -> None:
    vis = visible_matrix(_poses((0, 0, 1.5, 0)), NO_TREES, CAMERA, LED)
    assert vis.shape == (1, 1) and not vis.any()


def _random_forest(seed: int, n_drones: int, n_trees: int, size_m: float) -> tuple:
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(0, size_m, (n_drones, 2)), rng.uniform(0.5, 2.5, n_drones)])
    trees = np.column_stack(
        [rng.uniform(-5, size_m + 5, (n_trees, 2)), rng.uniform(0.1, 0.6, n_trees),
         rng.uniform(1.0, 3.0, n_trees)]
    )  # fmt: skip
    return pos, trees


def test_blocked_matrix_of_many_trees_tests_only_the_nearby_ones_with_the_same_result(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Many segments among many trees take the per-segment cut (a tree farther from a
    segment's midpoint than its half-length plus the largest radius cannot touch it): the
    same matrix as every segment against every tree."""
    for seed in range(3):
        pos, trees = _random_forest(seed, 40, 3000, 120.0)
        assert visibility.DENSE_TESTS < 780 * 3000  # takes the cut
        cut = blocked_matrix(pos, trees)
        monkeypatch.setattr(visibility, "DENSE_TESTS", 10**9)
        dense = blocked_matrix(pos, trees)
        monkeypatch.undo()
        np.testing.assert_array_equal(cut, dense)
        assert 0 < dense.sum() < dense.size - 40
        iu, ju = np.triu_indices(40, k=1)
        np.testing.assert_array_equal(dense[iu, ju], segment_blocked(pos[iu], pos[ju], trees))


def test_blocked_matrix_leaves_pairs_beyond_the_range_untested() -> None:
    pos, trees = _random_forest(5, 30, 2000, 80.0)
    full = blocked_matrix(pos, trees)
    near = blocked_matrix(pos, trees, max_range_m=30.0)
    d = np.linalg.norm(pos[:, None] - pos[None, :], axis=-1)
    np.testing.assert_array_equal(near[d <= 30.0], full[d <= 30.0])
    assert not near[d > 30.0].any() and full[d > 30.0].any()
    assert (near == near.T).all()
