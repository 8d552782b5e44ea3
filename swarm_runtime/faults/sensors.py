"""Sensor faults, applied by the simulator to each frame it makes (world/simulator.py).

All are windows of simulated time from the scenario's ``faults`` section; the random
draws come from the world's own ``faults`` stream, one fixed-shape draw per frame, so a
window never shifts another sensor's draws.
"""

from __future__ import annotations

import numpy as np

from swarm_runtime.scenario import CameraConfig, FaultsConfig, UwbFault

Detections = list[tuple[np.ndarray, np.ndarray]]  # per drone: (D, 3) bearings, (D,) labels


def camera_at(camera: CameraConfig, faults: FaultsConfig, time_s: float) -> CameraConfig:
    """The camera at ``time_s`` [s]: a fake burst in force replaces its fake probability."""
    for fb in faults.fake_bursts:
        if fb.start_s <= time_s <= fb.end_s:
            camera = camera.model_copy(update={"fake_prob": fb.fake_prob})
    return camera


def black_out(dets: Detections, faults: FaultsConfig, time_s: float) -> Detections:
    """The detections with the cameras of a blackout in force seeing nothing (in place)."""
    for cb in faults.camera_blackouts:
        if cb.start_s <= time_s <= cb.end_s:
            for d in cb.drones:
                if d < len(dets):
                    dets[d] = (np.zeros((0, 3)), np.zeros(0, dtype=np.int64))
    return dets


def uwb_faults(
    ranges: np.ndarray, time_s: float, windows: tuple[UwbFault, ...], rng: np.random.Generator
) -> np.ndarray:
    """Apply the UWB fault windows in force: extra dropout and a positive bias [m].

    ranges: (N, N) [m], nan = none. The dropout draw has a fixed shape every frame.
    """
    u = rng.random(ranges.shape)
    out = ranges.copy()
    for w in windows:
        if w.start_s <= time_s <= w.end_s:
            out = np.where(u < w.dropout, np.nan, out + w.nlos_bias_m)
    return out
