"""The formation and its path: every drone's pose at any time (deterministic), and the
take-off plan the agents are given.

World frame W: x forward along the path, y left, z up. Body frame of drone i: x forward
(camera axis), y left, z up. ``T_W_i`` is the pose of body i in W (``p_W = T_W_i @ p_i``).

The formation centre moves along +x from ``trajectory.start_m`` and covers
``trajectory.length_m`` over ``scenario.duration_s``, with a lateral sine along y. Drone k
sits on a horizontal circle of ``formation.radius_m`` around the centre at angle
``2*pi*k/N + spin*t``, at altitude ``altitude_m + altitude_spread_m * sin(2*pi*k/N +
phase(t))`` with ``phase(t) = 2*pi*ALTITUDE_PHASE_HZ*t``. Its yaw is the heading of the
centre path plus a wobble of ``yaw_wobble_deg`` at ``yaw_wobble_hz`` with per-drone phase
``2*pi*k/N``; roll and pitch are small deterministic sines of ``TILT_DEG`` amplitude.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from estimator.geometry import make_pose

if TYPE_CHECKING:
    from swarm_runtime.scenario.model import Scenario

ALTITUDE_PHASE_HZ = 0.05  # [Hz] rate of the altitude phase (each drone bobs up and down)
TILT_DEG = 2.0  # [deg] amplitude of the deterministic roll and pitch (0 gives level flight)
TILT_HZ = (0.31, 0.23)  # [Hz] roll and pitch frequencies


def _drone_phases(n: int) -> np.ndarray:
    """(N,) per-drone phase 2*pi*k/N [rad]."""
    return 2.0 * np.pi * np.arange(n) / n


def centre_path_w(scenario: Scenario, times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Formation centre and path heading.

    times_s: (F,) times [s].
    Returns ((F, 2) centre x, y [m; W], (F,) heading of the centre velocity [rad; about W z]).
    """
    traj = scenario.trajectory
    t = np.asarray(times_s, dtype=float).reshape(-1)
    speed = traj.length_m / scenario.duration_s  # [m/s] along x
    omega = 2.0 * np.pi / traj.lateral_period_s  # [rad/s]
    x = traj.start_m[0] + speed * t
    y = traj.start_m[1] + traj.lateral_amplitude_m * np.sin(omega * t)
    vy = traj.lateral_amplitude_m * omega * np.cos(omega * t)
    heading = np.arctan2(vy, np.full_like(t, speed))
    return np.stack([x, y], axis=-1), heading


def rotation_ypr(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """Rotation ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``.

    yaw, pitch, roll: (...) angles [rad], broadcast together.
    Returns (..., 3, 3) rotation of the body in W.
    """
    yaw, pitch, roll = np.broadcast_arrays(yaw, pitch, roll)
    cy, sy = np.cos(yaw), np.sin(yaw)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty(yaw.shape + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def formation_poses_w(scenario: Scenario, times_s: np.ndarray) -> np.ndarray:
    """True poses of every drone at several times (vectorized).

    times_s: (F,) times [s].
    Returns (F, N, 4, 4) poses T_W_i [m; body in W].
    """
    form = scenario.formation
    t = np.asarray(times_s, dtype=float).reshape(-1, 1)  # (F, 1)
    phase_k = _drone_phases(form.drones)[None, :]  # (1, N)
    centre, heading = centre_path_w(scenario, t[:, 0])
    angle = phase_k + form.spin_rad_s * t  # (F, N)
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
    base = heading[:, None] if form.facing == "path" else angle + np.pi  # centre: look inward
    R = rotation_ypr(base + wobble, pitch, roll)
    return make_pose(R, pos)


def drone_poses_w(scenario: Scenario, time_s: float) -> np.ndarray:
    """True poses of every drone at one time.

    time_s: time since take-off [s].
    Returns (N, 4, 4) poses T_W_i [m; body in W].
    """
    return formation_poses_w(scenario, np.array([float(time_s)]))[0]


def takeoff_poses(scenario: Scenario) -> np.ndarray:
    """The take-off plan the agents are given: the scenario's ``takeoff`` poses, or, where
    it has none, the formation's poses at t = 0 (what the simulator flies).

    Returns (N, 4, 4) poses T_W_i(0) [m; body in W].
    """
    if not scenario.takeoff:
        return drone_poses_w(scenario, 0.0)
    deg = np.deg2rad(np.array([(p.yaw_deg, p.pitch_deg, p.roll_deg) for p in scenario.takeoff]))
    R = rotation_ypr(deg[:, 0], deg[:, 1], deg[:, 2])
    return make_pose(R, np.array([p.position_m for p in scenario.takeoff], dtype=float))


def frame_times_s(scenario: Scenario) -> np.ndarray:
    """(F,) time of each frame k, k * dt [s], F = scenario.n_frames."""
    return np.arange(scenario.n_frames) * scenario.dt_s
