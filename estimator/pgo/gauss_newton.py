"""The ``"gauss-newton"`` PGO path: robust Gauss-Newton with Levenberg-Marquardt damping.

The same factors, loss and minimum as the least_squares paths (:mod:`estimator.pgo.solver`),
without scipy.optimize: each step solves dense normal equations, n_x x n_x, by one Cholesky
factorization (LAPACK through ``scipy.linalg``), assembled factor by factor
(:mod:`estimator.pgo.normal`). A step is kept only if it lowers the robust cost
0.5 sum rho(r^2). From each point the steps tried are, until one is kept:

1. the Gauss-Newton step in scipy's own model of the masked Huber loss, rows scaled by
   sqrt(rho' + 2 rho'' z), so ``PgoConfig.huber_curvature`` enters as in scipy
   (:func:`estimator.pgo.robust.masked_huber`, :func:`estimator.pgo.robust.newton_step`):
   H = J^T S^2 J, g = J^T (rho' r), dx = -H^-1 g;
2. where a row is beyond delta (else 1. is this step), the IRLS step: rows sqrt(rho') J,
   more curvature beyond delta, so a shorter step (Huber's IRLS quadratic lies above
   its cost);
3. the IRLS step damped, (H + lam diag(H)) dx = -g, lam from 1e-3 doubling (Nielsen's
   rule; a kept damped step lowers lam by up to 3 x, below 1e-7 it is 0 again).

The first step from x0 is the IRLS one, as the preconditioned path's first warm step: from
a far prior most measurement rows are beyond delta, and step 1. overshoots. Measured on
the recorded 4-32 drone graphs (tests/estimator/data): starting with step 1. took 13-19
evaluations on 4-drone graphs (the first step tripled the cost); damping step 1. instead
of falling back to 2. took 12-16 on 8-drone and 12-15 on the hard 32-drone graphs;
as above, 4-6 everywhere.

Stopping follows least_squares' "trf" with ftol = xtol = gtol = ``PgoConfig.tol``, measured
where the default (preconditioned) path measures them, in its whitened coordinates
y = L0^T (x - x0), L0 L0^T the IRLS information at x0 (:mod:`estimator.pgo.whitened`; in x
the xtol test scales with |x|, tens of metres: measured, it saved one evaluation at 16
and 32 drones and left 8-drone solves 0.019 instead of 0.002 posterior sigmas from the
minimum): the gradient in y, L0^-1 g, below gtol; a kept step that lowered the cost by
less than ftol of it with a gain ratio over 0.25; |dy| < xtol (xtol + |y|); or the budget of
``warm_steps + max_nfev`` residual evaluations, the first at x0 (the preconditioned path's
warm steps plus scipy's evaluations after them, so a realtime cap,
``pgo.realtime_max_nfev``, which becomes ``max_nfev``, bounds both alike).

The posterior is the other paths' inv(J^T J) with IRLS rows at the final x
(:func:`estimator.pgo.linalg.posterior_from_information`), from the Jacobian values the
final point's gradient test computed; L0 is also the first step's factor, and the prior
and ego rows' information, constant, is computed once per solve.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import lapack

from estimator.pgo.graph import PgoConfig
from estimator.pgo.linalg import Posterior, cholesky_ridge, posterior_from_information
from estimator.pgo.normal import NormalRows
from estimator.pgo.problem import Problem
from estimator.pgo.robust import EPS, Loss

LAM0 = 1e-3  # the first damping of an IRLS step [fraction of diag(H)]
LAM_MIN = 1e-7  # a kept damped step's lam below this returns to 0
MAX_TRIES = 40  # damped tries from one point (each doubling lam more than the last)


@dataclass(frozen=True)
class Iterations:
    """How the iteration ended: the final robust cost 0.5 sum rho(r^2), the residual
    evaluations (the one at x0 included), and whether a tolerance was met."""

    cost: float
    nfev: int
    success: bool


@dataclass
class _Point:
    """x (n_x,) with its residual r (n_res,), cost and scipy's loss values rho (3, n_res)
    (None without a loss); once linearized, the Jacobian's values V
    (:meth:`NormalRows.values`) and the gradient g (n_x,); the informations (n_x, n_x)
    when first asked for (:meth:`_Model.irls`, :meth:`_Model.curved`)."""

    x: np.ndarray
    r: np.ndarray
    cost: float
    rho: np.ndarray | None = None
    V: tuple[np.ndarray, ...] = ()
    g: np.ndarray = field(default_factory=lambda: np.zeros(0))
    H: np.ndarray | None = None
    Hs: np.ndarray | None = None


class _Model:
    """One problem's robust cost and its quadratic models at a point."""

    def __init__(self, prob: Problem, huber: Loss | None) -> None:
        self.prob, self.huber, self.rows = prob, huber, NormalRows(prob)
        v = prob.varying
        self.J_head, self.J_tail = prob.J_prior[: v.start], prob.J_prior[v.stop :]
        # the prior and ego rows: linear in x, never robust, their information constant
        self.H_const = self.J_head.T @ self.J_head + self.J_tail.T @ self.J_tail

    def point(self, x: np.ndarray) -> _Point:
        """x with its residual and cost (an infinite cost if a residual is not finite)."""
        r = self.prob.residual(x)
        if not np.all(np.isfinite(r)):
            return _Point(x, r, np.inf)
        if self.huber is None:
            return _Point(x, r, 0.5 * float(r @ r))
        rho = self.huber(r * r)
        return _Point(x, r, 0.5 * float(np.sum(rho[0])), rho)

    def linearize(self, pt: _Point) -> None:
        """Fill pt's Jacobian values and gradient J^T (rho' r) at pt.x."""
        v = self.prob.varying
        pt.V, rv = self.rows.values(pt.x), pt.r[v]
        g = pt.r[: v.start] @ self.J_head + pt.r[v.stop :] @ self.J_tail
        pt.g = g + self.rows.gradient(pt.V, rv if pt.rho is None else pt.rho[1, v] * rv)

    def irls(self, pt: _Point) -> np.ndarray:
        """The IRLS information at pt, rows sqrt(rho') J: the posterior's (computed once)."""
        if pt.H is None:
            w = np.ones(pt.r.size) if pt.rho is None else pt.rho[1]
            pt.H = self.H_const + self.rows.information(pt.V, w[self.prob.varying])
        return pt.H

    def curved(self, pt: _Point) -> np.ndarray:
        """scipy's step model at pt, rows sqrt(rho' + 2 rho'' z) J (computed once): the
        IRLS information where no row is beyond delta."""
        if pt.Hs is None:
            v = self.prob.varying
            if pt.rho is None or not np.any(pt.rho[2, v] < 0.0):
                return self.irls(pt)
            rho, rv = pt.rho[:, v], pt.r[v]
            s2 = np.maximum(rho[1] + 2.0 * rho[2] * rv * rv, EPS)
            pt.Hs = self.H_const + self.rows.information(pt.V, s2)
        return pt.Hs


class _Metric:
    """The preconditioned path's coordinates y = L0^T (x - x0), where least_squares
    measures xtol and gtol there (see the module docstring)."""

    def __init__(self, x0: np.ndarray, L0: np.ndarray) -> None:
        self.x0, self.L0 = x0, L0

    def length(self, dx: np.ndarray) -> float:
        """|L0^T dx|, the length in y of a step dx (n_x,)."""
        return float(np.linalg.norm(self.L0.T @ dx))

    def gradient(self, g: np.ndarray) -> float:
        """The largest entry of the gradient g (n_x,) in y, L0^-1 g."""
        gy, _ = lapack.dtrtrs(self.L0, g, lower=1)
        return float(np.max(np.abs(gy), initial=0.0))

    def xtol(self, step: np.ndarray, x: np.ndarray, tol: float) -> bool:
        """least_squares' xtol test in y for a step from x: |dy| < xtol (xtol + |y|)."""
        return self.length(step) < tol * (tol + self.length(x - self.x0))


class _Steps:
    """The steps tried from each point (see the module docstring) and the damping."""

    def __init__(self, model: _Model, metric: _Metric, tol: float) -> None:
        self.model, self.metric, self.tol = model, metric, tol
        self.lam = 0.0

    def _tries(self, pt: _Point, first: bool) -> Iterator[tuple[np.ndarray, float]]:
        """(information, lam) of each step to try from pt, in order (lazily: an
        information is computed only when its step is tried)."""
        model = self.model
        if self.lam == 0.0:
            curved = None if first else model.curved(pt)
            if curved is not None:
                yield curved, 0.0
            if curved is not pt.H:  # the IRLS step differs: beyond delta, or from x0
                yield model.irls(pt), 0.0
        yield from self._damped(pt)

    def _damped(self, pt: _Point) -> Iterator[tuple[np.ndarray, float]]:
        lam, nu = self.lam or LAM0, 2.0
        for _ in range(MAX_TRIES):
            yield self.model.irls(pt), lam
            lam, nu = lam * nu, 2.0 * nu

    def take(self, pt: _Point, budget: int, first: bool) -> tuple[_Point | None, int, int]:
        """Steps from pt until one lowers the cost, within ``budget`` evaluations.

        Returns the kept point (None if none), the evaluations used and least_squares'
        termination status (0: go on; 2 ftol, 3 xtol, 4 both)."""
        used, g = 0, pt.g
        for H, lam in self._tries(pt, first):
            if used >= budget:
                break
            step = _solve(H, g, lam, self.metric.L0 if first and lam == 0.0 else None)
            if step is None:
                continue
            new = self.model.point(pt.x + step)
            used += 1
            xtol = self.metric.xtol(step, pt.x, self.tol)
            if not new.cost < pt.cost:
                if xtol:
                    return None, used, 3
                continue
            predicted = -float(g @ step) - 0.5 * float(step @ H @ step)
            ratio = (pt.cost - new.cost) / predicted if predicted > 0.0 else 0.0
            lam *= max(1.0 / 3.0, 1.0 - (2.0 * ratio - 1.0) ** 3)
            self.lam = lam if lam >= LAM_MIN else 0.0
            ftol = pt.cost - new.cost < self.tol * pt.cost and ratio > 0.25
            return new, used, _STATUS[ftol, xtol]
        return None, used, 0


_STATUS = {(False, False): 0, (True, False): 2, (False, True): 3, (True, True): 4}
"""least_squares' termination status after a kept step, by (ftol met, xtol met)."""


def solve_gauss_newton(
    prob: Problem, x0: np.ndarray, huber: Loss | None, config: PgoConfig
) -> tuple[np.ndarray, Posterior, Iterations]:
    """Minimize the robust cost from x0 (n_x,) (see the module docstring).

    Returns x (n_x,), the posterior (blocks (P, 6, 6), joint (6P, 6P) or None) and how
    the iteration ended.
    """
    model = _Model(prob, huber)
    pt = model.point(x0)
    model.linearize(pt)
    metric = _Metric(x0, cholesky_ridge(model.irls(pt)))  # also the first step's factor
    steps, budget = _Steps(model, metric, config.tol), config.warm_steps + config.max_nfev
    nfev, status = 1, 0
    while nfev < budget and not status:
        if metric.gradient(pt.g) < config.tol:
            status = 1
            break
        new, used, status = steps.take(pt, budget - nfev, first=nfev == 1)
        nfev += used
        if new is None:  # no step lowered the cost: out of budget, or xtol
            break
        pt = new
        model.linearize(pt)
    cov = posterior_from_information(model.irls(pt), prob.g.n_vars, prob.joint)
    return pt.x, cov, Iterations(pt.cost, nfev, status > 0)


def _solve(H: np.ndarray, g: np.ndarray, lam: float, L: np.ndarray | None) -> np.ndarray | None:
    """The step (n,) solving (H + lam diag(H)) dx = -g, with L (n, n) the lower Cholesky
    factor of H where given; None if the matrix is not positive definite."""
    if L is None:
        A = H + np.diag(lam * np.maximum(np.diagonal(H), EPS)) if lam else H
        L, info = lapack.dpotrf(A, lower=1, clean=0)
        if info != 0:
            return None
    dx, info = lapack.dpotrs(L, g, lower=1)
    if info != 0 or not np.all(np.isfinite(dx)):
        return None
    step: np.ndarray = -dx
    return step
