"""The formation and its path: every drone's pose at any time (deterministic), and the
take-off plan the agents are given.

World frame W: x forward along the path, y left, z up. Body frame of drone i: x forward
(camera axis), y left, z up. ``T_W_i`` is the pose of body i in W (``p_W = T_W_i @ p_i``).

The formation centre moves along +x from ``trajectory.start_m`` and covers
``trajectory.length_m`` over ``scenario.duration_s``, with a lateral sine along y. In the
ring (``formation.layout: ring``) drone k sits on a horizontal circle of
``formation.radius_m`` around the centre at angle ``2*pi*k/N + spin*t``; in the lattice
(``lattice``) at its grid offset (:func:`lattice_offsets`), scaled to the spacing at t and
turned by ``spin*t`` about the centre. Either way at altitude ``altitude_m +
altitude_spread_m * sin(2*pi*k/N + phase(t))`` with ``phase(t) =
2*pi*ALTITUDE_PHASE_HZ*t``. Its yaw is its base yaw plus a wobble of ``yaw_wobble_deg`` at
``yaw_wobble_hz`` with per-drone phase ``2*pi*k/N``; roll and pitch are small
deterministic sines of ``TILT_DEG`` amplitude. The base yaw is the heading of the centre
path (``facing: path``) or toward the centre (``facing: centre``; a lattice drone on the
centre itself takes the path heading).
"""

from __future__ import annotations

import math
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


def lattice_shape(n: int) -> tuple[int, int]:
    """(rows, cols) of the near-square lattice of ``n`` drones: rows = floor(sqrt(n)),
    cols = ceil(n / rows) (16: 4 x 4, 32: 5 x 7, 64: 8 x 8, 128: 11 x 12); every row is
    full but the last."""
    rows = max(1, math.isqrt(n))
    return rows, math.ceil(n / rows)


def lattice_offsets(n: int) -> np.ndarray:
    """(N, 2) grid offsets of drones 0 .. N-1 in units of the spacing [-; x, y in the
    formation frame]: drone k in row k // cols (rows along y, the first at +y) and column
    k % cols (along x), each row centred on x = 0 (the last one may be short), and the
    rows shifted so that the offsets' mean is 0 (the drones centred on the formation
    centre)."""
    rows, cols = lattice_shape(n)  # (rows - 1) * cols < n: no row is empty
    k = np.arange(n)
    row, col = k // cols, k % cols
    in_row = np.where(row == rows - 1, n - (rows - 1) * cols, cols)
    x = col - (in_row - 1) / 2.0
    y = (rows - 1) / 2.0 - row
    return np.stack([x, y - y.mean()], axis=-1)


def lattice_spacing_m(scenario: Scenario, times_s: np.ndarray) -> np.ndarray:
    """(F,) the lattice spacing at each time [m]: ``spacing_m + breathe_m *
    sin(2*pi*t / breathe_period_s)``."""
    form = scenario.formation
    t = np.asarray(times_s, dtype=float).reshape(-1)
    return form.spacing_m + form.breathe_m * np.sin(2.0 * np.pi * t / form.breathe_period_s)


def _horizontal_offsets(
    scenario: Scenario, t: np.ndarray, phase_k: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Each drone's horizontal offset from the centre and its yaw toward the centre.

    t: (F, 1) times [s]; phase_k: (1, N) per-drone phases [rad].
    Returns ((F, N) x offsets [m; W], (F, N) y offsets [m; W], (F, N) yaw toward the
    centre [rad; about W z], (F, N) bool: the drone is on the centre (no inward
    direction), or None for the ring).
    """
    form = scenario.formation
    if form.layout == "ring":
        angle = phase_k + form.spin_rad_s * t  # (F, N)
        dx, dy = form.radius_m * np.cos(angle), form.radius_m * np.sin(angle)
        return dx, dy, angle + np.pi, None
    grid = lattice_offsets(form.drones)  # (N, 2)
    spacing = lattice_spacing_m(scenario, t[:, 0])[:, None]  # (F, 1)
    turn = form.spin_rad_s * t  # (F, 1)
    c, s = np.cos(turn), np.sin(turn)
    gx, gy = grid[None, :, 0], grid[None, :, 1]
    dx = spacing * (c * gx - s * gy)
    dy = spacing * (s * gx + c * gy)
    on_centre = (grid[:, 0] == 0.0) & (grid[:, 1] == 0.0)
    inward = np.arctan2(-dy, -dx)
    return dx, dy, inward, np.broadcast_to(on_centre[None, :], dx.shape)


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
    dx, dy, inward, on_centre = _horizontal_offsets(scenario, t, phase_k)
    alt_phase = 2.0 * np.pi * ALTITUDE_PHASE_HZ * t
    pos = np.empty(dx.shape + (3,))
    pos[..., 0] = centre[:, 0:1] + dx
    pos[..., 1] = centre[:, 1:2] + dy
    pos[..., 2] = form.altitude_m + form.altitude_spread_m * np.sin(phase_k + alt_phase)
    wobble = np.deg2rad(form.yaw_wobble_deg) * np.sin(
        2.0 * np.pi * form.yaw_wobble_hz * t + phase_k
    )
    tilt = np.deg2rad(TILT_DEG)
    roll = tilt * np.sin(2.0 * np.pi * TILT_HZ[0] * t + phase_k)
    pitch = tilt * np.cos(2.0 * np.pi * TILT_HZ[1] * t + 2.0 * phase_k)
    if form.facing == "path":
        base = np.broadcast_to(heading[:, None], dx.shape)
    elif on_centre is None:
        base = inward  # look inward
    else:  # a drone on the centre has no inward direction: the path heading
        base = np.where(on_centre, heading[:, None], inward)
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
