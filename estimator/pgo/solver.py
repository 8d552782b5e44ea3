"""Robust relative pose-graph optimization around the reference drone k.

Variables are the P neighbours of k (see :mod:`estimator.pgo.factors` for the
parametrization); k itself is fixed at the origin. The problem is solved with
``scipy.optimize.least_squares`` (analytic Jacobian, assembled from the factor blocks'
Jacobian blocks, :mod:`estimator.pgo.problem`) and a Huber loss applied to the residuals of
the robust factor kinds (every measurement kind), never to priors. scipy's step model
keeps a fraction ``PgoConfig.huber_curvature`` of Huber's second derivative
(:func:`estimator.pgo.robust.masked_huber`).

The posterior covariance is ``inv(J^T J)`` of the final Jacobian with each row scaled by
its IRLS weight sqrt(rho'), so down-weighted outliers also contribute less information.

Three solver paths (``PgoConfig.solver``), the first two ``scipy.optimize.least_squares``:

- ``"preconditioned"`` (default, :mod:`estimator.pgo.whitened`): least_squares runs in
  whitened coordinates ``x = x0 + M y`` with ``M = L^-T`` and ``L L^T`` the robust-weighted
  (IRLS) Gauss-Newton information at x0. The affine change of variables keeps every
  factor and the minimum, and makes the Jacobian in y nearly orthonormal, so the
  trust-region subproblem is solved by a few LSMR iterations ("trf", ``tr_solver="lsmr"``)
  instead of an SVD of the dense Jacobian at each step. The rows of J M are built block
  by block from the rows of M that each factor touches
  (:meth:`estimator.pgo.problem.Problem.varying_times`). It starts after up to
  ``PgoConfig.warm_steps`` robust Gauss-Newton steps, each kept only if it lowers the
  cost: the first at x0, which whitened is one matrix-vector product, the next ones in
  scipy's own step model of the loss (:func:`estimator.pgo.robust.newton_step`, one n x n
  solve each), which is cheaper than a scipy iteration. The initial trust radius: scipy
  starts it at ``|y_start|`` in y (``norm(x0 / x_scale)`` in its scaled units), so the
  length of the warm start; without one (y_start = 0) at ``x_scale``, twice
  ``sqrt(2 cost0)``, the length in y of a Gauss-Newton step that removes the whole cost,
  so the first step is not clipped.
- ``"exact"``: least_squares in x with the exact trust-region solver (an SVD per step).
- ``"gauss-newton"`` (:mod:`estimator.pgo.gauss_newton`): the same model's Gauss-Newton
  steps on dense normal equations (assembled factor by factor, :mod:`estimator.pgo.normal`),
  an IRLS and then a damped step where one does not lower the cost, stopped by
  least_squares' tests measured in the preconditioned path's coordinates; no
  scipy.optimize overhead.

Measured on 16-drone graphs (96 unknowns, about 415 residuals; benchmarks/pgo.py and
docs/performance.md): 2.6 scipy evaluations after the warm steps and about 4.8 ms per
solve (preconditioned, allocator tuned as in the agents) against 25 ms (exact).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from estimator.geometry import so3_exp
from estimator.pgo.gauss_newton import Iterations, solve_gauss_newton
from estimator.pgo.graph import ROBUST_METHODS, PgoConfig, PoseGraph, SolveResult
from estimator.pgo.linalg import Posterior, posterior
from estimator.pgo.problem import Problem
from estimator.pgo.robust import Loss, irls_rows, masked_huber

if TYPE_CHECKING:  # scipy.optimize is loaded by the least_squares paths only (0.2 s)
    from scipy.optimize import OptimizeResult


def solve(graph: PoseGraph, config: PgoConfig | None = None) -> SolveResult:
    """Optimize the graph from x0 = [zero rotation increments, prior translations]."""
    config = config or PgoConfig()
    p = graph.n_vars
    if p == 0:
        z, z3 = np.zeros(0), np.zeros((0, 3))
        return SolveResult(np.zeros((0, 3, 3)), z3, z, z, 0.0, 0, True)
    prob = Problem(graph)
    x0 = np.concatenate([np.zeros((p, 3)), graph.prior_t], axis=1).ravel()
    if prob.ego:
        x0 = np.concatenate([x0, np.zeros(6)])
    huber = (
        masked_huber(prob.robust_mask, config.huber_delta, config.huber_curvature)
        if config.robust
        else None
    )
    res: Iterations | OptimizeResult
    if config.solver == "gauss-newton":
        x, (cov, cov_joint), res = solve_gauss_newton(prob, x0, huber, config)
    elif config.robust and config.method not in ROBUST_METHODS:
        raise ValueError(f"method {config.method!r} cannot use a robust loss; use trf or dogbox")
    elif config.solver == "exact":
        x, (cov, cov_joint), res = _solve_exact(prob, x0, huber, config)
    else:
        from estimator.pgo.whitened import solve_whitened

        x, (cov, cov_joint), res = solve_whitened(prob, x0, huber, config)
    phi, t, _ = prob.unpack(x)
    var = np.diagonal(cov, axis1=1, axis2=2)
    return SolveResult(
        R=graph.prior_R @ so3_exp(phi),
        t=t.copy(),
        var_t=var[:, 3:].mean(axis=1),
        var_r=var[:, :3].mean(axis=1),
        cost=float(res.cost),
        nfev=int(res.nfev),
        success=bool(res.success),
        cov=cov,
        cov_joint=cov_joint,
    )


def _solve_exact(
    prob: Problem, x0: np.ndarray, huber: Loss | None, config: PgoConfig
) -> tuple[np.ndarray, Posterior, OptimizeResult]:
    """least_squares in x with the exact trust-region solver; as :func:`solve_whitened`."""
    from scipy.optimize import least_squares

    res = least_squares(prob.residual, x0, jac=prob.jacobian, **config.least_squares_options(huber))
    J = irls_rows(np.asarray(res.jac), res.fun, prob.robust_mask, config)
    return res.x, posterior(J, prob.g.n_vars, joint=prob.joint), res
