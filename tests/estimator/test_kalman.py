"""kalman_update: linear-Gaussian closed forms, correlations, ranges, the Huber weight."""

from __future__ import annotations

import numpy as np

from estimator.geometry import make_pose, so3_exp
from estimator.kalman import kalman_update
from estimator.pgo import DetectionFactors, RangeFactors


def _poses(t: np.ndarray) -> np.ndarray:
    return np.stack([make_pose(np.eye(3), ti) for ti in t])


NONE = np.zeros(0, dtype=np.int64)
NO_DETECTIONS = DetectionFactors(NONE, np.zeros((0, 3)), np.zeros(0))
NO_RANGES = RangeFactors(NONE, np.zeros(0), np.zeros(0))


def _detections(
    T: np.ndarray, P: np.ndarray, idx: list[int], z: np.ndarray, var: list[float], **kw: float
) -> tuple[np.ndarray, np.ndarray]:
    """kalman_update with position measurements only (``kw``: huber_delta)."""
    return kalman_update(T, P, DetectionFactors(np.array(idx), z, np.array(var)), NO_RANGES, **kw)


def _ranges(
    T: np.ndarray, P: np.ndarray, idx: list[int], r: list[float], var: float, **kw: float
) -> tuple[np.ndarray, np.ndarray]:
    """kalman_update with UWB ranges only (``kw``: huber_delta)."""
    ranges = RangeFactors(np.array(idx), np.array(r), np.full(len(idx), var))
    return kalman_update(T, P, NO_DETECTIONS, ranges, **kw)


def test_no_measurement_changes_nothing() -> None:
    T, P = _poses(np.array([[1.0, 2.0, 0.0]])), np.eye(6)
    T2, P2 = _detections(T, P, [], np.zeros((0, 3)), [])
    np.testing.assert_array_equal(T2, T)
    np.testing.assert_array_equal(P2, P)


def test_a_position_measurement_is_the_information_weighted_mean() -> None:
    T = _poses(np.array([[4.0, 0.0, 0.0]]))
    P = np.diag([1e-2] * 3 + [1.0] * 3)
    z = np.array([[5.0, 1.0, -1.0]])
    T2, P2 = _detections(T, P, [0], z, [0.25], huber_delta=np.inf)
    w = 1.0 / (1.0 / 1.0 + 1.0 / 0.25)  # posterior variance
    np.testing.assert_allclose(T2[0, :3, 3], w * (T[0, :3, 3] / 1.0 + z[0] / 0.25))
    np.testing.assert_allclose(P2[3:, 3:], w * np.eye(3), atol=1e-12)
    np.testing.assert_allclose(T2[0, :3, :3], np.eye(3), atol=1e-12)  # uncorrelated rotation


def test_a_correlated_neighbour_moves_with_the_measured_one() -> None:
    T = _poses(np.array([[4.0, 0.0, 0.0], [0.0, 4.0, 0.0]]))
    P = np.eye(12)
    P[3, 9] = P[9, 3] = 0.8  # x of neighbour 0 correlated with x of neighbour 1
    T2, P2 = _detections(T, P, [0], np.array([[5.0, 0.0, 0.0]]), [1.0], huber_delta=np.inf)
    np.testing.assert_allclose(T2[0, 0, 3], 4.5)
    np.testing.assert_allclose(T2[1, 0, 3], 0.8 * 0.5)  # gain 0.8 / 2 on the innovation 1
    assert P2[9, 9] < 1.0 and np.allclose(P2, P2.T)


def test_a_range_only_shrinks_the_line_of_sight() -> None:
    T = _poses(np.array([[3.0, 4.0, 0.0]]))
    P = np.diag([1e-2] * 3 + [1.0] * 3)
    T2, P2 = _ranges(T, P, [0], [5.5], 0.01, huber_delta=np.inf)
    u = np.array([0.6, 0.8, 0.0])
    gain = 1.0 / (1.0 + 0.01)
    np.testing.assert_allclose(T2[0, :3, 3], T[0, :3, 3] + gain * 0.5 * u)
    np.testing.assert_allclose(u @ P2[3:, 3:] @ u, 1.0 - gain, rtol=1e-9)
    np.testing.assert_allclose(P2[5, 5], 1.0)  # across the line of sight: unchanged


def test_rotation_corrections_compose_on_the_right() -> None:
    """A measurement correlated with the rotation turns R as R exp(phi), as in the PGO."""
    R0 = so3_exp(np.array([0.0, 0.0, 0.3]))
    T = np.stack([make_pose(R0, np.array([4.0, 0.0, 0.0]))])
    P = np.eye(6) * 0.1
    P[2, 4] = P[4, 2] = 0.05  # yaw correlated with y
    T2, P2 = _detections(T, P, [0], np.array([[4.0, 1.0, 0.0]]), [0.1], huber_delta=np.inf)
    dyaw = 0.05 / (0.1 + 0.1) * 1.0
    np.testing.assert_allclose(T2[0, :3, :3], R0 @ so3_exp(np.array([0.0, 0.0, dyaw])))


def test_an_outlier_gets_the_huber_weight() -> None:
    T = _poses(np.array([[4.0, 0.0, 0.0]]))
    P = np.diag([1e-2] * 3 + [0.01] * 3)
    z = np.array([[14.0, 0.0, 0.0]])  # 70 sigmas off
    lin, _ = _detections(T, P, [0], z, [0.01], huber_delta=np.inf)
    rob, _ = _detections(T, P, [0], z, [0.01])
    np.testing.assert_allclose(lin[0, 0, 3], 9.0)
    assert 4.0 < rob[0, 0, 3] < 4.5
