"""Joint (6P x 6P) covariance propagation against the per-neighbour blocks."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.geometry import make_pose, propagate_relative, so3_exp
from estimator.propagation import (
    ProcessNoise,
    _transition,
    block_diagonal,
    bound_joint_covariance,
    diagonal_blocks,
    observer_noise,
    propagate_covariance,
    propagate_joint_covariance,
)


def _motion(p: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    T = make_pose(so3_exp(rng.normal(size=(p, 3)) * 0.3), rng.normal(size=(p, 3)) * 5)
    dTi = make_pose(so3_exp(rng.normal(size=3) * 0.05), rng.normal(size=3) * 0.3)
    dTj = make_pose(so3_exp(rng.normal(size=(p, 3)) * 0.05), rng.normal(size=(p, 3)) * 0.3)
    return T, propagate_relative(T, dTi, dTj), dTi, dTj


@pytest.mark.parametrize("observer", [False, True], ids=["ego-variable", "observer-noise"])
def test_joint_propagation_of_independent_blocks_has_the_blocks_of_the_per_block_one(
    observer: bool,
) -> None:
    p = 4
    T, Tn, dTi, dTj = _motion(p)
    a = np.random.default_rng(1).normal(size=(p, 6, 6))
    cov = a @ np.swapaxes(a, 1, 2)
    stale = np.array([False, True, False, False]) if not observer else np.zeros(p, bool)
    noise = ProcessNoise()
    blocks = propagate_covariance(cov, T, Tn, dTi, dTj, noise, stale, observer)
    joint = propagate_joint_covariance(block_diagonal(cov), T, Tn, dTi, dTj, noise, stale, observer)
    np.testing.assert_allclose(diagonal_blocks(joint), blocks, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(joint, joint.T)
    off = joint.copy()
    off[block_diagonal(np.ones((p, 6, 6))) > 0] = 0.0
    # the observer's own noise is common to every neighbour: only then are they correlated
    assert (np.abs(off).max() > 1e-6) == observer


def test_joint_propagation_is_f_c_f_transpose_block_by_block() -> None:
    p = 5
    T, Tn, dTi, dTj = _motion(p, seed=3)
    a = np.random.default_rng(2).normal(size=(6 * p, 6 * p))
    C = a @ a.T
    F, _ = _transition(T, Tn, dTi, dTj)
    Fb = block_diagonal(F)
    zero = ProcessNoise(trans_sigma_m=0.0, rot_sigma_rad=0.0)
    joint = propagate_joint_covariance(C, T, Tn, dTi, dTj, zero, np.zeros(p, bool), False)
    np.testing.assert_allclose(joint, Fb @ C @ Fb.T, rtol=1e-12, atol=1e-9)


def test_bounding_a_joint_covariance_keeps_its_correlations() -> None:
    a = np.random.default_rng(4).normal(size=(12, 12))
    C = a @ a.T
    C[0, 0] = 1e6  # far above the bound
    lo, hi = np.full(6, 1e-3), np.full(6, 10.0)
    B = bound_joint_covariance(C, lo, hi)
    assert np.all(np.diagonal(B) <= 10.0 + 1e-12) and np.all(np.diagonal(B) >= 1e-3 - 1e-15)
    corr = C / np.sqrt(np.outer(np.diagonal(C), np.diagonal(C)))
    corr_b = B / np.sqrt(np.outer(np.diagonal(B), np.diagonal(B)))
    np.testing.assert_allclose(corr_b, corr, atol=1e-12)


def test_observer_noise_is_what_include_observer_adds() -> None:
    p = 4
    T, Tn, dTi, dTj = _motion(p, seed=5)
    a = np.random.default_rng(6).normal(size=(6 * p, 6 * p))
    C, noise, fresh = a @ a.T, ProcessNoise(), np.zeros(p, bool)
    with_obs = propagate_joint_covariance(C, T, Tn, dTi, dTj, noise, fresh, True)
    without = propagate_joint_covariance(C, T, Tn, dTi, dTj, noise, fresh, False)
    np.testing.assert_allclose(without + observer_noise(Tn, noise), with_obs, atol=1e-10)
