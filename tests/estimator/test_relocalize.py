from __future__ import annotations

import numpy as np

from estimator.geometry import so3_exp
from estimator.relocalize import align_rotation, best_yaw, rotate_view_by


def test_align_rotation_recovers_a_common_rotation_of_the_view() -> None:
    rng = np.random.default_rng(0)
    t_true = rng.uniform(-8, 8, (6, 3)) * np.array([1, 1, 0.2])
    bearings = t_true / np.linalg.norm(t_true, axis=1, keepdims=True)
    bearings = np.vstack([bearings[:4], rng.normal(size=(2, 3))])  # 2 unseen, 2 fakes
    err = so3_exp(np.deg2rad(np.array([4.0, -8.0, 14.0])))
    t_view = t_true @ err.T  # the borrowed view, rotated by err
    R = align_rotation(t_view, bearings)
    fixed = t_view @ R.T
    ang = np.degrees(
        np.arccos(
            np.clip(
                np.sum(
                    fixed
                    / np.linalg.norm(fixed, axis=1, keepdims=True)
                    * t_true
                    / np.linalg.norm(t_true, axis=1, keepdims=True),
                    axis=1,
                ),
                -1,
                1,
            )
        )
    )
    assert ang.max() < 0.5


def test_nothing_to_align_gives_identity() -> None:
    assert best_yaw(np.zeros((0, 3)), np.ones((2, 3))) == 0.0
    assert np.allclose(align_rotation(np.ones((2, 3)), np.zeros((0, 3))), np.eye(3))
    T = np.tile(np.eye(4), (3, 1, 1))
    assert np.allclose(rotate_view_by(T, np.eye(3)), T)


def test_level_keeps_only_yaw() -> None:
    from estimator.relocalize import level

    T = np.tile(np.eye(4), (2, 1, 1))
    T[0, :3, :3] = so3_exp(np.array([0.3, -0.2, 0.0])) @ so3_exp(np.array([0.0, 0.0, 1.0]))
    T[1, :3, 3] = [1.0, 2.0, 3.0]
    out = level(T)
    assert np.allclose(out[:, 2, :3], [0.0, 0.0, 1.0])  # z axis up: no roll or pitch
    assert np.allclose(out[1], T[1])  # translations and level poses untouched
