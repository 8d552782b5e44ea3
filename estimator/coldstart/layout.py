"""One frame of the cold start: the formation's shape from the ranges, each drone's
heading in it from its anonymous detections, and the relative poses they give.

Drones fly level (roll and pitch of a few degrees), so a relative pose is 4-DoF:
(x, y, z, yaw). The UWB ranges between every pair of drones are ID-aware; classical
multidimensional scaling turns them into the horizontal layout of the formation, known up
to a rotation and a mirror image (:func:`planar_layout`). A drone's anonymous bearings
then fix its heading in that layout (:func:`layout_yaw`: the yaw that points the layout's
directions to the others at its detections), and two headings give a relative pose
(:func:`layout_poses`). The mirror image is left to the odometry
(:mod:`estimator.coldstart.votes`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.geometry import make_pose

CAP_RAD = float(np.deg2rad(5.0))  # a detection's angle to its nearest direction, capped
EXPLAINED_RAD = float(np.deg2rad(3.0))  # a detection this close to a direction is explained
MIN_EXPLAINED = 2  # a heading needs this many explained detections
AMBIGUITY_RAD = float(np.deg2rad(10.0))  # rival headings this far off must cost more ...
MARGIN_RAD = float(np.deg2rad(1.0))  # ... by this much (summed capped angles)
YAW_STEP_DEG = 0.5
HEIGHT_AGREE_M = 0.2  # [m] two detections' heights of one pair agree within this (+5% of d)
_YAWS = np.deg2rad(np.arange(-180.0, 180.0, YAW_STEP_DEG))


def level_pose(yaw: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Level poses: yaw (...,) [rad] about z, t (..., 3) [m] -> (..., 4, 4)."""
    yaw = np.asarray(yaw, dtype=float)
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.zeros(yaw.shape + (3, 3))
    R[..., 0, 0], R[..., 0, 1], R[..., 1, 0], R[..., 1, 1] = c, -s, s, c
    R[..., 2, 2] = 1.0
    return make_pose(R, np.asarray(t, dtype=float))


def yaw_of(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) or (..., 3, 3) -> (...,) yaw [rad] (heading of the body x axis)."""
    return np.arctan2(T[..., 1, 0], T[..., 0, 0])


def wrap(angle: np.ndarray) -> np.ndarray:
    """Angles [rad] wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def complete_drones(dist: np.ndarray, keep: int) -> np.ndarray:
    """The drones (indices) of the largest set found whose ranges are all known, always
    with drone ``keep``: the drone missing most ranges is dropped until none is missing.

    dist: (N, N) symmetric ranges [m], nan = unknown.
    """
    idx = np.arange(dist.shape[0])
    while idx.size > 1:
        missing = (~np.isfinite(dist[np.ix_(idx, idx)])).sum(axis=1)
        missing[idx == keep] = -1
        if missing.max() <= 0:
            break
        idx = np.delete(idx, int(np.argmax(missing)))
    return idx


def planar_layout(dist: np.ndarray, previous: np.ndarray | None = None) -> np.ndarray:
    """Horizontal layout of the formation from its ranges (classical MDS, 2 dimensions).

    dist: (M, M) symmetric ranges between the drones, every one known [m].
    previous: (M, 2) an earlier layout of the same drones (nan rows: not in it); the new
        one is mirrored, if needed, to keep its handedness (so a mirror hypothesis stays
        the same hypothesis from frame to frame).
    Returns (M, 2) positions [m; the layout's arbitrary planar frame], centred.
    Heights differ little in level flight: a range is used as the horizontal distance
    (an error of dz^2 / 2d, about 0.08 m for 1 m of height at 6 m).
    """
    m = dist.shape[0]
    J = np.eye(m) - 1.0 / m
    B = -0.5 * J @ (np.asarray(dist, dtype=float) ** 2) @ J
    w, V = np.linalg.eigh(B)
    top = np.argsort(w)[::-1][:2]
    L = V[:, top] * np.sqrt(np.maximum(w[top], 0.0))
    if L.shape[1] < 2:
        L = np.concatenate([L, np.zeros((m, 2 - L.shape[1]))], axis=1)
    if previous is not None:
        ok = np.isfinite(previous).all(axis=1)
        if ok.sum() >= 3:
            a, b = previous[ok] - previous[ok].mean(axis=0), L[ok] - L[ok].mean(axis=0)
            if np.linalg.det(a.T @ b) < 0.0:
                L[:, 1] *= -1.0
    return L


@dataclass(frozen=True)
class YawFix:
    """A drone's heading in the layout: yaw [rad] (layout frame), and which detection
    explained which other drone (index into the layout rows -> index into bearings)."""

    yaw: float
    explained: dict[int, int]


def layout_yaw(rel: np.ndarray, bearings: np.ndarray) -> YawFix | None:
    """The heading that points the layout's directions at the detections.

    rel: (P, 2) the other drones relative to this one [m; layout frame].
    bearings: (D, 3) this drone's anonymous unit bearings [-; its body frame, level].
    The cost of a yaw is the sum over detections of the angle (azimuth) to the nearest
    predicted direction, capped at CAP_RAD (fakes cost the cap everywhere). Returns None
    unless at least MIN_EXPLAINED detections are explained and no rival heading more than
    AMBIGUITY_RAD away is within MARGIN_RAD of the best cost.
    """
    b = np.asarray(bearings, dtype=float).reshape(-1, 3)
    if len(rel) == 0 or len(b) < MIN_EXPLAINED:
        return None
    az = np.arctan2(rel[:, 1], rel[:, 0])  # (P,)
    det = np.arctan2(b[:, 1], b[:, 0])  # (D,)
    # body azimuth of a layout direction = its layout azimuth - yaw
    diff = np.abs(wrap(det[None, :, None] - (az[None, None, :] - _YAWS[:, None, None])))
    angle = diff.min(axis=2)  # (Y, D)
    cost = np.minimum(angle, CAP_RAD).sum(axis=1)
    k = int(np.argmin(cost))
    explained = angle[k] < EXPLAINED_RAD
    rivals = np.abs(wrap(_YAWS - _YAWS[k])) > AMBIGUITY_RAD
    if explained.sum() < MIN_EXPLAINED or cost[rivals].min() - cost[k] < MARGIN_RAD:
        return None
    nearest = diff[k].argmin(axis=1)
    return YawFix(float(_YAWS[k]), {int(nearest[d]): int(d) for d in np.flatnonzero(explained)})


def layout_poses(
    layout: np.ndarray,
    observer: int,
    fixes: list[YawFix | None],
    dist: np.ndarray,
    bearings: list[np.ndarray],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The observer's relative poses of the drones whose headings are fixed.

    layout: (M, 2) [m; layout frame]; observer: its row; fixes: (M,) headings (None: not
    fixed); dist: (M, M) ranges [m]; bearings: (M,) each drone's (D_m, 3) bearings.
    Returns ((M, 4, 4) level poses T_o_m [m; observer body frame], (M,) bool valid, (M,)
    bool height known). The height: :func:`_height`, else 0 (not known).
    """
    m = layout.shape[0]
    T, valid, height = np.tile(np.eye(4), (m, 1, 1)), np.zeros(m, bool), np.zeros(m, bool)
    own = fixes[observer]
    if own is None:
        return T, valid, height
    c, s = np.cos(-own.yaw), np.sin(-own.yaw)
    rel = layout - layout[observer]
    for j, fix in enumerate(fixes):
        if j == observer or fix is None:
            continue
        x, y = c * rel[j, 0] - s * rel[j, 1], s * rel[j, 0] + c * rel[j, 1]
        z = _height(dist[observer, j], _row(own, j, observer), _row(fix, observer, j),
                    bearings[observer], bearings[j])  # fmt: skip
        height[j] = z is not None
        T[j] = level_pose(np.array(fix.yaw - own.yaw), np.array([x, y, z or 0.0]))
        valid[j] = True
    return T, valid, height


def _row(fix: YawFix, target: int, owner: int) -> int | None:
    """The detection of ``fix`` (drone ``owner``'s) that explained drone ``target``
    (layout rows; ``fix.explained`` counts the others of ``owner`` without it)."""
    return fix.explained.get(target if target < owner else target - 1)


def _height(
    d: float, seen_by_o: int | None, seen_by_j: int | None, b_o: np.ndarray, b_j: np.ndarray
) -> float | None:
    """The neighbour's height over the observer [m]: the range ``d`` [m] times the
    elevation of the observer's detection of it, confirmed by the neighbour's of the
    observer (both explained, within HEIGHT_AGREE_M + 5% of the range: a detection at the
    right azimuth may be another drone's, at another elevation); None otherwise."""
    if seen_by_o is None or seen_by_j is None:
        return None
    z_o, z_j = d * b_o[seen_by_o, 2], -d * b_j[seen_by_j, 2]
    return 0.5 * (z_o + z_j) if abs(z_o - z_j) < HEIGHT_AGREE_M + 0.05 * d else None
