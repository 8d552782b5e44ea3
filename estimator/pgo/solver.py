"""Robust relative pose-graph optimization around the reference drone k.

Variables are the P neighbours of k (see :mod:`estimator.pgo.factors` for the
parametrization); k itself is fixed at the origin. The problem is solved with
``scipy.optimize.least_squares`` (analytic Jacobian, assembled by blocks) and a Huber loss
applied to detection, range and share residuals only, never to priors. scipy's step model
keeps a fraction ``PgoConfig.huber_curvature`` of Huber's second derivative
(:func:`masked_huber`).

The posterior covariance is ``inv(J^T J)`` of the final Jacobian with each row scaled by
its IRLS weight sqrt(rho'), so down-weighted outliers also contribute less information.

Two solver paths (``PgoConfig.solver``), both ``scipy.optimize.least_squares``:

- ``"preconditioned"`` (default): least_squares runs in whitened coordinates
  ``x = x0 + M y`` with ``M = L^-T`` and ``L L^T`` the robust-weighted (IRLS) Gauss-Newton
  information at x0. The affine change of variables keeps every factor and the minimum,
  and makes the Jacobian in y nearly orthonormal, so the trust-region subproblem is solved
  by a few LSMR iterations ("trf", ``tr_solver="lsmr"``) instead of an SVD of the dense
  Jacobian at each step. The rows of J M are built block by block from the rows of M that
  each factor touches (:meth:`_Problem.varying_times`). It starts after up to
  ``PgoConfig.warm_steps`` robust Gauss-Newton steps, each kept only if it lowers the
  cost: the first at x0, which whitened is one matrix-vector product, the next ones in
  scipy's own step model of the loss (:func:`_newton_step`, one n x n solve each), which
  is cheaper than a scipy iteration. The initial trust radius: scipy starts it at
  ``|y_start|`` in y (``norm(x0 / x_scale)`` in its scaled units), so the length of the
  warm start;
  without one (y_start = 0) at ``x_scale``, twice ``sqrt(2 cost0)``, the length in y of a
  Gauss-Newton step that removes the whole cost, so the first step is not clipped.
- ``"exact"``: least_squares in x with the exact trust-region solver (an SVD per step).

Measured on 16-drone graphs (96 unknowns, about 415 residuals; benchmarks/pgo.py and
docs/performance.md): 2.6 scipy evaluations after the warm steps and about 4.8 ms per
solve (preconditioned, allocator tuned as in the agents) against 25 ms (exact).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import LinAlgError, cholesky, lapack, solve_triangular
from scipy.optimize import OptimizeResult, least_squares

from estimator.geometry import skew, so3_exp, so3_exp_and_right_jacobian
from estimator.pgo.factors import (
    PairRangeEval,
    PointEval,
    RangeEval,
    ShareEval,
    detection_factor,
    pair_range_factor,
    prior_factor,
    range_factor,
    share_factor_at,
)
from estimator.pgo.graph import ROBUST_METHODS, PgoConfig, PoseGraph, SolveResult
from estimator.propagation import block_diagonal, diagonal_blocks

EPS = float(np.finfo(float).eps)  # the floor scipy puts under a robust row scale


def masked_huber(
    mask: np.ndarray, delta: float, curvature: float = 0.0
) -> Callable[[np.ndarray], np.ndarray]:
    """scipy loss callable: Huber (threshold delta on the whitened residual) where mask is True.

    mask: (m,) bool, residuals to robustify. The callable maps z = r^2 (m,) to rho (3, m).
    curvature: the fraction of Huber's second derivative rho'' = -delta / (2 z^1.5) that is
    reported beyond delta, in [0, 1).

    scipy models each step with every Jacobian row scaled by sqrt(rho' + 2 rho'' z), which
    is sqrt((1 - curvature) rho') beyond delta:

    - curvature 0 (rho'' reported as 0, as Ceres does for concave losses): the rows are
      scaled by sqrt(rho'), the IRLS weights. Every step is a reweighted Gauss-Newton step,
      and the iterations converge linearly as the weights settle.
    - curvature 1 (the exact rho''): residuals beyond delta carry no curvature at all, so
      steps from a far prior are slow to converge (measured: 7.3 evaluations on the
      16-drone graphs, against 4.4 with 0).
    - in between, a Newton model of Huber's cost with part of the IRLS curvature kept
      (measured on the 16-drone graphs, docs/performance.md).

    The posterior covariance always uses the IRLS weights (see :func:`_irls_rows`),
    whatever the curvature, so it has no jump at delta.
    """
    if not 0.0 <= curvature < 1.0:
        raise ValueError(f"huber curvature {curvature} outside [0, 1)")

    def loss(z: np.ndarray) -> np.ndarray:
        rho = np.empty((3, z.size))
        rho[0], rho[1], rho[2] = z, 1.0, 0.0
        out = mask & (z > delta * delta)
        zo = z[out]
        sz = np.sqrt(zo)
        rho[0, out] = 2.0 * delta * sz - delta * delta
        rho[1, out] = delta / sz
        if curvature:
            rho[2, out] = -curvature * 0.5 * delta / (zo * sz)
        return rho

    return loss


_Evals = tuple[PointEval, RangeEval, ShareEval, PairRangeEval]


@dataclass(frozen=True)
class _Gathered:
    """Rows of the whitening M (n_x, n) per Jacobian block, see :meth:`_Problem.gather`.

    obs: (3M, n) detection rows of J M (constant). rng: (K, 3, n) M at each ranged t_j.
    phi: (S, 3, n) M at each share's phi_i; dt: (S, 3, n) M at t_j minus M at t_i.
    pa, pb: (Q, 3, n) M at each pair range's two positions.
    """

    obs: np.ndarray
    rng: np.ndarray
    phi: np.ndarray
    dt: np.ndarray
    pa: np.ndarray
    pb: np.ndarray


class _Problem:
    """Residual / Jacobian evaluation for one graph; x = P blocks [phi (3), t (3)]."""

    def __init__(self, g: PoseGraph) -> None:
        self.g = g
        p, m, k, s = g.n_vars, g.obs_idx.size, g.range_idx.size, g.share_src.size
        self.ego = g.ego_sigma is not None
        q = g.pair_src.size
        self.n_res = 6 * p + 3 * m + k + 3 * s + q + (6 if self.ego else 0)
        self.n_x = 6 * p + (6 if self.ego else 0)
        self.sig_r, self.sig_t = np.sqrt(g.prior_var_r), np.sqrt(g.prior_var_t)
        self.sig_o, self.sig_d = np.sqrt(g.obs_var), np.sqrt(g.range_var)
        self.sig_s = np.sqrt(g.share_var)
        o0, r0 = 6 * p, 6 * p + 3 * m
        s0 = r0 + k
        a3 = np.arange(3)
        self.obs_rows = o0 + 3 * np.arange(m)[:, None] + a3
        self.obs_cols = 6 * g.obs_idx[:, None] + 3 + a3
        self.rng_rows = r0 + np.arange(k)
        self.rng_cols = 6 * g.range_idx[:, None] + 3 + a3
        self.sh_rows = s0 + 3 * np.arange(s)[:, None] + a3
        self.sh_phi_cols = 6 * g.share_src[:, None] + a3
        self.sh_ti_cols = self.sh_phi_cols + 3
        self.has_dst = g.share_dst >= 0
        self.sh_tj_cols = 6 * g.share_dst[self.has_dst][:, None] + 3 + a3
        self.pr_rows = 6 * p + 3 * m + k + 3 * s + np.arange(q)
        self.pr_a_cols = 6 * g.pair_src[:, None] + 3 + np.arange(3)
        self.pr_has_b = g.pair_dst >= 0
        self.pr_b_cols = 6 * g.pair_dst[self.pr_has_b][:, None] + 3 + np.arange(3)
        self.sig_pr = np.sqrt(g.pair_var)
        z = np.zeros((0, 3))
        self._no_pairs = PairRangeEval(np.zeros(0), z, z) if q == 0 else None
        self.ego_A = self._ego_jac() if self.ego else np.zeros((p, 6, 6))
        # the joint prior's W = L^-1 for C = L L^T, so W^T W = inv(C)
        C = g.prior_cov_joint
        self.W_joint = None if C is None else _lower_inverse(_cholesky_ridge(C))
        self.J_prior = self._prior_jacobian()
        # rows whose Jacobian depends on x: the measurement factors (priors and ego are fixed);
        # the robust loss applies to exactly these
        self.varying = slice(6 * p, 6 * p + 3 * m + k + 3 * s + q)
        self.robust_mask = np.zeros(self.n_res, dtype=bool)
        self.robust_mask[self.varying] = True
        self._rows, self._cols = self._pattern()
        self._cached: tuple[np.ndarray, _Evals] | None = None

    def _pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns of the x-dependent Jacobian entries, flat, in the order of
        :meth:`_values` (each block broadcast to the shape of its values)."""
        blocks = [
            (self.obs_rows[:, :, None], self.obs_cols[:, None, :]),
            (self.rng_rows[:, None], self.rng_cols),
            (self.sh_rows[:, :, None], self.sh_phi_cols[:, None, :]),
            (self.sh_rows[:, :, None], self.sh_ti_cols[:, None, :]),
            (self.sh_rows[self.has_dst][:, :, None], self.sh_tj_cols[:, None, :]),
            (self.pr_rows[:, None], self.pr_a_cols),
            (self.pr_rows[self.pr_has_b][:, None], self.pr_b_cols),
        ]
        pairs = [np.broadcast_arrays(r, c) for r, c in blocks]
        return (
            np.concatenate([r.ravel() for r, _ in pairs]),
            np.concatenate([c.ravel() for _, c in pairs]),
        )

    def _values(self, x: np.ndarray) -> np.ndarray:
        """The x-dependent Jacobian entries at x, flat, in the order of :meth:`_pattern`."""
        ob, rg, sh, pe = self._evals(x)
        blocks = (
            ob.jac_t,
            rg.jac_t,
            sh.jac_phi_i,
            sh.jac_t_i,
            sh.jac_t_j[self.has_dst],
            pe.jac_a,
            pe.jac_b[self.pr_has_b],
        )
        return np.concatenate([b.ravel() for b in blocks])

    def gather(self, M: np.ndarray) -> _Gathered:
        """The rows of M (n_x, n) that the x-dependent Jacobian blocks multiply, for
        :meth:`varying_times`; constant while M is. The reference drone's rows are zero."""
        M0 = np.concatenate([M, np.zeros((3, M.shape[1]))])
        g = self.g
        ref = M.shape[0] + np.arange(3)  # the zero rows: the target is the reference drone
        tj = np.where(self.has_dst[:, None], 6 * g.share_dst[:, None] + 3 + np.arange(3), ref)
        pb = np.where(self.pr_has_b[:, None], 6 * g.pair_dst[:, None] + 3 + np.arange(3), ref)
        inv_o = 1.0 / self.sig_o
        return _Gathered(
            obs=(M0[self.obs_cols] * inv_o[:, None, None]).reshape(-1, M.shape[1]),
            rng=M0[self.rng_cols],
            phi=M0[self.sh_phi_cols],
            dt=M0[tj] - M0[self.sh_ti_cols],
            pa=M0[self.pr_a_cols],
            pb=M0[pb],
        )

    def varying_times(self, x: np.ndarray, G: _Gathered, out: np.ndarray) -> None:
        """out (varying rows, n) = the x-dependent Jacobian rows at x times M (see
        :meth:`gather`), block by block: a detection's rows are constant, a range's one
        row is (1 x 3) M_t, a share's three are dr/dphi_i M_phi_i + dr/dt_j (M_t_j - M_t_i)
        (dr/dt_i = -dr/dt_j)."""
        _, rg, sh, pe = self._evals(x)
        g = self.g
        m3, k, s3 = 3 * g.obs_idx.size, g.range_idx.size, 3 * g.share_src.size
        n = out.shape[1]
        out[:m3] = G.obs
        out[m3 : m3 + k] = (rg.jac_t[:, None, :] @ G.rng)[:, 0]
        out[m3 + k : m3 + k + s3] = (sh.jac_phi_i @ G.phi + sh.jac_t_j @ G.dt).reshape(-1, n)
        if g.pair_src.size:
            out[m3 + k + s3 :] = (pe.jac_a[:, None, :] @ G.pa + pe.jac_b[:, None, :] @ G.pb)[:, 0]

    def _ego_jac(self) -> np.ndarray:
        """(P, 6, 6) d(prior position T_prior(e)) / de, minus-signed as used in d."""
        g = self.g
        A = np.zeros((g.n_vars, 6, 6))
        A[:, :3, :3] = -np.swapaxes(g.prior_R, 1, 2)
        A[:, 3:, :3] = skew(g.prior_t)
        A[:, 3:, 3:] = -np.eye(3)
        return A

    def _prior_jacobian(self) -> np.ndarray:
        """The (n_res, n_x) Jacobian with only the prior and ego rows filled (constant)."""
        g, p = self.g, self.g.n_vars
        J = np.zeros((self.n_res, self.n_x))
        if self.W_joint is not None:
            W = self.W_joint
            J[: 6 * p, : 6 * p] = W
            if self.ego:
                assert g.ego_sigma is not None
                J[: 6 * p, 6 * p :] = -(W @ self.ego_A.reshape(-1, 6))
                e = np.arange(6)
                J[self.n_res - 6 + e, 6 * p + e] = 1.0 / g.ego_sigma
        elif g.prior_sqrt_info is not None:
            J[: 6 * p, : 6 * p] = block_diagonal(g.prior_sqrt_info)
            if self.ego:
                assert g.ego_sigma is not None
                J[: 6 * p, 6 * p :] = -(g.prior_sqrt_info @ self.ego_A).reshape(-1, 6)
                e = np.arange(6)
                J[self.n_res - 6 + e, 6 * p + e] = 1.0 / g.ego_sigma
        else:
            diag = np.arange(6 * p)
            J[diag, diag] = np.concatenate(
                [
                    np.repeat(1.0 / self.sig_r[:, None], 3, 1),
                    np.repeat(1.0 / self.sig_t[:, None], 3, 1),
                ],
                1,
            ).ravel()
        return J

    def _unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xb = x[: 6 * self.g.n_vars].reshape(-1, 6)
        return xb[:, :3], xb[:, 3:]

    def _evaluate(self, x: np.ndarray) -> _Evals:
        """The measurement factors (the prior is handled apart: it may be a full one)."""
        g = self.g
        phi, t = self._unpack(x)
        t0 = np.concatenate([t, np.zeros((1, 3))])  # row -1: the reference drone, at 0
        src = g.share_src
        dR, Jr = so3_exp_and_right_jacobian(phi)  # once per variable, not per share
        R = g.prior_R @ dR
        return (
            detection_factor(t[g.obs_idx], g.obs_t, self.sig_o),
            range_factor(t[g.range_idx], g.range_m, self.sig_d),
            share_factor_at(R[src], Jr[src], t[src], t0[g.share_dst], g.share_t, self.sig_s),
            self._no_pairs
            if self._no_pairs is not None
            else pair_range_factor(t[g.pair_src], t0[g.pair_dst], g.pair_m, self.sig_pr),
        )

    def _evals(self, x: np.ndarray) -> _Evals:
        """:meth:`_evaluate`, cached for the last x (scipy asks the Jacobian where it
        evaluated the residual last)."""
        if self._cached is not None and np.array_equal(self._cached[0], x):
            return self._cached[1]
        ev = self._evaluate(x)
        self._cached = (x.copy(), ev)
        return ev

    def _full_prior(self, x: np.ndarray) -> np.ndarray:
        """(P, 6) whitened residual of the full-covariance prior (joint or per variable)."""
        phi, t = self._unpack(x)
        d = np.concatenate([phi, t - self.g.prior_t], axis=1)
        if self.ego:
            d = d - (self.ego_A @ x[-6:])
        Wj = self.W_joint
        if Wj is not None:
            joint: np.ndarray = (Wj @ d.ravel()).reshape(-1, 6)
            return joint
        W = self.g.prior_sqrt_info
        assert W is not None
        out: np.ndarray = (W @ d[:, :, None])[:, :, 0]
        return out

    def _prior_residual(self, x: np.ndarray) -> np.ndarray:
        if self.g.prior_sqrt_info is not None or self.W_joint is not None:
            return self._full_prior(x)
        phi, t = self._unpack(x)
        return prior_factor(phi, t, self.g.prior_t, self.sig_r, self.sig_t).residual

    def residual(self, x: np.ndarray) -> np.ndarray:
        ob, rg, sh, pe = self._evals(x)
        prior = self._prior_residual(x)
        parts = [prior.ravel(), ob.residual.ravel(), rg.residual, sh.residual.ravel()]
        parts.append(pe.residual)
        if self.ego:
            assert self.g.ego_sigma is not None
            parts.append(x[-6:] / self.g.ego_sigma)
        return np.concatenate(parts)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """(n_res, n_x) dense Jacobian at x (a new array)."""
        J = self.J_prior.copy()  # the prior (and ego) blocks do not depend on x
        J[self._rows, self._cols] = self._values(x)
        return J


def _posterior(
    J: np.ndarray, p: int, M: np.ndarray | None = None, joint: bool = False
) -> tuple[np.ndarray, np.ndarray | None]:
    """The first p 6 x 6 diagonal blocks of inv(J^T J) (p, 6, 6) and, with ``joint``, its
    whole (6p, 6p) leading part; Cholesky, pseudo-inverse fallback.

    J: (m, n >= 6p). With M (n, n), J is the Jacobian in y (x = x0 + M y) and the result
    is the covariance of x, M inv(J^T J) M^T.
    """
    H = J.T @ J
    n = H.shape[0]
    Mt = np.eye(n) if M is None else M.T
    try:
        # inv(H) = K^-T K^-1 with H = K K^T, so the covariance of x is G^T G, G = K^-1 M^T
        G = solve_triangular(cholesky(H, lower=True), Mt, lower=True)[:, : 6 * p]
        if joint:
            C = G.T @ G
            return diagonal_blocks(C), C
        Gb = G.reshape(n, p, 6)
        out: np.ndarray = np.einsum("kpi,kpj->pij", Gb, Gb)
        return out, None
    except LinAlgError:
        C = (Mt.T @ np.linalg.pinv(H) @ Mt)[: 6 * p, : 6 * p]
        return diagonal_blocks(C), C if joint else None


def solve(graph: PoseGraph, config: PgoConfig | None = None) -> SolveResult:
    """Optimize the graph from x0 = [zero rotation increments, prior translations]."""
    config = config or PgoConfig()
    p = graph.n_vars
    if p == 0:
        z, z3 = np.zeros(0), np.zeros((0, 3))
        return SolveResult(np.zeros((0, 3, 3)), z3, z, z, 0.0, 0, True)
    prob = _Problem(graph)
    joint = prob.W_joint is not None
    x0 = np.concatenate([np.zeros((p, 3)), graph.prior_t], axis=1).ravel()
    if prob.ego:
        x0 = np.concatenate([x0, np.zeros(6)])
    robust = config.robust
    if robust and config.method not in ROBUST_METHODS:
        raise ValueError(f"method {config.method!r} cannot use a robust loss; use trf or dogbox")
    huber = (
        masked_huber(prob.robust_mask, config.huber_delta, config.huber_curvature)
        if robust
        else None
    )
    if config.solver == "exact":
        res = least_squares(
            prob.residual,
            x0,
            jac=prob.jacobian,
            method=config.method,
            loss=huber or "linear",
            max_nfev=config.max_nfev,
            ftol=config.tol,
            xtol=config.tol,
            gtol=config.tol,
        )
        J = _irls_rows(np.asarray(res.jac), res.fun, prob.robust_mask, config)
        x, (cov, cov_joint) = res.x, _posterior(J, p, joint=joint)
    else:
        x, (cov, cov_joint), res = _solve_whitened(prob, x0, huber, config)
    phi, t = prob._unpack(x)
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


def _solve_whitened(
    prob: _Problem,
    x0: np.ndarray,
    huber: Callable[[np.ndarray], np.ndarray] | None,
    config: PgoConfig,
) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray | None], OptimizeResult]:
    """least_squares in y with x = x0 + M y (see the module docstring), started from the
    robust Gauss-Newton step at x0 where that lowers the cost.

    Returns x (n_x,), the posterior (blocks (P, 6, 6), joint (6P, 6P) or None) and scipy's
    result (cost, nfev in y).
    """
    r0 = prob.residual(x0)
    J0 = prob.jacobian(x0)
    cost0, w = _robust(r0, huber)
    Jw = w[:, None] * J0  # the IRLS rows: scaled by sqrt(rho'(r^2)), as scipy scales them
    L = _cholesky_ridge(Jw.T @ Jw)  # the robust Gauss-Newton information at x0, L L^T
    M = _inverse_transpose(L)  # (n_x, n_x) upper triangular, M^T (Jw^T Jw) M = I
    v = prob.varying
    # the prior and ego rows are constant in x, so in y
    JM_head, JM_tail = J0[: v.start] @ M, J0[v.stop :] @ M

    def fun(y: np.ndarray) -> np.ndarray:
        return prob.residual(x0 + M @ y)

    G = prob.gather(M)

    def jac(y: np.ndarray) -> np.ndarray:
        out = np.empty((prob.n_res, prob.n_x))  # new: scipy rescales the Jacobian in place
        out[: v.start], out[v.stop :] = JM_head, JM_tail
        prob.varying_times(x0 + M @ y, G, out[v])
        return out

    # warm start: the robust Gauss-Newton step from x0 costs one matrix-vector product
    # here (whitened, the information is the identity), and a whole iteration in scipy;
    # then up to warm_steps - 1 robust Gauss-Newton steps in scipy's own step model, each
    # kept only if it lowers the cost (a 96 x 96 solve each: cheaper than scipy's loop)
    y_start, cost_start = np.zeros(prob.n_x), cost0
    if config.warm_steps >= 1:
        y1 = -(M.T @ (Jw.T @ (w * r0)))
        r1 = fun(y1)
        cost1, _ = _robust(r1, huber)
        if cost1 < cost0:
            y_start, cost_start = y1, cost1
            for _ in range(config.warm_steps - 1):
                y2 = y_start + _newton_step(r1, jac(y_start), huber)
                r2 = fun(y2)
                cost2, _ = _robust(r2, huber)
                if not cost2 < cost_start:
                    break
                y_start, cost_start, r1 = y2, cost2, r2
    kwargs: dict[str, Any] = {}
    if config.method in ROBUST_METHODS:  # "lm" has no trust-region solver to choose
        # whitened, the step's least-squares problem is well conditioned: LSMR to 1e-4
        # (scipy's 1e-6 took more iterations for the same solution, measured)
        options: dict[str, Any] = {"atol": 1e-4, "btol": 1e-4}
        if config.method == "trf":
            options["regularize"] = False
        kwargs = {"tr_options": options, "tr_solver": "lsmr"}
    res = least_squares(
        fun,
        y_start,
        jac=jac,
        method=config.method,
        loss=huber or "linear",
        # scaled units; the initial radius is |y_start| in y, or x_scale from y = 0 (twice
        # the length of a step removing the whole cost)
        x_scale=max(1.0, 2.0 * np.sqrt(2.0 * cost_start)),
        max_nfev=config.max_nfev,
        ftol=config.tol,
        xtol=config.tol,
        gtol=config.tol,
        **kwargs,
    )
    x = x0 + M @ res.x
    J = _irls_rows(np.asarray(res.jac), res.fun, prob.robust_mask, config)
    joint = prob.W_joint is not None
    return x, _posterior(J, prob.g.n_vars, M, joint), res


def _irls_rows(J: np.ndarray, r: np.ndarray, mask: np.ndarray, config: PgoConfig) -> np.ndarray:
    """The Jacobian (m, n) with IRLS rows, sqrt(rho'(r^2)) J, from scipy's final ``res.jac``.

    scipy scales each row by sqrt(rho' + 2 rho'' z) (:func:`masked_huber`), which is
    sqrt((1 - curvature) rho') beyond delta and 1 within: so the rows beyond delta (at the
    final residuals r (m,), robust ones per mask (m,)) are divided by sqrt(1 - curvature).
    J is scaled in place; with curvature 0 it is returned as it is.
    """
    c, d = config.huber_curvature, config.huber_delta
    if c and config.robust:
        J[mask & (r * r > d * d)] /= np.sqrt(1.0 - c)
    return J


def _newton_step(
    r: np.ndarray, J: np.ndarray, huber: Callable[[np.ndarray], np.ndarray] | None
) -> np.ndarray:
    """The Gauss-Newton step (n,) for residuals r (m,) with Jacobian J (m, n) under the
    loss, in scipy's model of it: rows and residuals scaled as least_squares scales them
    (sqrt(rho' + 2 rho'' z) and rho' / that, z = r^2). Zeros if the system is singular."""
    if huber is not None:
        rho = huber(r * r)
        scale = np.sqrt(np.maximum(rho[1] + 2.0 * rho[2] * r * r, EPS))
        J, r = scale[:, None] * J, rho[1] / scale * r
    try:
        step: np.ndarray = -np.linalg.solve(J.T @ J, J.T @ r)
    except np.linalg.LinAlgError:
        return np.zeros(J.shape[1])
    return step


def _robust(
    r: np.ndarray, huber: Callable[[np.ndarray], np.ndarray] | None
) -> tuple[float, np.ndarray]:
    """The cost 0.5 sum rho(r^2) of residuals r (m,) and the IRLS row weights
    sqrt(rho'(r^2)) (m,); without a loss, 0.5 |r|^2 and ones."""
    if huber is None:
        return 0.5 * float(r @ r), np.ones(r.size)
    rho = huber(r * r)
    return 0.5 * float(np.sum(rho[0])), np.sqrt(rho[1])


def _cholesky_ridge(H: np.ndarray) -> np.ndarray:
    """Lower L with L L^T = H (n, n), plus a tiny ridge if H is singular; the identity if
    even that fails."""
    n = H.shape[0]
    ridge = 0.0
    for _ in range(8):
        try:
            out: np.ndarray = cholesky(H + ridge * np.eye(n), lower=True)
            return out
        except LinAlgError:
            ridge = max(1e-9 * float(np.trace(H)) / n, 10.0 * ridge)
    return np.eye(n)


def _lower_inverse(L: np.ndarray) -> np.ndarray:
    """L^-1 of a lower-triangular L (n, n), itself lower triangular."""
    inv, info = lapack.dtrtri(L, lower=1)
    if info != 0:
        raise LinAlgError(f"dtrtri failed with info {info}")
    out: np.ndarray = inv
    return out


def _inverse_transpose(L: np.ndarray) -> np.ndarray:
    """L^-T of a lower-triangular L (n, n)."""
    return _lower_inverse(L).T


def _whitening(H: np.ndarray) -> np.ndarray:
    """M = L^-T for H = L L^T (n, n), so M^T H M = I; a tiny ridge if H is singular."""
    return _inverse_transpose(_cholesky_ridge(H))
