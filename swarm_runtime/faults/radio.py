"""The simulated radio's range: who hears whom each frame (``network.radio_range_m``).

The world knows the true positions, so it decides for every frame which drones each
drone hears and tells it with its sensors (``SensorsMsg.heard_ids``); the agent's door
drops the pvo, poses and state of the others (``agents.door.Door``, counted as
``out_of_range``). A link is heard within the range; with ``radio_loss_at_range`` it is
also lost for the frame with a probability that grows linearly with the distance, from 0
at half the range to that value at the range. The draws come from the world's own
``radio`` stream, one fixed-shape draw per frame (as the sensor faults), so they never
shift another stream's draws.
"""

from __future__ import annotations

import numpy as np

from swarm_runtime.scenario import NetworkConfig


def loss_probability(distance_m: np.ndarray, range_m: float, loss_at_range: float) -> np.ndarray:
    """(...) probability that a link of ``distance_m`` [m] is lost for a frame: 0 up to
    half the range, then linear up to ``loss_at_range`` at the range (1 beyond it: out of
    range)."""
    d = np.asarray(distance_m, dtype=float)
    ramp = np.clip((d - 0.5 * range_m) / (0.5 * range_m), 0.0, 1.0)
    return np.where(d > range_m, 1.0, loss_at_range * ramp)


def heard_matrix(
    positions_w: np.ndarray, network: NetworkConfig, rng: np.random.Generator
) -> np.ndarray | None:
    """Who hears whom this frame.

    positions_w: (N, 3) true positions [m; W].
    rng: the world's ``radio`` stream (one (N, N) draw per frame when a loss is set).
    Returns (N, N) bool, [i, j] = drone i hears drone j (the diagonal True), or None
    without a radio range (everyone hears everyone).
    """
    if network.radio_range_m is None:
        return None
    pos = np.asarray(positions_w, dtype=float).reshape(-1, 3)
    n = pos.shape[0]
    dist = np.linalg.norm(pos[None, :, :] - pos[:, None, :], axis=-1)
    heard = dist <= network.radio_range_m
    if network.radio_loss_at_range > 0.0:
        p = loss_probability(dist, network.radio_range_m, network.radio_loss_at_range)
        heard &= rng.random((n, n)) >= p
    heard[np.arange(n), np.arange(n)] = True
    return heard
