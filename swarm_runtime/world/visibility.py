"""Who sees whom: camera field of view, LED emission cone, range and tree occlusion.

Pure, vectorized functions. Body frames: x forward (camera axis), z up; the LEDs of a
drone emit around its body -x axis. Obstacles are vertical cylinders, rows
``[x_m, y_m, radius_m, height_m]`` [m; world frame W], standing on the ground.
"""

from __future__ import annotations

import itertools

import numpy as np

from swarm_runtime.scenario import CameraConfig, LedConfig

COS_TOL = 1e-12  # cone tests include their boundary despite rounding (cos 90 deg != 0)


def _cos_to_axis(v: np.ndarray, axis_sign: float) -> np.ndarray:
    """Cosine of the angle between v and ``axis_sign`` * body x; 0-vectors give -1.

    v: (..., 3) vectors [any unit; body frame].
    Returns (...) cosine [-].
    """
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1)
    safe = np.where(n > 0, n, 1.0)
    return np.where(n > 0, axis_sign * v[..., 0] / safe, -1.0)


def in_fov(bearing_body: np.ndarray, fov_deg: float) -> np.ndarray:
    """Whether each direction is inside the camera's field of view.

    bearing_body: (..., 3) direction to the target [any unit; observer body frame].
    fov_deg: full opening angle of the camera around body +x [deg].
    Returns (...) bool: angle to body +x <= fov/2 (always true for fov 360).
    """
    if fov_deg >= 360.0:
        return np.ones(np.shape(bearing_body)[:-1], dtype=bool)
    return _cos_to_axis(bearing_body, 1.0) >= np.cos(np.deg2rad(fov_deg / 2.0)) - COS_TOL


def in_led_cone(observer_dir_body: np.ndarray, cone_half_angle_deg: float) -> np.ndarray:
    """Whether each observer is inside the target's LED emission cone.

    observer_dir_body: (..., 3) direction from the target to the observer [any unit;
        target body frame].
    cone_half_angle_deg: half-angle of the cone around the target's body -x [deg].
    Returns (...) bool: angle to body -x <= half-angle (always true for 180).
    """
    if cone_half_angle_deg >= 180.0:
        return np.ones(np.shape(observer_dir_body)[:-1], dtype=bool)
    cos_min = np.cos(np.deg2rad(cone_half_angle_deg))
    return _cos_to_axis(observer_dir_body, -1.0) >= cos_min - COS_TOL


def segment_blocked(p_a: np.ndarray, p_b: np.ndarray, obstacles: np.ndarray) -> np.ndarray:
    """Whether the straight segments a-b pass through any obstacle.

    A segment is blocked by a cylinder if, in x-y, it passes within the radius of the
    centre and the segment's height at that closest approach is <= the cylinder height.

    p_a: (..., 3) segment starts [m; W].
    p_b: (..., 3) segment ends [m; W], broadcast against p_a.
    obstacles: (K, 4) cylinders [x_m, y_m, radius_m, height_m].
    Returns (...) bool, the broadcast shape of p_a and p_b without the last axis.
    """
    a, b = np.broadcast_arrays(np.asarray(p_a, dtype=float), np.asarray(p_b, dtype=float))
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 4)
    lead = a.shape[:-1]
    if obs.shape[0] == 0:
        return np.zeros(lead, dtype=bool)
    return np.any(_hits(a[..., None, :], b[..., None, :], obs), axis=-1)


def _hits(a: np.ndarray, b: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """Whether segment a-b passes through cylinder ``obs``, elementwise.

    a, b: (..., 3) segment ends [m; W]; obs: (..., 4) cylinders, broadcast against them.
    Returns (...) bool (the test of :func:`segment_blocked`, one segment-cylinder pair
    per element).
    """
    d = b - a
    f = obs[..., :2] - a[..., :2]
    dd = np.sum(d[..., :2] ** 2, axis=-1)
    s = np.sum(f * d[..., :2], axis=-1) / np.where(dd > 0, dd, 1.0)
    s = np.clip(s, 0.0, 1.0)
    gap = f - s[..., None] * d[..., :2]
    near = np.sum(gap**2, axis=-1) <= obs[..., 2] ** 2
    low = a[..., 2] + s * d[..., 2] <= obs[..., 3]
    return near & low


DENSE_TESTS = 200_000  # segment x cylinder tests done all at once; more: cylinders near each
RANGE_SLACK = 1e-6  # [m] pairs this much beyond max_range_m are still tested (rounding)


def _blocked_near(a: np.ndarray, b: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """:func:`segment_blocked` of (P,) segments, each tested only against the cylinders
    whose centre is within its half-length plus the largest radius of its midpoint (in
    x-y; no other can touch it): the same tests, for many segments among many trees."""
    from scipy.spatial import cKDTree  # here: agents import this package, not the trees

    mid = 0.5 * (a[:, :2] + b[:, :2])
    reach = 0.5 * np.linalg.norm(b[:, :2] - a[:, :2], axis=1) + obs[:, 2].max() + RANGE_SLACK
    lists = cKDTree(obs[:, :2]).query_ball_point(mid, reach)
    counts = np.fromiter((len(x) for x in lists), dtype=np.intp, count=len(lists))
    seg = np.repeat(np.arange(a.shape[0]), counts)
    cyl = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.intp, count=counts.sum())
    out = np.zeros(a.shape[0], dtype=bool)
    out[seg[_hits(a[seg], b[seg], obs[cyl])]] = True
    return out


def blocked_matrix(
    positions_w: np.ndarray, obstacles: np.ndarray, max_range_m: float | None = None
) -> np.ndarray:
    """Pairwise line-of-sight occlusion, symmetric.

    positions_w: (N, 3) drone positions [m; W].
    obstacles: (K, 4) cylinders [x_m, y_m, radius_m, height_m].
    max_range_m: test only the pairs this close [m] (no sensor reaches farther); None:
        every pair.
    Returns (N, N) bool, [i, j] = the segment i-j is blocked (diagonal False; False for
    pairs beyond ``max_range_m``).
    """
    pos = np.asarray(positions_w, dtype=float).reshape(-1, 3)
    obs = np.asarray(obstacles, dtype=float).reshape(-1, 4)
    n = pos.shape[0]
    iu, ju = np.triu_indices(n, k=1)
    out = np.zeros((n, n), dtype=bool)
    if n == 0:
        return out
    if max_range_m is not None:
        close = np.linalg.norm(pos[ju] - pos[iu], axis=-1) <= max_range_m + RANGE_SLACK
        iu, ju = iu[close], ju[close]
    # every segment lies in the drones' x-y bounding box: skip cylinders that cannot touch it
    lo, hi = pos[:, :2].min(axis=0), pos[:, :2].max(axis=0)
    r = obs[:, 2:3]
    near = np.all((obs[:, :2] >= lo - r) & (obs[:, :2] <= hi + r), axis=1)
    obs = obs[near]
    if iu.size * obs.shape[0] <= DENSE_TESTS or obs.shape[0] == 0:
        hit = segment_blocked(pos[iu], pos[ju], obs)
    else:
        hit = _blocked_near(pos[iu], pos[ju], obs)
    out[iu, ju] = hit
    out[ju, iu] = hit
    return out


def relative_in_body(poses_w: np.ndarray) -> np.ndarray:
    """Position of every drone j in every drone i's body frame.

    poses_w: (N, 4, 4) poses T_W_i.
    Returns (N, N, 3) ``t_i_j`` [m; body frame of i] (zero on the diagonal).
    """
    R = poses_w[:, :3, :3]
    p = poses_w[:, :3, 3]
    rel_w = p[None, :, :] - p[:, None, :]  # [i, j] = p_j - p_i
    return np.einsum("iab,ija->ijb", R, rel_w)


def visible_matrix(
    poses_w: np.ndarray,
    obstacles: np.ndarray,
    camera: CameraConfig,
    led: LedConfig,
    blocked: np.ndarray | None = None,
) -> np.ndarray:
    """Who sees whom this frame.

    poses_w: (N, 4, 4) true poses T_W_i.
    obstacles: (K, 4) cylinders [x_m, y_m, radius_m, height_m].
    blocked: optional (N, N) bool from :func:`blocked_matrix` (computed when None).
    Returns (N, N) bool, [i, j] = i sees j: i != j, within camera range, j in i's FOV, i in
    j's LED cone and the segment not blocked.
    """
    poses_w = np.asarray(poses_w, dtype=float)
    n = poses_w.shape[0]
    t_i_j = relative_in_body(poses_w)  # (N, N, 3)
    # [i, j] = position of observer i in target j's body frame (direction j -> i)
    t_j_i = np.swapaxes(t_i_j, 0, 1)
    dist = np.linalg.norm(t_i_j, axis=-1)
    if blocked is None:
        blocked = blocked_matrix(poses_w[:, :3, 3], obstacles)
    vis = ~np.eye(n, dtype=bool) & (dist <= camera.range_m) & ~blocked
    vis &= in_fov(t_i_j, camera.fov_deg)
    vis &= in_led_cone(t_j_i, led.cone_half_angle_deg)
    return vis
