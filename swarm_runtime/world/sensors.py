"""Simulated sensors: pseudo visual odometry, UWB ranges and camera detections.

Each function takes its own seeded ``np.random.Generator`` and draws arrays of a fixed
shape per frame (independent of what is visible), so a stream's draws never depend on
another sensor's settings. Body frames: x forward (camera axis), z up.
"""

from __future__ import annotations

import numpy as np

from estimator.geometry import pose_inv, so3_exp, unit
from swarm_runtime.scenario import CameraConfig, PvoConfig, UwbConfig
from swarm_runtime.world.visibility import in_fov, relative_in_body

NLOS_SPREAD = 0.5  # NLOS bias = nlos_bias_m * (1 + NLOS_SPREAD * |N(0, 1)|)


def pvo_increments(
    T_prev_w: np.ndarray | None,
    T_cur_w: np.ndarray,
    pvo: PvoConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """Noisy body-frame motion of every drone since the previous frame.

    T_prev_w: (N, 4, 4) true poses T_W_i(t-1), or None at frame 0 (identity, no draws).
    T_cur_w: (N, 4, 4) true poses T_W_i(t).
    Returns (N, 4, 4) dT_i = inv(T_W_i(t-1)) T_W_i(t) [pose of body(t) in body(t-1)] with
    N(0, trans_noise_m) added per translation axis [m] and the rotation right-multiplied
    by so3_exp of a N(0, rot_noise_deg) per-axis rotation vector.
    """
    T_cur_w = np.asarray(T_cur_w, dtype=float)
    n = T_cur_w.shape[0]
    if T_prev_w is None:
        return np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    dT = pose_inv(T_prev_w) @ T_cur_w
    dt_noise = rng.normal(0.0, pvo.trans_noise_m, size=(n, 3))
    rot_noise = rng.normal(0.0, np.deg2rad(pvo.rot_noise_deg), size=(n, 3))
    dT[:, :3, :3] = dT[:, :3, :3] @ so3_exp(rot_noise)
    dT[:, :3, 3] += dt_noise
    return dT


def uwb_ranges(
    positions_w: np.ndarray,
    blocked: np.ndarray,
    uwb: UwbConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """UWB range from every drone to every other drone (directed, independent noise).

    positions_w: (N, 3) true positions [m; W].
    blocked: (N, N) bool, line of sight blocked by a tree (adds the NLOS bias).
    Returns (N, N) ranges [m], row i = drone i's measurements; nan on the diagonal, beyond
    max_range_m and where dropped (probability ``dropout``).
    """
    pos = np.asarray(positions_w, dtype=float).reshape(-1, 3)
    n = pos.shape[0]
    noise = rng.normal(0.0, uwb.noise_m, size=(n, n))
    spread = np.abs(rng.normal(0.0, 1.0, size=(n, n)))
    dropped = rng.random((n, n)) < uwb.dropout
    true = np.linalg.norm(pos[None, :, :] - pos[:, None, :], axis=-1)
    bias = np.where(blocked, uwb.nlos_bias_m * (1.0 + NLOS_SPREAD * spread), 0.0)
    ranges = true + noise + bias
    invalid = dropped | (true > uwb.max_range_m) | np.eye(n, dtype=bool)
    return np.where(invalid, np.nan, ranges)


def sample_fov_cap(shape: tuple[int, ...], fov_deg: float, rng: np.random.Generator) -> np.ndarray:
    """Unit vectors uniform on the sphere cap of the camera's field of view.

    shape: leading shape of the output.
    fov_deg: full opening angle around body +x [deg].
    Returns (*shape, 3) unit bearings [-; body frame], angle to +x <= fov/2.
    """
    cos_min = np.cos(np.deg2rad(min(fov_deg, 360.0) / 2.0))
    cos_t = rng.uniform(cos_min, 1.0, size=shape)
    phi = rng.uniform(0.0, 2.0 * np.pi, size=shape)
    sin_t = np.sqrt(np.clip(1.0 - cos_t**2, 0.0, None))
    return np.stack([cos_t, sin_t * np.cos(phi), sin_t * np.sin(phi)], axis=-1)


def _real_slots(
    poses_w: np.ndarray, visible: np.ndarray, camera: CameraConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noisy bearings of the detected neighbours, a random subset of at most ``slots``.

    Returns ((N, M, 3) bearings, (N, M) labels, (N,) count per drone), M = min(slots, N);
    row i holds its detections in columns [0, count_i).
    """
    n = poses_w.shape[0]
    miss = rng.random((n, n)) < camera.miss_prob
    noise = rng.normal(0.0, camera.bearing_noise, size=(n, n, 3))
    keys = rng.random((n, n))
    bearings = unit(unit(relative_in_body(poses_w)) + noise)
    detected = visible & ~miss & in_fov(bearings, camera.fov_deg)
    m = min(camera.slots, n)
    order = np.argsort(np.where(detected, keys, np.inf), axis=1, kind="stable")[:, :m]
    rows = np.arange(n)[:, None]
    count = np.minimum(detected.sum(axis=1), m)
    return bearings[rows, order], order, count


def detections(
    poses_w: np.ndarray, visible: np.ndarray, camera: CameraConfig, rng: np.random.Generator
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Anonymous camera detections of every drone this frame.

    Every visible neighbour not missed (``miss_prob``) gives its true bearing plus
    N(0, bearing_noise) per component, renormalised (dropped if the noise pushes it out
    of the FOV); at most ``slots`` are kept (a random subset); each remaining empty slot
    holds a fake with probability ``fake_prob``, uniform on the FOV cap; then shuffled.

    poses_w: (N, 4, 4) true poses T_W_i.
    visible: (N, N) bool from :func:`~swarm_runtime.world.visibility.visible_matrix`.
    Returns per drone i: ((D_i, 3) unit bearings [-; body frame of i], (D_i,) int labels:
    true drone id, -1 for a fake). Labels are ground truth for the recorder only.
    """
    n, s = poses_w.shape[0], camera.slots
    real_b, real_l, n_real = _real_slots(poses_w, visible, camera, rng)
    fake_coin = rng.random((n, s)) < camera.fake_prob
    fake_b = sample_fov_cap((n, s), camera.fov_deg, rng)
    shuffle_keys = rng.random((n, s))
    slot = np.arange(s)[None, :]
    is_real = slot < n_real[:, None]
    is_fake = ~is_real & fake_coin
    bearings = fake_b.copy()
    labels = np.full((n, s), -1, dtype=np.int64)
    m = real_b.shape[1]
    bearings[:, :m] = np.where(is_real[:, :m, None], real_b, fake_b[:, :m])
    labels[:, :m] = np.where(is_real[:, :m], real_l, -1)
    used = is_real | is_fake
    perm = np.argsort(np.where(used, shuffle_keys, np.inf), axis=1, kind="stable")
    counts = used.sum(axis=1)
    out = []
    for i in range(n):
        idx = perm[i, : counts[i]]
        out.append((bearings[i, idx], labels[i, idx]))
    return out
