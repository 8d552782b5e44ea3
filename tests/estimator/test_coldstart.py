"""The cold start's pieces on small synthetic formations (seeded), and a whole ring
localized without a plan."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.coldstart import ColdStart, ColdStartConfig, RangeBook, SharedView
from estimator.coldstart.layout import (
    complete_drones,
    layout_poses,
    layout_yaw,
    level_pose,
    planar_layout,
    wrap,
    yaw_of,
)
from estimator.coldstart.seat import seat
from estimator.coldstart.solver import register_level
from estimator.coldstart.votes import PoseVotes
from estimator.local import EstimatorConfig, LocalEstimator
from estimator.matching.simple import SimpleMatcher
from estimator.propagation import ProcessNoise

NOISE = ProcessNoise(trans_sigma_m=0.05, rot_sigma_rad=float(np.deg2rad(0.5)))


def ring(n: int, t: float, radius: float = 4.0) -> np.ndarray:
    """(N, 4, 4) level poses of a ring facing its centre, spinning and flying along x."""
    angle = 2 * np.pi * np.arange(n) / n + 0.1 * t
    pos = np.stack(
        [2.0 * t + radius * np.cos(angle), radius * np.sin(angle), 1.5 + 0.3 * np.sin(angle + t)],
        axis=1,
    )
    return level_pose(angle + np.pi, pos)


def bearings(T_w: np.ndarray, i: int, rng: np.random.Generator, fakes: int = 1) -> np.ndarray:
    """Drone i's detections of the others in front of it (unit, body frame), and fakes."""
    rel = (np.linalg.inv(T_w[i])[None] @ T_w)[:, :3, 3]
    rel = np.delete(rel, i, axis=0)
    b = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    b = b[b[:, 0] > 0.0]
    fake = rng.normal(size=(fakes, 3))
    fake[:, 0] = np.abs(fake[:, 0])
    out = np.concatenate([b + rng.normal(0.0, 0.003, b.shape), fake])
    return rng.permutation(out / np.linalg.norm(out, axis=1, keepdims=True))


def test_planar_layout_is_the_shape_up_to_a_rotation_and_keeps_its_handedness() -> None:
    T = ring(6, 0.0)
    p = T[:, :2, 3]
    dist = np.linalg.norm(T[:, None, :3, 3] - T[None, :, :3, 3], axis=2)
    L = planar_layout(dist)
    d_layout = np.linalg.norm(L[:, None] - L[None], axis=2)
    assert np.allclose(d_layout, np.linalg.norm(p[:, None] - p[None], axis=2), atol=0.05)
    mirrored = L * np.array([1.0, -1.0])
    again = planar_layout(dist, previous=mirrored)
    a, b = mirrored - mirrored.mean(0), again - again.mean(0)
    assert np.linalg.det(a.T @ b) > 0  # oriented like the previous layout


def test_complete_drones_drops_the_drone_missing_ranges_but_keeps_the_observer() -> None:
    dist = np.ones((4, 4)) - np.eye(4)
    dist[2, [0, 1, 3]] = dist[[0, 1, 3], 2] = np.nan
    assert complete_drones(dist, 0).tolist() == [0, 1, 3]
    assert 2 in complete_drones(dist, 2)


def test_layout_yaw_finds_the_heading_among_fakes_and_refuses_one_detection() -> None:
    rng = np.random.default_rng(3)
    T = ring(6, 0.0)
    L = T[:, :2, 3]
    rel = np.delete(L - L[0], 0, axis=0)
    fix = layout_yaw(rel, bearings(T, 0, rng, fakes=2))
    assert fix is not None and abs(wrap(fix.yaw - yaw_of(T[0]))) < np.deg2rad(1.0)
    assert layout_yaw(rel, bearings(T, 0, rng, fakes=0)[:1]) is None
    assert layout_yaw(rel, np.zeros((0, 3))) is None


def test_layout_poses_are_the_true_relative_poses() -> None:
    rng = np.random.default_rng(4)
    T = ring(5, 1.0)
    L = T[:, :2, 3]
    dist = np.linalg.norm(T[:, None, :3, 3] - T[None, :, :3, 3], axis=2)
    b = [bearings(T, m, rng, fakes=0) for m in range(5)]
    fixes = [layout_yaw(np.delete(L - L[m], m, axis=0), b[m]) for m in range(5)]
    poses, valid, _ = layout_poses(L, 0, fixes, dist, b)
    truth = np.linalg.inv(T[0])[None] @ T
    for j in np.flatnonzero(valid):
        assert np.linalg.norm(poses[j, :2, 3] - truth[j, :2, 3]) < 0.1
        assert abs(wrap(yaw_of(poses[j]) - yaw_of(truth[j]))) < np.deg2rad(2.0)


def test_register_level_recovers_a_pose_and_refuses_collinear_points() -> None:
    T = level_pose(np.array(0.7), np.array([1.0, -2.0, 0.3]))
    p_j = np.array([[1.0, 0.0, 0.0], [0.0, 3.0, 0.5], [-2.0, 1.0, 0.0]])
    p_i = (T[:3, :3] @ p_j.T).T + T[:3, 3]
    got = register_level(p_i, p_j)
    assert got is not None and np.allclose(got, T, atol=1e-9)
    assert register_level(p_i[:1], p_j[:1]) is None
    assert register_level(p_i + np.array([5.0, 0.0, 0.0]) * np.arange(3)[:, None], p_j) is None


def test_range_book_keeps_ranges_until_they_are_old_and_averages_both_directions() -> None:
    book = RangeBook(3)
    book.record(0, 0, np.array([1, 2]), np.array([2.0, np.nan]))
    book.record(1, 1, np.array([0]), np.array([2.2]))
    d = book.matrix(1, max_age=5)
    assert d[0, 1] == pytest.approx(2.1) and np.isnan(d[0, 2]) and d[0, 0] == 0.0
    assert np.isnan(book.matrix(10, max_age=5)[0, 1])  # too old


def test_votes_agree_on_a_steady_pose_and_drop_a_chain_that_drifts() -> None:
    votes = PoseVotes(2, 20, NOISE)
    still = np.eye(4)[None].repeat(2, 0)
    for f in range(10):
        T = still.copy()
        T[1] = level_pose(np.array(0.3), np.array([4.0, 0.0, 0.0]))
        votes.add(f, T, np.array([False, True]), np.array([False, True]))
    vote = votes.vote(1, 9)
    assert vote is not None and vote.count == 10 and abs(yaw_of(vote.T) - 0.3) < 1e-6
    drifting = PoseVotes(2, 20, NOISE)
    for f in range(10):  # a candidate moving 0.3 m per frame: neighbours agree, ends do not
        T = still.copy()
        T[1] = level_pose(np.array(0.3), np.array([4.0 + 0.3 * f, 0.0, 0.0]))
        drifting.add(f, T, np.array([False, True]), np.array([False, True]))
    assert drifting.vote(1, 9).count < 6  # type: ignore[union-attr]


def test_a_ring_is_localized_without_a_plan_and_seated_in_the_estimator() -> None:
    """Five drones, no take-off plan, exact ranges and odometry with noise, bearings with a
    fake each: every neighbour of every drone localized within 3 s, within 0.5 m / 5 deg."""
    n, rate = 5, 10.0
    rng = np.random.default_rng(11)
    cs = [ColdStart(ColdStartConfig(n, i, NOISE), np.eye(n, dtype=bool)[i]) for i in range(n)]
    found: dict[tuple[int, int], tuple[float, np.ndarray]] = {}
    prev = ring(n, 0.0)
    for k in range(40):
        T_w = ring(n, k / rate)
        dT = np.linalg.inv(prev) @ T_w if k else np.tile(np.eye(4), (n, 1, 1))
        dT[:, :3, 3] += rng.normal(0.0, NOISE.trans_sigma_m, (n, 3))
        dist = np.linalg.norm(T_w[:, None, :3, 3] - T_w[None, :, :3, 3], axis=2)
        b = {m: bearings(T_w, m, rng) for m in range(n)}
        for i in range(n):
            for s in range(n):
                cs[i].ranges.record(k, s, np.arange(n), dist[s] + rng.normal(0.0, 0.05, n))
            est = np.linalg.inv(T_w[i])[None] @ T_w  # a working PGO: the localized ones known
            for loc in cs[i].step(k, dT[i], dT, b, est, list[SharedView]()):
                found[(i, loc.drone)] = (k / rate, loc.T)
                truth = est[loc.drone]
                assert np.linalg.norm(loc.T[:2, 3] - truth[:2, 3]) < 0.5
                assert abs(wrap(yaw_of(loc.T) - yaw_of(truth))) < np.deg2rad(5.0)
        prev = T_w
    assert len(found) == n * (n - 1)
    assert max(t for t, _ in found.values()) <= 3.0
    config = EstimatorConfig(n_drones=n, self_id=0)
    estimator = LocalEstimator(
        config,
        SimpleMatcher(0.99),
        np.tile(np.eye(4), (n, 1, 1)),
        np.full(n, 100.0),
        np.full(n, 0.25),
    )
    seat(estimator, 2, found[(0, 2)][1], np.diag([0.01] * 3 + [0.05] * 3))
    assert np.allclose(estimator.estimate().T_i_j[2], found[(0, 2)][1])
    assert estimator.var_t[1] == pytest.approx(0.05)
    with pytest.raises(ValueError, match="not a neighbour"):
        seat(estimator, 0, np.eye(4), np.eye(6))


def test_nothing_initializing_is_a_quiet_step() -> None:
    cs = ColdStart(ColdStartConfig(3, 0), np.ones(3, dtype=bool))
    assert (
        cs.step(0, np.eye(4), np.tile(np.eye(4), (3, 1, 1)), {}, np.tile(np.eye(4), (3, 1, 1)), [])
        == []
    )
