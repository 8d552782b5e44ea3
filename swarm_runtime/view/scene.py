"""What the view draws, computed from wire messages: pure numpy, no viewer library.

One frame of the scene (:class:`SceneFrame`) comes from the frame's truth, each drone's
sensors and each agent's telemetry, whatever of them arrived. The live and recorded Rerun
views (:mod:`swarm_runtime.view.rerun_sink`) and the Foxglove channels of a recording
(:mod:`swarm_runtime.view.foxglove`) draw from these functions, so all of them show the
same matches, rays and ranges.

Frames: ``W`` is the world frame of the truth; ``t_i_j`` and bearings are in observer i's
body frame (``swarm_runtime.wire.messages``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from estimator.geometry import so3_exp
from swarm_runtime.wire import SensorsMsg, TelemetryMsg, TruthMsg, keys
from swarm_runtime.wire.messages import estimated

UNMATCHED_RAY_M = 2.0  # [m] length of a detection ray that no target was matched to


class Match(IntEnum):
    """A detection (or a target) of one observer in one frame, against the truth labels."""

    UNMATCHED = 0  # no target was matched to it (for a target: not matched this frame)
    CORRECT = 1  # matched to the drone the detection really is
    WRONG = 2  # matched to another drone, or to a fake detection


@dataclass(frozen=True)
class ObserverView:
    """What observer ``drone`` reported in one frame, placed in the world.

    targets: (K,) int ids j != drone.
    estimates_w: (K, 3) its estimate of each target [m; W], placed at its true pose.
    sigma_m: (K,) 1-sigma radius sqrt(var) of each estimate [m].
    target_match: (K,) :class:`Match` of each target's detection this frame.
    rays_w: (D, 2, 3) one segment per detection, from the observer [m; W].
    ray_match: (D,) :class:`Match` of each detection.
    ranges_w: (R, 2, 3) one segment per UWB range, from the observer towards the ranged
        drone's true position, as long as the measured range [m; W].
    range_ids: (R,) int the ranged drones.
    rpe_m: RMSE of its estimates against the truth [m] (nan without them).
    tx_bytes_s: inter-agent bytes it sent in the frame, times the frame rate [B/s].
    """

    drone: int
    targets: np.ndarray
    estimates_w: np.ndarray
    sigma_m: np.ndarray
    target_match: np.ndarray
    rays_w: np.ndarray
    ray_match: np.ndarray
    ranges_w: np.ndarray
    range_ids: np.ndarray
    rpe_m: float
    tx_bytes_s: float


@dataclass(frozen=True)
class SceneFrame:
    """One frame of the swarm: true drones and every observer that reported.

    positions_w: (N, 3) true drone positions [m; W].
    forward_w: (N, 3) each drone's body x axis (the camera's axis) [-; W].
    """

    frame: int
    time_s: float
    positions_w: np.ndarray
    forward_w: np.ndarray
    observers: tuple[ObserverView, ...]


def true_poses(poses_w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 6) [rotvec rad, position m; W] -> R_W_i (N, 3, 3), p_W_i (N, 3) [m; W]."""
    return so3_exp(poses_w[:, :3]), poses_w[:, 3:].copy()


def to_world(R_w_i: np.ndarray, p_w_i: np.ndarray, t_i: np.ndarray) -> np.ndarray:
    """(K, 3) points t_i [m; body frame i] -> (K, 3) [m; W], with R_W_i (3, 3), p_W_i (3,)."""
    return p_w_i + t_i @ R_w_i.T


def ray_matches(assignment: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(D,) :class:`Match` of each detection of one observer.

    assignment: (N,) int, the detection matched to each target j, -1 = none (telemetry).
    labels: (D,) int, the true drone of each detection, -1 = fake (truth).
    """
    out = np.full(labels.shape[0], Match.UNMATCHED, dtype=np.int8)
    for j, d in enumerate(assignment):
        if 0 <= d < labels.shape[0]:
            out[d] = Match.CORRECT if labels[d] == j else Match.WRONG
    return out


def target_matches(assignment: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """(N,) :class:`Match` of each target: its matched detection's :func:`ray_matches`."""
    per_ray = ray_matches(assignment, labels)
    out = np.full(assignment.shape[0], Match.UNMATCHED, dtype=np.int8)
    ok = (assignment >= 0) & (assignment < labels.shape[0])
    out[ok] = per_ray[assignment[ok]]
    return out


def rpe_m(t_est: np.ndarray, t_true: np.ndarray, drone: int | None = None) -> float:
    """RMSE over targets j != drone of t_est - t_true, both (N, 3) [m; body frame] (every
    row when ``drone`` is None: rows already of the targets)."""
    err = t_est - t_true if drone is None else np.delete(t_est - t_true, drone, axis=0)
    return float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) if err.size else float("nan")


def load_tx_bytes(comm: dict[str, list[int]]) -> int:
    """Inter-agent bytes sent in a frame, from telemetry's per-topic counts."""
    return sum(v[0] for k, v in comm.items() if k in keys.LOAD_TOPICS)


def rays_w(
    R_w_i: np.ndarray, p_w_i: np.ndarray, bearings: np.ndarray, lengths_m: np.ndarray
) -> np.ndarray:
    """(D, 2, 3) segments from p_W_i along each bearing (D, 3) [-; body i], (D,) long [m]."""
    ends = to_world(R_w_i, p_w_i, bearings * lengths_m[:, None])
    return np.stack([np.broadcast_to(p_w_i, ends.shape), ends], axis=1)


def ranges_w(p_w: np.ndarray, drone: int, sensors: SensorsMsg) -> np.ndarray:
    """(R, 2, 3) drone's UWB ranges as segments towards each ranged drone [m; W]."""
    ids = sensors.range_ids
    ok = ids < p_w.shape[0]
    d = p_w[ids[ok]] - p_w[drone]
    norm = np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    ends = p_w[drone] + d / norm * sensors.ranges_m[ok, None]
    return np.stack([np.broadcast_to(p_w[drone], ends.shape), ends], axis=1)


def _empty_segments() -> np.ndarray:
    return np.zeros((0, 2, 3))


def _rays(
    R: np.ndarray, p: np.ndarray, sensors: SensorsMsg, tel: TelemetryMsg | None, labels: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Detection rays of one observer and their :class:`Match`: a matched ray reaches as
    far as the observer's estimate of its target, an unmatched one UNMATCHED_RAY_M."""
    bearings = np.asarray(sensors.bearings, dtype=float)
    lengths = np.full(bearings.shape[0], UNMATCHED_RAY_M)
    match = np.full(bearings.shape[0], Match.UNMATCHED, dtype=np.int8)
    if tel is not None:
        if labels.shape[0] == bearings.shape[0]:
            match = ray_matches(tel.assignment, labels)
        for j, d in enumerate(tel.assignment):
            if 0 <= d < bearings.shape[0]:
                lengths[d] = max(float(np.linalg.norm(tel.t_est[j])), 0.1)
    return rays_w(R, p, bearings, lengths), match


def observer_view(
    truth: TruthMsg,
    drone: int,
    tel: TelemetryMsg | None,
    sensors: SensorsMsg | None,
    rate_hz: float,
) -> ObserverView:
    """Observer ``drone``'s part of the frame (``tel`` or ``sensors`` may be missing)."""
    R_all, p_all = true_poses(truth.poses_w)
    R, p, n = R_all[drone], p_all[drone], p_all.shape[0]
    labels = truth.labels[drone] if drone < len(truth.labels) else np.zeros(0, dtype=int)
    targets = np.array([j for j in range(n) if j != drone], dtype=int)
    est, sigma = np.zeros((0, 3)), np.zeros(0)
    tmatch, rpe, tx = np.zeros(0, dtype=np.int8), float("nan"), float("nan")
    if tel is not None and tel.t_est.shape[0] == n:
        targets = np.flatnonzero(estimated(tel))  # its neighbourhood, if it has one
        est = to_world(R, p, tel.t_est[targets])
        sigma = np.sqrt(np.maximum(tel.var[targets].astype(float), 0.0))
        tmatch = target_matches(tel.assignment, labels)[targets]
        t_true = (p_all - p) @ R  # t_i_j = R_W_i^T (p_j - p_i) [m; body i]
        rpe = rpe_m(tel.t_est[targets], t_true[targets])
        tx = load_tx_bytes(tel.comm) * rate_hz
    else:
        targets = np.zeros(0, dtype=int)
    rays, rmatch = _empty_segments(), np.zeros(0, dtype=np.int8)
    ranges, range_ids = _empty_segments(), np.zeros(0, dtype=int)
    if sensors is not None:
        rays, rmatch = _rays(R, p, sensors, tel, labels)
        ranges = ranges_w(p_all, drone, sensors)
        range_ids = sensors.range_ids[sensors.range_ids < n]
    return ObserverView(
        drone, targets, est, sigma, tmatch, rays, rmatch, ranges, range_ids, rpe, tx
    )


def scene_frame(
    truth: TruthMsg,
    sensors: dict[int, SensorsMsg],
    telemetry: dict[int, TelemetryMsg],
    rate_hz: float,
    observers: frozenset[int] | None = None,
) -> SceneFrame:
    """The frame of ``truth`` with the observers that sent sensors or telemetry (only
    those in ``observers``, when given)."""
    R, p = true_poses(truth.poses_w)
    ids = sorted(set(sensors) | set(telemetry))
    views = tuple(
        observer_view(truth, i, telemetry.get(i), sensors.get(i), rate_hz)
        for i in ids
        if i < p.shape[0] and (observers is None or i in observers)
    )
    return SceneFrame(truth.frame, truth.time_s, p, R[:, :, 0], views)


def quat_xyzw(rotvec: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors [rad] -> (N, 4) unit quaternions [x, y, z, w]."""
    angle = np.linalg.norm(rotvec, axis=1, keepdims=True)
    half = angle / 2.0
    # sin(a/2)/a, with its limit 1/2 at a = 0
    k = np.where(angle > 1e-12, np.sin(half) / np.maximum(angle, 1e-12), 0.5)
    return np.concatenate([rotvec * k, np.cos(half)], axis=1)
