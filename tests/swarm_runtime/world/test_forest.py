"""Obstacles: explicit cylinders, random trees in the area, clearance from drone paths."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from swarm_runtime.scenario import Scenario
from swarm_runtime.world.forest import forest_bounds, make_obstacles, path_samples_xy


def _scenario(count: int = 60, clearance: float = 1.0, **world: object) -> Scenario:
    return Scenario.model_validate(
        {
            "duration_s": 10,
            "world": {
                "forest": {"count": count, "radius_m": [0.2, 0.3], "clearance_m": clearance},
                **world,
            },
        }
    )


def test_explicit_obstacles_come_first() -> None:
    sc = _scenario(obstacles=[{"x_m": 1.0, "y_m": 2.0, "radius_m": 0.5, "height_m": 4.0}])
    obs = make_obstacles(sc, np.random.default_rng(0))
    assert obs.shape == (61, 4)
    np.testing.assert_array_equal(obs[0], [1.0, 2.0, 0.5, 4.0])


def test_trees_lie_in_the_area_with_configured_radius_and_height() -> None:
    sc = _scenario(area_m=[40.0, 20.0, 3.0])
    obs = make_obstacles(sc, np.random.default_rng(1))
    x0, x1, y0, y1 = forest_bounds(sc)
    assert (x0, x1, y0, y1) == (-20.0, 20.0, -10.0, 10.0)
    assert np.all((obs[:, 0] >= x0) & (obs[:, 0] <= x1))
    assert np.all((obs[:, 1] >= y0) & (obs[:, 1] <= y1))
    assert np.all((obs[:, 2] >= 0.2) & (obs[:, 2] <= 0.3))
    np.testing.assert_array_equal(obs[:, 3], 3.0)


def test_trees_keep_clearance_from_every_drone_path() -> None:
    sc = _scenario(count=150, clearance=1.0)
    obs = make_obstacles(sc, np.random.default_rng(2))
    path = path_samples_xy(sc)
    gap = np.linalg.norm(path[:, None, :] - obs[None, :, :2], axis=-1) - obs[None, :, 2]
    assert gap.min() >= 1.0


def test_same_seed_same_forest_other_seed_other_forest() -> None:
    sc = _scenario()
    a = make_obstacles(sc, np.random.default_rng(3))
    b = make_obstacles(sc, np.random.default_rng(3))
    c = make_obstacles(sc, np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_no_forest_gives_empty_or_explicit_only() -> None:
    assert make_obstacles(_scenario(count=0), np.random.default_rng(0)).shape == (0, 4)


def test_impossible_clearance_places_fewer_trees_and_warns(
    caplog: pytest.LogCaptureFixture,
) -> None:
    sc = _scenario(count=5, clearance=40.0)
    with caplog.at_level(logging.WARNING, logger="swarm_runtime.world.forest"):
        obs = make_obstacles(sc, np.random.default_rng(0))
    assert obs.shape == (0, 4)
    assert "placed only 0 of 5 trees" in caplog.text
