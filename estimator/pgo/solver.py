"""Robust relative pose-graph optimization around the reference drone k.

Variables are the P neighbours of k (see :mod:`estimator.pgo.factors` for the
parametrization); k itself is fixed at the origin. The problem is solved with
``scipy.optimize.least_squares`` (dense analytic Jacobian, assembled by block placement) and a
Huber loss applied to detection, range and share residuals only, never to priors.

The posterior covariance is ``inv(J^T J)`` of the final *robust-weighted* Jacobian returned by
scipy (``res.jac``), so down-weighted outliers also contribute less information.

Two solver paths (``PgoConfig.solver``), both ``scipy.optimize.least_squares``:

- ``"preconditioned"`` (default): least_squares runs in whitened coordinates
  ``x = x0 + M y`` with ``M = L^-T`` and ``L L^T`` the robust-weighted Gauss-Newton
  information at x0. The affine change of variables keeps every factor and the minimum,
  and makes the Jacobian in y nearly orthonormal, so the trust-region subproblem is solved
  by a few LSMR iterations ("trf", ``tr_solver="lsmr"``) instead of an SVD of the dense
  Jacobian at each step. The initial trust radius (``x_scale``) is twice
  ``sqrt(2 cost0)``, the length in y of a Gauss-Newton step that removes the whole cost,
  so the first step is not clipped (measured: with once that bound the first step left
  twice the final cost on 16-drone graphs; with twice it, about 1.1 x).
- ``"exact"``: least_squares in x with the exact trust-region solver (an SVD per step).

Measured on 16-drone graphs (96 unknowns, about 440 residuals, 5-6 evaluations;
benchmarks/frame.py and docs/performance.md): about 9 ms (preconditioned) against 16-20 ms
(exact) per solve, side by side.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.linalg import LinAlgError, cholesky, solve_triangular
from scipy.optimize import OptimizeResult, least_squares
from scipy.sparse import csr_matrix

from estimator.geometry import right_jacobian, skew, so3_exp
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


def masked_huber(mask: np.ndarray, delta: float) -> Callable[[np.ndarray], np.ndarray]:
    """scipy loss callable: Huber (threshold delta on the whitened residual) where mask is True.

    mask: (m,) bool, residuals to robustify. The callable maps z = r^2 (m,) to rho (3, m).

    rho[2] (the second derivative) is reported as 0, as Ceres does for concave losses:
    scipy scales each Jacobian row by sqrt(rho' + 2 rho'' z), which is exactly 0 in Huber's
    linear region, so every residual beyond delta would carry no curvature (slow trust-region
    convergence from a far prior) and no information in the posterior covariance (a jump
    at delta). With rho'' = 0 the rows are scaled by sqrt(rho') (IRLS weights).
    """

    def loss(z: np.ndarray) -> np.ndarray:
        rho = np.empty((3, z.size))
        rho[0], rho[1], rho[2] = z, 1.0, 0.0
        out = mask & (z > delta * delta)
        sz = np.sqrt(z[out])
        rho[0, out] = 2.0 * delta * sz - delta * delta
        rho[1, out] = delta / sz
        return rho

    return loss


_Evals = tuple[PointEval, RangeEval, ShareEval, PairRangeEval]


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
        self.ego_A = self._ego_jac() if self.ego else np.zeros((p, 6, 6))
        self.J_prior = self._prior_jacobian()
        # rows whose Jacobian depends on x: the measurement factors (priors and ego are fixed);
        # the robust loss applies to exactly these
        self.varying = slice(6 * p, 6 * p + 3 * m + k + 3 * s + q)
        self.robust_mask = np.zeros(self.n_res, dtype=bool)
        self.robust_mask[self.varying] = True
        self._rows, self._cols = self._pattern()
        order = np.lexsort((self._cols, self._rows))  # CSR order: by row, then column
        self._csr_order = order
        n_rows = self.varying.stop - self.varying.start
        indptr = np.searchsorted(self._rows[order] - self.varying.start, np.arange(n_rows + 1))
        self._sparse = csr_matrix(
            (np.zeros(order.size), self._cols[order], indptr), shape=(n_rows, self.n_x)
        )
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

    def varying_sparse(self, x: np.ndarray) -> csr_matrix:
        """The Jacobian rows ``varying`` at x as CSR (shared; valid until the next call)."""
        self._sparse.data[:] = self._values(x)[self._csr_order]
        return self._sparse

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
        if g.prior_sqrt_info is not None:
            blk = 6 * np.arange(p)[:, None] + np.arange(6)
            J[blk[:, :, None], blk[:, None, :]] = g.prior_sqrt_info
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
        t_dst = np.zeros((g.share_src.size, 3))
        t_dst[self.has_dst] = t[g.share_dst[self.has_dst]]
        src = g.share_src
        t_b = np.zeros((g.pair_src.size, 3))
        t_b[self.pr_has_b] = t[g.pair_dst[self.pr_has_b]]
        R, Jr = g.prior_R @ so3_exp(phi), right_jacobian(phi)  # once per variable
        return (
            detection_factor(t[g.obs_idx], g.obs_t, self.sig_o),
            range_factor(t[g.range_idx], g.range_m, self.sig_d),
            share_factor_at(R[src], Jr[src], t[src], t_dst, g.share_t, self.sig_s),
            pair_range_factor(t[g.pair_src], t_b, g.pair_m, self.sig_pr),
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
        """(P, 6) whitened residual of the full-covariance prior."""
        W = self.g.prior_sqrt_info
        assert W is not None
        phi, t = self._unpack(x)
        d = np.concatenate([phi, t - self.g.prior_t], axis=1)
        if self.ego:
            d = d - (self.ego_A @ x[-6:])
        out: np.ndarray = (W @ d[:, :, None])[:, :, 0]
        return out

    def _prior_residual(self, x: np.ndarray) -> np.ndarray:
        if self.g.prior_sqrt_info is not None:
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


def _covariance_blocks(J: np.ndarray, p: int, M: np.ndarray | None = None) -> np.ndarray:
    """The first p 6 x 6 diagonal blocks of inv(J^T J); Cholesky, pseudo-inverse fallback.

    J: (m, n >= 6p) -> (p, 6, 6). With M (n, n), J is the Jacobian in y (x = x0 + M y)
    and the blocks are those of the covariance of x, M inv(J^T J) M^T.
    """
    H = J.T @ J
    n = H.shape[0]
    Mt = np.eye(n) if M is None else M.T
    try:
        # inv(H) = K^-T K^-1 with H = K K^T, so the covariance of x is G^T G, G = K^-1 M^T
        G = solve_triangular(cholesky(H, lower=True), Mt, lower=True)
        Gb = G[:, : 6 * p].reshape(n, p, 6)
        out: np.ndarray = np.einsum("kpi,kpj->pij", Gb, Gb)
        return out
    except LinAlgError:
        C = Mt.T @ np.linalg.pinv(H) @ Mt
        blk = 6 * np.arange(p)[:, None] + np.arange(6)
        out = C[blk[:, :, None], blk[:, None, :]]
        return out


def solve(graph: PoseGraph, config: PgoConfig | None = None) -> SolveResult:
    """Optimize the graph from x0 = [zero rotation increments, prior translations]."""
    config = config or PgoConfig()
    p = graph.n_vars
    if p == 0:
        z, z3 = np.zeros(0), np.zeros((0, 3))
        return SolveResult(np.zeros((0, 3, 3)), z3, z, z, 0.0, 0, True)
    prob = _Problem(graph)
    x0 = np.concatenate([np.zeros((p, 3)), graph.prior_t], axis=1).ravel()
    if prob.ego:
        x0 = np.concatenate([x0, np.zeros(6)])
    robust = np.isfinite(config.huber_delta) and config.huber_delta > 0
    if robust and config.method not in ROBUST_METHODS:
        raise ValueError(f"method {config.method!r} cannot use a robust loss; use trf or dogbox")
    huber = masked_huber(prob.robust_mask, config.huber_delta) if robust else None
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
        x, cov = res.x, _covariance_blocks(res.jac, p)
    else:
        x, cov, res = _solve_whitened(prob, x0, huber, config)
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
    )


def _solve_whitened(
    prob: _Problem,
    x0: np.ndarray,
    huber: Callable[[np.ndarray], np.ndarray] | None,
    config: PgoConfig,
) -> tuple[np.ndarray, np.ndarray, OptimizeResult]:
    """least_squares in y with x = x0 + M y (see the module docstring).

    Returns x (n_x,), the posterior blocks (P, 6, 6) and scipy's result (cost, nfev in y).
    """
    r0 = prob.residual(x0)
    J0 = prob.jacobian(x0)
    # every factor at full weight: at the solution most robust residuals are inliers
    M = _whitening(J0.T @ J0)  # (n_x, n_x) upper triangular, M^T H0 M = I
    v = prob.varying
    JM_fixed = np.zeros((prob.n_res, prob.n_x))  # prior and ego rows: constant in x, so in y
    JM_fixed[: v.start] = J0[: v.start] @ M
    JM_fixed[v.stop :] = J0[v.stop :] @ M

    def fun(y: np.ndarray) -> np.ndarray:
        return prob.residual(x0 + M @ y)

    def jac(y: np.ndarray) -> np.ndarray:
        out = JM_fixed.copy()  # a new array: scipy rescales the returned Jacobian in place
        out[v] = prob.varying_sparse(x0 + M @ y) @ M  # sparse rows (at most 9 entries each)
        return out

    cost0 = 0.5 * float(np.sum(huber(r0 * r0)[0] if huber is not None else r0 * r0))
    kwargs: dict[str, Any] = {}
    if config.method in ROBUST_METHODS:  # "lm" has no trust-region solver to choose
        # whitened, the step's least-squares problem is well conditioned: LSMR to 1e-4
        # (scipy's 1e-6 took more iterations for the same solution, measured)
        options: dict[str, Any] = {"atol": 1e-4, "btol": 1e-4}
        if config.method == "trf":
            options["regularize"] = False
        kwargs = {"tr_solver": "lsmr", "tr_options": options}
    res = least_squares(
        fun,
        np.zeros(prob.n_x),
        jac=jac,
        method=config.method,
        loss=huber or "linear",
        # initial trust radius in y: twice the length of a step removing the whole cost
        x_scale=max(1.0, 2.0 * np.sqrt(2.0 * cost0)),
        max_nfev=config.max_nfev,
        ftol=config.tol,
        xtol=config.tol,
        gtol=config.tol,
        **kwargs,
    )
    x = x0 + M @ res.x
    return x, _covariance_blocks(np.asarray(res.jac), prob.g.n_vars, M), res


def _whitening(H: np.ndarray) -> np.ndarray:
    """M = L^-T for H = L L^T (n, n), so M^T H M = I; a tiny ridge if H is singular."""
    n = H.shape[0]
    ridge = 0.0
    for _ in range(8):
        try:
            L = cholesky(H + ridge * np.eye(n), lower=True)
            break
        except LinAlgError:
            ridge = max(1e-9 * float(np.trace(H)) / n, 10.0 * ridge)
    else:
        return np.eye(n)
    out: np.ndarray = solve_triangular(L, np.eye(n), lower=True).T
    return out
