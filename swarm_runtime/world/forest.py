"""Obstacles: the scenario's explicit cylinders plus a seeded random forest.

Obstacles are vertical cylinders from the ground up, one row each:
``[x_m, y_m, radius_m, height_m]`` [m; world frame W]. Random trees are drawn uniformly in
the area ``world.area_m = (length x, width y, height z)`` centred on the middle of the
path ``(start_x + length/2, start_y)``; they are ``area_m[2]`` tall. A candidate tree whose
centre lies within ``clearance_m + radius`` (horizontally) of any drone's path, sampled at
the frame rate, is rejected and redrawn. Explicit obstacles are kept as given (not
checked against the paths).
"""

from __future__ import annotations

import logging

import numpy as np

from swarm_runtime.scenario import Scenario
from swarm_runtime.scenario.formation import formation_poses_w, frame_times_s

logger = logging.getLogger(__name__)

MAX_DRAW_ROUNDS = 50  # rejection-sampling rounds before giving up on the remaining trees
OVERSAMPLE = 4  # candidates drawn per missing tree in each round


def explicit_obstacles(scenario: Scenario) -> np.ndarray:
    """(K0, 4) the scenario's explicit cylinders [x_m, y_m, radius_m, height_m]."""
    rows = [(c.x_m, c.y_m, c.radius_m, c.height_m) for c in scenario.world.obstacles]
    return np.array(rows, dtype=float).reshape(-1, 4)


def forest_bounds(scenario: Scenario) -> tuple[float, float, float, float]:
    """(x_min, x_max, y_min, y_max) of the forest area [m; W]."""
    length, width, _ = scenario.world.area_m
    traj = scenario.trajectory
    cx = traj.start_m[0] + traj.length_m / 2.0
    cy = traj.start_m[1]
    return cx - length / 2.0, cx + length / 2.0, cy - width / 2.0, cy + width / 2.0


def path_samples_xy(scenario: Scenario) -> np.ndarray:
    """(F * N, 2) every drone's horizontal position at every frame [m; W]."""
    poses = formation_poses_w(scenario, frame_times_s(scenario))
    return poses[..., :2, 3].reshape(-1, 2)


def _draw_candidates(scenario: Scenario, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) candidate trees [x_m, y_m, radius_m] uniform in the area."""
    x0, x1, y0, y1 = forest_bounds(scenario)
    r0, r1 = scenario.world.forest.radius_m
    xy = rng.uniform((x0, y0), (x1, y1), size=(n, 2))
    r = rng.uniform(r0, r1, size=n)
    return np.column_stack([xy, r])


def random_trees(scenario: Scenario, rng: np.random.Generator) -> np.ndarray:
    """(K1, 4) random trees clear of every drone path; K1 < forest.count only if capped."""
    forest = scenario.world.forest
    height = scenario.world.area_m[2]
    if forest.count == 0:
        return np.zeros((0, 4))
    from scipy.spatial import cKDTree  # here: agents import this package, not the forest

    paths = cKDTree(path_samples_xy(scenario))
    kept: list[np.ndarray] = []
    n_kept = 0
    for _ in range(MAX_DRAW_ROUNDS):
        need = forest.count - n_kept
        if need <= 0:
            break
        cand = _draw_candidates(scenario, OVERSAMPLE * need, rng)
        dist, _ = paths.query(cand[:, :2])
        ok = cand[dist >= forest.clearance_m + cand[:, 2]][:need]
        kept.append(ok)
        n_kept += ok.shape[0]
    trees = np.concatenate(kept, axis=0) if kept else np.zeros((0, 3))
    if trees.shape[0] < forest.count:
        logger.warning(
            "placed only %d of %d trees clear of the drone paths; lower world.forest.count "
            "or forest.clearance_m, or widen world.area_m",
            trees.shape[0],
            forest.count,
        )
    return np.column_stack([trees, np.full(trees.shape[0], height)])


def make_obstacles(scenario: Scenario, rng: np.random.Generator) -> np.ndarray:
    """All obstacles: explicit cylinders first, then the random forest.

    rng: the forest's own generator (seeded from the scenario).
    Returns (K, 4) [x_m, y_m, radius_m, height_m] [m; W].
    """
    return np.concatenate([explicit_obstacles(scenario), random_trees(scenario, rng)], axis=0)
