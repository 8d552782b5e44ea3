"""The prior and ego rows of the PGO: linear in x, so their Jacobian is constant.

These are not factor blocks (:mod:`estimator.pgo.block`): their Jacobian is built once per
solve, and the whitened solver multiplies it by M once; they are never robust. The prior
is one of three (:class:`~estimator.pgo.graph.PoseGraph`): isotropic per variable,
``prior_sqrt_info`` per variable, or the joint ``prior_cov_joint``; the ego variable e
(6) moves every prior, T_prior(e) = Exp(-e) T_prior to first order, and has a prior of
its own, e / ego_sigma.
"""

from __future__ import annotations

import numpy as np

from estimator.geometry import skew
from estimator.pgo.factors import prior_factor
from estimator.pgo.graph import PoseGraph
from estimator.pgo.linalg import cholesky_ridge, lower_inverse
from estimator.propagation import block_diagonal


class PriorRows:
    """The 6P prior rows (first) and the 6 ego rows (last) of one graph's residual."""

    def __init__(self, g: PoseGraph) -> None:
        self.g = g
        self.ego = g.ego_sigma is not None
        self.sig_r, self.sig_t = np.sqrt(g.prior_var_r), np.sqrt(g.prior_var_t)
        self.ego_A = self._ego_jac() if self.ego else np.zeros((g.n_vars, 6, 6))
        # the joint prior's W = L^-1 for C = L L^T, so W^T W = inv(C)
        C = g.prior_cov_joint
        self.W_joint = None if C is None else lower_inverse(cholesky_ridge(C))

    def _ego_jac(self) -> np.ndarray:
        """(P, 6, 6) d(prior position T_prior(e)) / de, minus-signed as used in d."""
        g = self.g
        A = np.zeros((g.n_vars, 6, 6))
        A[:, :3, :3] = -np.swapaxes(g.prior_R, 1, 2)
        A[:, 3:, :3] = skew(g.prior_t)
        A[:, 3:, 3:] = -np.eye(3)
        return A

    def jacobian(self, n_res: int) -> np.ndarray:
        """The (n_res, n_x) Jacobian with only the prior and ego rows filled (constant)."""
        g, p = self.g, self.g.n_vars
        J = np.zeros((n_res, g.n_x))
        if self.W_joint is not None:
            W = self.W_joint
            J[: 6 * p, : 6 * p] = W
            if self.ego:
                J[: 6 * p, 6 * p :] = -(W @ self.ego_A.reshape(-1, 6))
        elif g.prior_sqrt_info is not None:
            J[: 6 * p, : 6 * p] = block_diagonal(g.prior_sqrt_info)
            if self.ego:
                J[: 6 * p, 6 * p :] = -(g.prior_sqrt_info @ self.ego_A).reshape(-1, 6)
        else:
            diag, z = np.arange(6 * p), np.zeros((p, 3))  # the Jacobian does not depend on x
            J[diag, diag] = prior_factor(z, z, z, self.sig_r, self.sig_t).jac_diag.ravel()
        if g.ego_sigma is not None:
            e = np.arange(6)
            J[n_res - 6 + e, 6 * p + e] = 1.0 / g.ego_sigma
        return J

    def residual(self, phi: np.ndarray, t: np.ndarray, e: np.ndarray) -> np.ndarray:
        """(P, 6) whitened prior residuals at phi (P, 3) [rad], t (P, 3) [m; k's body
        frame] and the ego variable e (6,) (empty without one)."""
        g = self.g
        if g.prior_sqrt_info is None and self.W_joint is None:
            return prior_factor(phi, t, g.prior_t, self.sig_r, self.sig_t).residual
        d = np.concatenate([phi, t - g.prior_t], axis=1)
        if self.ego:
            d = d - (self.ego_A @ e)
        Wj = self.W_joint
        if Wj is not None:
            joint: np.ndarray = (Wj @ d.ravel()).reshape(-1, 6)
            return joint
        W = g.prior_sqrt_info
        assert W is not None
        out: np.ndarray = (W @ d[:, :, None])[:, :, 0]
        return out

    def ego_residual(self, e: np.ndarray) -> np.ndarray:
        """(6,) the ego variable's prior residual e / ego_sigma; empty without one."""
        if self.g.ego_sigma is None:
            return np.zeros(0)
        out: np.ndarray = e / self.g.ego_sigma
        return out
