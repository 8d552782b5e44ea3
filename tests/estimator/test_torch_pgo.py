"""The differentiable torch PGO reaches the scipy PGO's solution on the same graph."""

from __future__ import annotations

import numpy as np
import torch

from estimator.geometry import so3_exp
from estimator.pgo import (
    DetectionFactors,
    PairRangeFactors,
    PgoConfig,
    PoseGraph,
    RangeFactors,
    ShareFactors,
    solve,
)
from estimator.pgo.block import Variables
from estimator.pgo.problem import Problem
from estimator.pgo.torch_factors import TorchVariables
from estimator.pgo.torch_pgo import TorchGraph, graph_residual, solve_graph, solve_positions
from tests.helpers import every_kind, random_rotations


def _graph(rng: np.random.Generator) -> PoseGraph:
    """A 6-neighbour graph with every factor kind: full priors, ego, detections (one an
    outlier in Huber's linear region), ranges, shares (some of the reference) and pairs."""
    p = 6
    R_true = so3_exp(rng.normal(size=(p, 3)) * 0.5)
    t_true = rng.normal(size=(p, 3)) * 4.0
    R = R_true @ so3_exp(rng.normal(size=(p, 3)) * 0.03)
    t = t_true + rng.normal(size=(p, 3)) * 0.3
    A = rng.normal(size=(p, 6, 6)) * 0.05
    cov = A @ A.transpose(0, 2, 1) + np.diag([0.003] * 3 + [0.1] * 3)
    W = np.linalg.cholesky(np.linalg.inv(cov)).transpose(0, 2, 1)
    m = np.array([0, 2, 3])
    z_obs = t_true[m] + rng.normal(size=(3, 3)) * 0.05
    z_obs[1] += [1.5, 0.0, 0.0]  # an outlier
    k = np.array([0, 1, 4, 5])
    src, dst = np.array([0, 0, 1, 2, 3, 4]), np.array([1, -1, 2, -1, 0, 5])
    t_dst = np.where(dst[:, None] >= 0, t_true[np.maximum(dst, 0)], 0.0)
    z_sh = (
        np.einsum("sba,sb->sa", R_true[src], t_dst - t_true[src]) + rng.normal(size=(6, 3)) * 0.05
    )
    pa, pb = np.array([1, 2]), np.array([3, -1])
    t_b = np.where(pb[:, None] >= 0, t_true[np.maximum(pb, 0)], 0.0)
    d = np.linalg.norm(t_true[k], axis=1) + rng.normal(size=4) * 0.05
    return PoseGraph(
        R, t, np.full(p, 0.1), np.full(p, 0.003),
        factors=(
            DetectionFactors(m, z_obs, np.full(3, 0.0025)),
            RangeFactors(k, d, np.full(4, 0.0025)),
            ShareFactors(src, dst, z_sh, np.full(6, 0.0025)),
            PairRangeFactors(
                pa, pb, np.linalg.norm(t_b - t_true[pa], axis=1), np.full(2, 0.0025)
            ),
        ),
        prior_sqrt_info=W, ego_sigma=np.array([0.005] * 3 + [0.03] * 3),
    )  # fmt: skip


def test_torch_residuals_equal_the_scipy_residuals() -> None:
    g = _graph(np.random.default_rng(0))
    x = np.random.default_rng(1).normal(size=6 * g.n_vars + 6) * 0.1
    ours = graph_residual(TorchGraph.from_graph(g), torch.as_tensor(x)).numpy()
    np.testing.assert_allclose(ours, Problem(g).residual(x), atol=1e-12)


def test_every_kind_s_torch_residual_equals_its_numpy_residual() -> None:
    rng = np.random.default_rng(3)
    p = 4
    R0 = random_rotations(rng, p)
    phi, t = rng.normal(scale=0.5, size=(p, 3)), rng.normal(scale=4.0, size=(p, 3))
    tv = TorchVariables(*(torch.as_tensor(a) for a in (R0, phi, t)))
    for block in every_kind(rng, p):
        want = block.evaluate(Variables(R0, phi, t)).residual
        np.testing.assert_allclose(block.torch_residual(tv).numpy(), want, atol=1e-12)


def test_torch_pgo_reaches_the_scipy_solution() -> None:
    for seed in range(3):
        g = _graph(np.random.default_rng(seed))
        ref = solve(g, PgoConfig(huber_delta=2.0, max_nfev=1000, tol=1e-15))
        x = solve_graph(g, huber_delta=2.0, iters=2000).numpy()
        xb = x[: 6 * g.n_vars].reshape(-1, 6)
        np.testing.assert_allclose(xb[:, 3:], ref.t, atol=1e-4)
        np.testing.assert_allclose(g.prior_R @ so3_exp(xb[:, :3]), ref.R, atol=1e-4)


def test_batched_position_pgo_reaches_the_scipy_solution_and_has_gradients() -> None:
    rng = np.random.default_rng(5)
    p = 5
    tp = rng.normal(size=(p, 3)) * 5.0
    z = tp + rng.normal(size=(p, 3)) * 0.5
    d = np.linalg.norm(tp, axis=1) + rng.normal(size=p) * 0.3
    obs = np.array([True, True, False, True, True])
    rng_ok = np.array([True, False, True, True, False])
    g = PoseGraph(
        np.tile(np.eye(3), (p, 1, 1)), tp, np.full(p, 0.25), np.full(p, 0.01),
        factors=(
            DetectionFactors(np.flatnonzero(obs), z[obs], np.full(4, 0.04)),
            RangeFactors(np.flatnonzero(rng_ok), d[rng_ok], np.full(3, 0.0025)),
        ),
    )  # fmt: skip
    ref = solve(g, PgoConfig(huber_delta=2.0, max_nfev=1000, tol=1e-15))
    zt = torch.as_tensor(z, dtype=torch.float64).requires_grad_(True)
    out = solve_positions(
        torch.as_tensor(tp), torch.full((p,), 0.5, dtype=torch.float64), zt,
        torch.full((p,), 0.2, dtype=torch.float64), torch.as_tensor(obs),
        torch.as_tensor(d), 0.05, torch.as_tensor(rng_ok), huber_delta=2.0, iters=50,
    )  # fmt: skip
    np.testing.assert_allclose(out.detach().numpy(), ref.t, atol=1e-4)
    out.sum().backward()
    assert zt.grad is not None
    assert np.abs(zt.grad.numpy()[obs]).sum() > 0 and np.all(zt.grad.numpy()[~obs] == 0)
