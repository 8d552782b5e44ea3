"""The preconditioned PGO path: least_squares in whitened coordinates x = x0 + M y.

M = L^-T with L L^T the robust-weighted (IRLS) Gauss-Newton information at x0 (see the
module docstring of :mod:`estimator.pgo.solver`): whitened, the information is the
identity, so the first robust Gauss-Newton step is one matrix-vector product and the
trust-region subproblems are solved by a few LSMR iterations.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.optimize import OptimizeResult, least_squares

from estimator.pgo.graph import ROBUST_METHODS, PgoConfig
from estimator.pgo.linalg import Posterior, cholesky_ridge, inverse_transpose, posterior
from estimator.pgo.problem import Problem
from estimator.pgo.robust import Loss, irls_rows, newton_step, robust_cost


class WhitenedProblem:
    """The residual and Jacobian in y of a :class:`Problem`, with x = x0 + M y.

    x0: (n_x,) the linearization point. M: (n_x, n_x) upper triangular. J0: (n_res, n_x)
    the Jacobian at x0, whose constant rows (priors, ego) are multiplied by M once.
    """

    def __init__(self, prob: Problem, x0: np.ndarray, M: np.ndarray, J0: np.ndarray) -> None:
        self.prob, self.x0, self.M = prob, x0, M
        v = prob.varying
        self.head, self.tail = J0[: v.start] @ M, J0[v.stop :] @ M
        self.G = prob.gather(M)

    def x(self, y: np.ndarray) -> np.ndarray:
        """(n_x,) the x of y."""
        out: np.ndarray = self.x0 + self.M @ y
        return out

    def fun(self, y: np.ndarray) -> np.ndarray:
        """(n_res,) the residuals at y."""
        return self.prob.residual(self.x(y))

    def jac(self, y: np.ndarray) -> np.ndarray:
        """(n_res, n_x) the Jacobian in y at y, J(x) M (a new array: scipy rescales the
        Jacobian in place)."""
        prob, v = self.prob, self.prob.varying
        out = np.empty((prob.n_res, prob.n_x))
        out[: v.start], out[v.stop :] = self.head, self.tail
        prob.varying_times(self.x(y), self.G, out[v])
        return out


def solve_whitened(
    prob: Problem, x0: np.ndarray, huber: Loss | None, config: PgoConfig
) -> tuple[np.ndarray, Posterior, OptimizeResult]:
    """least_squares in y with x = x0 + M y (see the module docstring), started from the
    robust Gauss-Newton step at x0 where that lowers the cost.

    Returns x (n_x,), the posterior (blocks (P, 6, 6), joint (6P, 6P) or None) and scipy's
    result (cost, nfev in y).
    """
    r0 = prob.residual(x0)
    J0 = prob.jacobian(x0)
    cost0, w = robust_cost(r0, huber)
    Jw = w[:, None] * J0  # the IRLS rows: scaled by sqrt(rho'(r^2)), as scipy scales them
    L = cholesky_ridge(Jw.T @ Jw)  # the robust Gauss-Newton information at x0, L L^T
    M = inverse_transpose(L)  # (n_x, n_x) upper triangular, M^T (Jw^T Jw) M = I
    wp = WhitenedProblem(prob, x0, M, J0)
    y_start, cost_start = np.zeros(prob.n_x), cost0
    if config.warm_steps >= 1:
        y1 = -(M.T @ (Jw.T @ (w * r0)))  # whitened, the step is one product
        y_start, cost_start = _warm_start(wp, y1, cost0, huber, config.warm_steps)
    res = least_squares(
        wp.fun,
        y_start,
        jac=wp.jac,
        # scaled units; the initial radius is |y_start| in y, or x_scale from y = 0 (twice
        # the length of a step removing the whole cost)
        x_scale=max(1.0, 2.0 * np.sqrt(2.0 * cost_start)),
        **config.least_squares_options(huber),
        **_lsmr_options(config),
    )
    J = irls_rows(np.asarray(res.jac), res.fun, prob.robust_mask, config)
    return wp.x(res.x), posterior(J, prob.g.n_vars, M, prob.joint), res


def _warm_start(
    wp: WhitenedProblem, y1: np.ndarray, cost0: float, huber: Loss | None, steps: int
) -> tuple[np.ndarray, float]:
    """The warm start y (n_x,) and its cost: the robust Gauss-Newton step y1 from y = 0
    (a whole iteration in scipy), then up to steps - 1 robust Gauss-Newton steps in scipy's
    own step model, each kept only if it lowers the cost (an n_x x n_x solve each: cheaper
    than scipy's loop); y = 0 if y1 does not lower cost0."""
    r1 = wp.fun(y1)
    cost1, _ = robust_cost(r1, huber)
    if not cost1 < cost0:
        return np.zeros(y1.size), cost0
    y_start, cost_start = y1, cost1
    for _ in range(steps - 1):
        y2 = y_start + newton_step(r1, wp.jac(y_start), huber)
        r2 = wp.fun(y2)
        cost2, _ = robust_cost(r2, huber)
        if not cost2 < cost_start:
            break
        y_start, cost_start, r1 = y2, cost2, r2
    return y_start, cost_start


def _lsmr_options(config: PgoConfig) -> dict[str, Any]:
    """least_squares' trust-region solver settings: LSMR to 1e-4 for trf / dogbox (whitened,
    the step's least-squares problem is well conditioned; scipy's 1e-6 took more
    iterations for the same solution, measured); none for "lm", which has no choice."""
    if config.method not in ROBUST_METHODS:
        return {}
    options: dict[str, Any] = {"atol": 1e-4, "btol": 1e-4}
    if config.method == "trf":
        options["regularize"] = False
    return {"tr_options": options, "tr_solver": "lsmr"}
