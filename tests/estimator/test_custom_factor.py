"""A factor kind defined here, outside estimator/pgo/, is solved by both PGOs.

The kind is a unit-weight position prior, r = t_j - p: the block protocol
(:class:`estimator.pgo.FactorBlock`) is all it implements; nothing in the solver, the
posterior or the torch PGO names it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
import torch

from estimator.pgo import (
    POS,
    DetectionFactors,
    FactorBlock,
    FactorEval,
    PgoConfig,
    PoseGraph,
    Variables,
)
from estimator.pgo.solver import solve
from estimator.pgo.torch_factors import TorchVariables
from estimator.pgo.torch_pgo import solve_graph
from tests.helpers import assert_block_jacobians, random_rotations, truth_graph


@dataclass(frozen=True, eq=False)
class PositionPrior(FactorBlock):
    """Unit-weight priors on positions, r = t_j - p [m = sigmas], no Huber loss.

    idx: (N,) variable index j. p: (N, 3) prior position of j [m; k's body frame].
    """

    idx: np.ndarray
    p: np.ndarray
    dim: ClassVar[int] = 3
    layout: ClassVar[tuple[tuple[int, int], ...]] = ((0, POS),)
    reference: ClassVar[tuple[bool, ...]] = (False,)
    robust: ClassVar[bool] = False

    @property
    def variables(self) -> tuple[np.ndarray, ...]:
        return (self.idx,)

    def evaluate(self, v: Variables) -> FactorEval:
        jac = np.broadcast_to(np.eye(3), (self.idx.size, 3, 3))
        return FactorEval(v.position(self.idx) - self.p, (jac,))

    def torch_residual(self, v: TorchVariables) -> torch.Tensor:
        return v.position(self.idx) - v.const(self.p)


class RobustPositionPrior(PositionPrior):
    """The same, with the Huber loss (as every measurement kind of the estimator)."""

    robust: ClassVar[bool] = True


TIGHT = {"tol": 1e-12, "max_nfev": 300}
SOLVERS = ["preconditioned", "exact"]


def _torch_t(g: PoseGraph, huber_delta: float) -> np.ndarray:
    """The torch PGO's positions (P, 3) [m]."""
    x = solve_graph(g, huber_delta=huber_delta, iters=500).numpy()
    out: np.ndarray = x[: 6 * g.n_vars].reshape(-1, 6)[:, 3:]
    return out


def test_the_new_kind_s_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    block = PositionPrior(np.array([0, 2, 2]), rng.normal(size=(3, 3)))
    R0 = random_rotations(rng, 3)
    assert_block_jacobians(block, R0, rng.normal(size=(3, 3)), rng.normal(size=(3, 3)))


@pytest.mark.parametrize("solver", SOLVERS)
def test_scipy_and_torch_reach_the_closed_form(solver: str) -> None:
    """Isotropic priors plus unit-weight position priors: each position is the
    information-weighted mean, its posterior variance 1 / (1 / var_t + count)."""
    rng = np.random.default_rng(1)
    g, _, _ = truth_graph(rng, 3, prior_pos_noise=1.0, prior_var_t=0.5)
    g = PoseGraph(g.prior_R, g.prior_t, g.prior_var_t, g.prior_var_r)  # the priors only
    idx, p = np.array([0, 2, 2]), rng.normal(scale=3.0, size=(3, 3))
    g = g.with_factors(PositionPrior(idx, p))
    count = np.bincount(idx, minlength=3)[:, None]
    sums = np.zeros((3, 3))
    np.add.at(sums, idx, p)
    info = 1.0 / g.prior_var_t[:, None] + count
    want = (g.prior_t / g.prior_var_t[:, None] + sums) / info
    res = solve(g, PgoConfig(solver=solver, **TIGHT))  # Huber on: the kind is not robust
    np.testing.assert_allclose(res.t, want, atol=1e-9)
    np.testing.assert_allclose(res.R, g.prior_R, atol=1e-12)
    np.testing.assert_allclose(res.var_t, 1.0 / info[:, 0], rtol=1e-9)
    np.testing.assert_allclose(_torch_t(g, 2.0), want, atol=1e-9)


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_same_information_as_detections_gives_the_same_minimum(solver: str) -> None:
    """In a graph of every kind with an outlier, robust unit-weight position priors are
    detections of variance 1: the same minimum and posterior, in scipy and in torch."""
    rng = np.random.default_rng(2)
    g, _, t = truth_graph(rng, 4, prior_rot_noise=0.2, prior_pos_noise=0.8, meas_noise=0.05)
    idx = np.array([0, 1, 3, 3])
    p = t[idx] + rng.normal(scale=0.3, size=(4, 3))
    p[2] += [6.0, 0.0, 0.0]  # beyond Huber's threshold
    ours = g.with_factors(RobustPositionPrior(idx, p))
    theirs = g.with_factors(DetectionFactors(idx, p, np.ones(4)))
    a = solve(ours, PgoConfig(solver=solver, **TIGHT))
    b = solve(theirs, PgoConfig(solver=solver, **TIGHT))
    np.testing.assert_allclose(a.t, b.t, atol=1e-9)
    np.testing.assert_allclose(a.R, b.R, atol=1e-9)
    assert a.cost == pytest.approx(b.cost, rel=1e-12)
    assert a.cov is not None and b.cov is not None
    np.testing.assert_allclose(a.cov, b.cov, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(_torch_t(ours, 2.0), a.t, atol=1e-4)
