"""The scene the view draws: matches against the truth, world placement, empty inputs."""

from __future__ import annotations

import numpy as np

from estimator.geometry import so3_exp
from swarm_runtime.view.scene import (
    UNMATCHED_RAY_M,
    Match,
    observer_view,
    quat_xyzw,
    ray_matches,
    rpe_m,
    scene_frame,
    target_matches,
    to_world,
)
from swarm_runtime.wire import SensorsMsg, TelemetryMsg, TruthMsg


def _truth(labels: tuple[np.ndarray, ...]) -> TruthMsg:
    """Three drones on the x axis, drone 0 turned by 90 degrees about z."""
    poses = np.array([[0, 0, np.pi / 2, 0, 0, 1], [0, 0, 0, 2, 0, 1], [0, 0, 0, 4, 0, 1]], float)
    return TruthMsg(frame=3, time_s=0.3, poses_w=poses, labels=labels)


def _telemetry(drone: int, t_est: np.ndarray, assignment: list[int]) -> TelemetryMsg:
    return TelemetryMsg(
        frame=3, drone=drone, t_est=t_est, var=np.full(3, 0.04, np.float32),
        assignment=np.array(assignment, np.int16), latency_ms=1.0,
        comm={"pvo": [20, 1, 40, 2], "poses": [80, 1, 160, 2], "sensors": [0, 0, 999, 1]},
    )  # fmt: skip


def test_matches_are_correct_wrong_or_unmatched_per_detection_and_target() -> None:
    labels = np.array([2, -1, 1])  # detection 0 is drone 2, 1 a fake, 2 drone 1
    assignment = np.array([-1, 2, 1])  # target 1 -> detection 2 (right), 2 -> 1 (a fake)
    assert list(ray_matches(assignment, labels)) == [Match.UNMATCHED, Match.WRONG, Match.CORRECT]
    assert list(target_matches(assignment, labels)) == [Match.UNMATCHED, Match.CORRECT, Match.WRONG]


def test_no_detections_and_no_assignment_are_well_formed() -> None:
    assert ray_matches(np.array([-1, -1]), np.zeros(0, int)).shape == (0,)
    assert list(target_matches(np.array([-1, 5]), np.zeros(0, int))) == [Match.UNMATCHED] * 2


def test_estimates_are_placed_at_the_observer_true_pose() -> None:
    R = so3_exp(np.array([0.0, 0.0, np.pi / 2]))
    got = to_world(R, np.array([0.0, 0.0, 1.0]), np.array([[2.0, 0.0, 0.0]]))
    np.testing.assert_allclose(got, [[0.0, 2.0, 1.0]], atol=1e-12)  # body x is world y


def test_observer_view_of_a_perfect_estimate() -> None:
    truth = _truth((np.array([1]), np.zeros(0, int), np.zeros(0, int)))
    # drone 0 faces +y: drone 1 at world (2, 0) is at body (0, -2); drone 2 at (0, -4)
    t_est = np.array([[0, 0, 0], [0, -2, 0], [0, -4, 0]], float)
    bearing = np.array([[0.0, -1.0, 0.0]], np.float32)
    sensors = SensorsMsg(
        3, 0.3, 0, np.zeros(6), np.array([1]), np.array([1.9], np.float32), bearing
    )
    v = observer_view(truth, 0, _telemetry(0, t_est, [-1, 0, -1]), sensors, rate_hz=10.0)
    assert list(v.targets) == [1, 2]
    np.testing.assert_allclose(v.estimates_w, [[2, 0, 1], [4, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(v.sigma_m, [0.2, 0.2], rtol=1e-6)
    assert v.rpe_m < 1e-12 and v.tx_bytes_s == 1000.0  # (20 + 80) B x 10 Hz, sensors not load
    assert list(v.ray_match) == [Match.CORRECT] and list(v.target_match) == [
        Match.CORRECT,
        Match.UNMATCHED,
    ]
    np.testing.assert_allclose(v.rays_w[0], [[0, 0, 1], [2, 0, 1]], atol=1e-6)  # to estimate
    np.testing.assert_allclose(v.ranges_w[0], [[0, 0, 1], [1.9, 0, 1]], atol=1e-6)


def test_observer_without_telemetry_has_unmatched_rays_and_no_estimates() -> None:
    truth = _truth((np.array([-1]), np.zeros(0, int), np.zeros(0, int)))
    bearing = np.array([[1.0, 0.0, 0.0]], np.float32)
    sensors = SensorsMsg(3, 0.3, 0, np.zeros(6), np.zeros(0, int), np.zeros(0, np.float32), bearing)
    v = observer_view(truth, 0, None, sensors, rate_hz=10.0)
    assert v.targets.size == 0 and np.isnan(v.rpe_m)
    assert list(v.ray_match) == [Match.UNMATCHED]
    assert np.isclose(np.linalg.norm(v.rays_w[0, 1] - v.rays_w[0, 0]), UNMATCHED_RAY_M)


def test_scene_frame_keeps_the_chosen_observers() -> None:
    truth = _truth((np.zeros(0, int),) * 3)
    tel = {i: _telemetry(i, np.zeros((3, 3)), [-1] * 3) for i in range(3)}
    scene = scene_frame(truth, {}, tel, 10.0, observers=frozenset({2}))
    assert [v.drone for v in scene.observers] == [2]
    np.testing.assert_allclose(scene.forward_w[0], [0, 1, 0], atol=1e-12)
    assert scene_frame(truth, {}, {}, 10.0).observers == ()


def test_rpe_and_quaternions() -> None:
    t_true = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    assert np.isclose(
        rpe_m(t_true + [[9, 9, 9], [0.3, 0, 0], [0, 0.4, 0]], t_true, 0), np.sqrt(0.125)
    )
    q = quat_xyzw(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi]]))
    np.testing.assert_allclose(q, [[0, 0, 0, 1], [0, 0, 1, 0]], atol=1e-12)
