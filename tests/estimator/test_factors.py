"""Every factor's analytic Jacobian against central finite differences (seeded), as
functions and as the blocks of each factor kind."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from estimator.geometry import so3_exp
from estimator.pgo.factors import detection_factor, prior_factor, range_factor, share_factor
from tests.helpers import (
    assert_block_jacobians,
    assert_jacobian_close,
    every_kind,
    numeric_jacobian,
    random_rotations,
)


def _block_fd(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray) -> np.ndarray:
    """Per-factor numeric Jacobians: x (N, 3) -> (N, m, 3) with f: (N, 3) -> (N, m)."""
    n = x.shape[0]
    out = []
    for k in range(n):

        def fk(xk: np.ndarray, k: int = k) -> np.ndarray:
            xx = x.copy()
            xx[k] = xk
            return np.reshape(f(xx)[k], -1)

        out.append(numeric_jacobian(fk, x[k]))
    return np.stack(out)


def test_prior_factor_residual_and_jacobian() -> None:
    rng = np.random.default_rng(0)
    p = 4
    phi, t, t_prior = rng.normal(size=(3, p, 3))
    sigma_r, sigma_t = rng.uniform(0.05, 2.0, size=(2, p))
    ev = prior_factor(phi, t, t_prior, sigma_r, sigma_t)
    assert ev.residual.shape == (p, 6)
    np.testing.assert_allclose(ev.residual[:, :3], phi / sigma_r[:, None])
    np.testing.assert_allclose(ev.residual[:, 3:], (t - t_prior) / sigma_t[:, None])
    x = np.concatenate([phi, t], axis=1)

    def f(xx: np.ndarray) -> np.ndarray:
        xb = xx.reshape(p, 6)
        return prior_factor(xb[:, :3], xb[:, 3:], t_prior, sigma_r, sigma_t).residual

    assert_jacobian_close(np.diag(ev.jac_diag.ravel()), numeric_jacobian(f, x.ravel()))


def test_detection_factor_residual_and_jacobian() -> None:
    rng = np.random.default_rng(1)
    t, z = rng.normal(scale=4.0, size=(2, 5, 3))
    sigma = rng.uniform(0.05, 1.0, 5)
    ev = detection_factor(t, z, sigma)
    np.testing.assert_allclose(ev.residual, (t - z) / sigma[:, None])
    assert ev.jac_t.shape == (5, 3, 3)
    num = _block_fd(lambda tt: detection_factor(tt, z, sigma).residual, t)
    for k in range(5):
        assert_jacobian_close(ev.jac_t[k], num[k])


def test_range_factor_residual_and_jacobian() -> None:
    rng = np.random.default_rng(2)
    t = rng.normal(scale=4.0, size=(6, 3))
    d = rng.uniform(0.5, 8.0, 6)
    sigma = rng.uniform(0.05, 1.0, 6)
    ev = range_factor(t, d, sigma)
    np.testing.assert_allclose(ev.residual, (np.linalg.norm(t, axis=1) - d) / sigma)
    assert ev.jac_t.shape == (6, 3)
    num = _block_fd(lambda tt: range_factor(tt, d, sigma).residual[:, None], t)
    for k in range(6):
        assert_jacobian_close(ev.jac_t[k][None], num[k])


def _share_inputs(rng: np.random.Generator, s: int) -> tuple[np.ndarray, ...]:
    R0 = random_rotations(rng, s)
    phi = rng.normal(scale=0.6, size=(s, 3))  # well away from 0 so Jr(phi) != I matters
    t_i, t_j, z = rng.normal(scale=4.0, size=(3, s, 3))
    t_j[0] = 0.0  # target is the reference drone k
    sigma = rng.uniform(0.05, 1.0, s)
    return R0, phi, t_i, t_j, z, sigma


def test_share_factor_residual() -> None:
    R0, phi, t_i, t_j, z, sigma = _share_inputs(np.random.default_rng(3), 5)
    ev = share_factor(R0, phi, t_i, t_j, z, sigma)
    R_i = R0 @ so3_exp(phi)
    for k in range(5):
        expected = (z[k] - R_i[k].T @ (t_j[k] - t_i[k])) / sigma[k]
        np.testing.assert_allclose(ev.residual[k], expected, atol=1e-12)


def test_share_factor_jacobians() -> None:
    R0, phi, t_i, t_j, z, sigma = _share_inputs(np.random.default_rng(4), 7)
    ev = share_factor(R0, phi, t_i, t_j, z, sigma)
    num_phi = _block_fd(lambda v: share_factor(R0, v, t_i, t_j, z, sigma).residual, phi)
    num_ti = _block_fd(lambda v: share_factor(R0, phi, v, t_j, z, sigma).residual, t_i)
    num_tj = _block_fd(lambda v: share_factor(R0, phi, t_i, v, z, sigma).residual, t_j)
    for k in range(7):
        assert_jacobian_close(ev.jac_phi_i[k], num_phi[k])
        assert_jacobian_close(ev.jac_t_i[k], num_ti[k])
        assert_jacobian_close(ev.jac_t_j[k], num_tj[k])


def test_share_factor_jacobian_at_zero_increment() -> None:
    R0, phi, t_i, t_j, z, sigma = _share_inputs(np.random.default_rng(5), 3)
    phi = np.zeros_like(phi)
    ev = share_factor(R0, phi, t_i, t_j, z, sigma)
    num_phi = _block_fd(lambda v: share_factor(R0, v, t_i, t_j, z, sigma).residual, phi)
    for k in range(3):
        assert_jacobian_close(ev.jac_phi_i[k], num_phi[k])


def test_factors_accept_zero_factors() -> None:
    z3, z = np.zeros((0, 3)), np.zeros(0)
    assert prior_factor(z3, z3, z3, z, z).residual.shape == (0, 6)
    assert detection_factor(z3, z3, z).jac_t.shape == (0, 3, 3)
    assert range_factor(z3, z, z).jac_t.shape == (0, 3)
    ev = share_factor(np.zeros((0, 3, 3)), z3, z3, z3, z3, z)
    assert ev.residual.shape == (0, 3) and ev.jac_phi_i.shape == (0, 3, 3)


@pytest.mark.parametrize("kind", range(4), ids=["detection", "range", "share", "pair"])
def test_every_kind_s_jacobian_blocks_match_finite_differences(kind: int) -> None:
    rng = np.random.default_rng(10 + kind)
    p = 4
    block = every_kind(rng, p)[kind]
    R0 = random_rotations(rng, p)
    phi, t = rng.normal(scale=0.5, size=(p, 3)), rng.normal(scale=4.0, size=(p, 3))
    assert_block_jacobians(block, R0, phi, t)
