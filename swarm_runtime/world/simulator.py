"""The simulated world: true poses, visibility and every drone's sensors, frame by frame.

Randomness comes from ``np.random.SeedSequence(scenario.seed)`` spawned into one child
per concern (forest, pvo, uwb, camera, faults, radio), so changing one sensor's settings
never shifts another's draws (nor does a new stream: a child's draws do not depend on how
many are spawned). :meth:`World.frames` restarts the sensor streams on every call: two
iterations (or two worlds from the same scenario) give bit-identical frames.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from swarm_runtime.faults.radio import heard_matrix
from swarm_runtime.faults.sensors import black_out, camera_at, uwb_faults
from swarm_runtime.scenario import Scenario
from swarm_runtime.scenario.formation import formation_poses_w, frame_times_s
from swarm_runtime.world.forest import make_obstacles
from swarm_runtime.world.sensors import detections, pvo_increments, uwb_ranges
from swarm_runtime.world.visibility import blocked_matrix, visible_matrix

STREAMS = ("forest", "pvo", "uwb", "camera", "faults", "radio")  # order of the seed children


@dataclass(frozen=True, eq=False)
class DroneSensors:
    """One frame of one drone's sensors.

    drone: id of the drone.
    dT: (4, 4) PVO increment, pose of the body at t in the body at t-1 [m] (identity at
        frame 0).
    ranges_m: (N,) UWB range to every drone [m]; nan = no range (self, dropout, too far).
    bearings: (D, 3) anonymous unit detection bearings [-; body frame].
    labels: (D,) int true drone id of each detection, -1 for a fake (recorder only).
    heard: (N,) bool, the drones within radio range this frame (itself included); None:
        no radio range, every drone heard (``network.radio_range_m``).
    """

    drone: int
    dT: np.ndarray
    ranges_m: np.ndarray
    bearings: np.ndarray
    labels: np.ndarray
    heard: np.ndarray | None = None


@dataclass(frozen=True, eq=False)
class WorldFrame:
    """Ground truth and sensors of one frame.

    frame: index k; time_s = k * dt [s].
    poses_w: (N, 4, 4) true poses T_W_i.
    visible: (N, N) bool, [i, j] = i sees j.
    sensors: one :class:`DroneSensors` per drone, in drone order.
    blocked: (N, N) bool, [i, j] = the line of sight i-j passes through a tree (the
        simulator always fills it, testing the pairs within camera or UWB range, farther
        ones False; None only in hand-made frames).
    heard: (N, N) bool, [i, j] = i hears j by radio; None: no radio range.
    """

    frame: int
    time_s: float
    poses_w: np.ndarray
    visible: np.ndarray
    sensors: tuple[DroneSensors, ...]
    blocked: np.ndarray | None = None
    heard: np.ndarray | None = None


class World:
    """Deterministic simulated world of one scenario."""

    def __init__(self, scenario: Scenario) -> None:
        self._scenario = scenario
        children = np.random.SeedSequence(scenario.seed).spawn(len(STREAMS))
        self._seeds = dict(zip(STREAMS, children, strict=True))
        self._obstacles = make_obstacles(scenario, self._rng("forest"))
        self._obstacles.setflags(write=False)

    def _rng(self, stream: str) -> np.random.Generator:
        return np.random.default_rng(self._seeds[stream])

    @property
    def scenario(self) -> Scenario:
        return self._scenario

    @property
    def n_drones(self) -> int:
        return self._scenario.n_drones

    @property
    def obstacles(self) -> np.ndarray:
        """(K, 4) cylinders [x_m, y_m, radius_m, height_m] [m; W] (read-only)."""
        return self._obstacles

    @property
    def n_frames(self) -> int:
        return self._scenario.n_frames

    @property
    def dt_s(self) -> float:
        return self._scenario.dt_s

    def frames(self) -> Iterator[WorldFrame]:
        """Yield every frame k = 0 .. n_frames - 1 (fresh sensor streams on each call)."""
        sc = self._scenario
        sens = sc.sensors
        times = frame_times_s(sc)
        all_poses = formation_poses_w(sc, times)
        rng_pvo, rng_uwb, rng_cam = self._rng("pvo"), self._rng("uwb"), self._rng("camera")
        rng_faults, rng_radio = self._rng("faults"), self._rng("radio")
        faults = sc.faults
        sensed_m = max(sens.camera.range_m, sens.uwb.max_range_m)  # farther: no line tested
        for k, t in enumerate(times):
            poses = all_poses[k]
            blocked = blocked_matrix(poses[:, :3, 3], self._obstacles, sensed_m)
            visible = visible_matrix(poses, self._obstacles, sens.camera, sens.led, blocked)
            prev = all_poses[k - 1] if k > 0 else None
            dT = pvo_increments(prev, poses, sens.pvo, rng_pvo)
            ranges = uwb_ranges(poses[:, :3, 3], blocked, sens.uwb, rng_uwb)
            dets = detections(poses, visible, camera_at(sens.camera, faults, t), rng_cam)
            ranges = uwb_faults(ranges, float(t), faults.uwb_faults, rng_faults)
            dets = black_out(dets, faults, t)
            heard = heard_matrix(poses[:, :3, 3], sc.network, rng_radio)
            sensors = tuple(
                DroneSensors(i, dT[i], ranges[i], b, lab, None if heard is None else heard[i])
                for i, (b, lab) in enumerate(dets)
            )
            yield WorldFrame(k, float(t), poses, visible, sensors, blocked, heard)
