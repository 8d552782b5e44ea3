"""The pose-graph optimization in torch: differentiable, for training the learned matcher.

The factors are those of :mod:`estimator.pgo.factors` (same parametrization, same
whitening, same residual order as :mod:`estimator.pgo.solver`) written with torch ops
(:mod:`estimator.pgo.torch_factors`, each kind's ``torch_residual``), so gradients flow
from the optimized poses back into the matcher's positions and variances.

Two solvers:

- :func:`solve_graph`: a :class:`~estimator.pgo.graph.PoseGraph` with isotropic or full
  per-variable priors (not the joint ``prior_cov_joint``), the ego variable and any factor
  blocks, Levenberg-Marquardt on the Huber cost with the Jacobian from autograd. It
  reaches the scipy solution (tested to 1e-4); used to check the torch factors against
  the scipy PGO.
- :func:`solve_positions`: the batched observer-only graph of a training frame (each
  neighbour's position with its prior, its matched detection and its UWB range; the
  neighbours decouple), a few unrolled Gauss-Newton steps with analytic 3 x 3 blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from estimator.pgo.graph import PoseGraph
from estimator.pgo.torch_factors import (
    TorchVariables,
    detection_factor,
    range_factor,
    skew,
)


@dataclass
class TorchGraph:
    """A :class:`PoseGraph` as float64 tensors.

    robust: (n_res,) bool, the rows the Huber loss applies to (the robust kinds' rows).
    """

    g: PoseGraph
    prior_R: torch.Tensor
    prior_t: torch.Tensor
    W: torch.Tensor | None
    robust: torch.Tensor

    @classmethod
    def from_graph(cls, g: PoseGraph) -> TorchGraph:
        if g.prior_cov_joint is not None:
            raise ValueError("the torch PGO takes per-variable priors, not prior_cov_joint")
        W = None if g.prior_sqrt_info is None else torch.as_tensor(g.prior_sqrt_info)
        robust = torch.as_tensor(g.robust_rows())
        return cls(g, torch.as_tensor(g.prior_R), torch.as_tensor(g.prior_t), W, robust)


def _prior_residual(
    tg: TorchGraph, phi: torch.Tensor, t: torch.Tensor, e: torch.Tensor
) -> torch.Tensor:
    """(P, 6) whitened prior residuals at phi (P, 3) [rad], t (P, 3) [m; k's body frame];
    e: the ego variable (6,) [rad x 3, m x 3] (empty without one)."""
    g = tg.g
    if tg.W is None:
        s_r = torch.as_tensor(np.sqrt(g.prior_var_r), dtype=t.dtype)
        s_t = torch.as_tensor(np.sqrt(g.prior_var_t), dtype=t.dtype)
        return torch.cat([phi / s_r[:, None], (t - tg.prior_t) / s_t[:, None]], 1)
    d = torch.cat([phi, t - tg.prior_t], 1)
    if g.ego_sigma is not None:
        eps_rot = -(tg.prior_R.transpose(1, 2) @ e[:3])
        eps_t = skew(tg.prior_t) @ e[:3] - e[3:]
        d = d - torch.cat([eps_rot, eps_t], 1)
    return (tg.W @ d[:, :, None])[:, :, 0]


def graph_residual(tg: TorchGraph, x: torch.Tensor) -> torch.Tensor:
    """All whitened residuals of the graph at x (n_x,), in the order of the scipy
    solver's (:class:`estimator.pgo.problem.Problem`): priors, each factor block, ego."""
    g = tg.g
    p = g.n_vars
    xb = x[: 6 * p].reshape(p, 6)
    phi, t, e = xb[:, :3], xb[:, 3:], x[6 * p :]
    v = TorchVariables(tg.prior_R, phi, t)
    parts = [_prior_residual(tg, phi, t, e).reshape(-1)]
    parts += [b.torch_residual(v).reshape(-1) for b in g.factors]
    if g.ego_sigma is not None:
        parts.append(e / torch.as_tensor(g.ego_sigma, dtype=x.dtype))
    return torch.cat(parts)


def huber_cost(r: torch.Tensor, robust: torch.Tensor, delta: float) -> torch.Tensor:
    """0.5 sum rho(r^2): Huber (threshold delta) where ``robust``, squares elsewhere."""
    a = r.abs()
    hub = torch.where(a <= delta, r * r, 2.0 * delta * a - delta * delta)
    return 0.5 * torch.where(robust, hub, r * r).sum(-1)


def huber_sqrt_weights(r: torch.Tensor, robust: torch.Tensor, delta: float) -> torch.Tensor:
    """IRLS row weights sqrt(rho'(r^2)): 1 inside delta, sqrt(delta / |r|) beyond."""
    a = torch.clamp(r.abs(), min=1e-12)
    w = torch.where(a <= delta, torch.ones_like(a), torch.sqrt(delta / a))
    return torch.where(robust, w, torch.ones_like(w))


def solve_graph(g: PoseGraph, huber_delta: float = 2.0, iters: int = 100) -> torch.Tensor:
    """Minimize the graph's Huber cost from the prior; returns x (n_x,) float64.

    x = P blocks [phi (3) [rad], t (3) [m]], then the 6 ego values if the graph has them.
    Levenberg-Marquardt with IRLS weights and an autograd Jacobian.
    """
    tg = TorchGraph.from_graph(g)
    p = g.n_vars
    x = torch.cat([torch.zeros(p, 3, dtype=torch.float64), tg.prior_t], 1).reshape(-1)
    if g.ego_sigma is not None:
        x = torch.cat([x, torch.zeros(6, dtype=torch.float64)])
    r = graph_residual(tg, x)
    on = np.isfinite(huber_delta) and huber_delta > 0
    robust = tg.robust if on else torch.zeros_like(tg.robust)
    cost = huber_cost(r, robust, huber_delta)
    lam = 1e-3
    for _ in range(iters):
        J = torch.func.jacrev(lambda y: graph_residual(tg, y))(x)
        w = huber_sqrt_weights(r, robust, huber_delta)
        Jw, rw = J * w[:, None], r * w
        H, grad = Jw.T @ Jw, Jw.T @ rw
        if grad.abs().max() < 1e-12:
            break
        while True:
            dx = -torch.linalg.solve(H + lam * torch.diag(torch.diagonal(H)), grad)
            x_new = x + dx
            r_new = graph_residual(tg, x_new)
            cost_new = huber_cost(r_new, robust, huber_delta)
            if cost_new <= cost:
                x, r, cost = x_new, r_new, cost_new
                lam = max(lam / 10.0, 1e-12)
                break
            lam *= 10.0
            if lam > 1e12:
                return x
        if dx.abs().max() < 1e-12:
            break
    return x


def solve_positions(
    t_prior: torch.Tensor,
    sigma_prior: torch.Tensor,
    z: torch.Tensor,
    sigma_obs: torch.Tensor,
    observed: torch.Tensor,
    d: torch.Tensor,
    sigma_d: float,
    ranged: torch.Tensor,
    huber_delta: float = 2.0,
    iters: int = 5,
) -> torch.Tensor:
    """Batched observer-only PGO of training frames, differentiable in z and sigma_obs.

    Each neighbour's position t (its rotation decouples here) has a prior
    (t - t_prior) / sigma_prior, a detection factor where ``observed`` and a range factor
    where ``ranged`` (Huber on both, as in the scipy PGO). Unrolled Gauss-Newton (IRLS)
    from the prior.

    t_prior, z: (..., 3) [m]; sigma_prior, sigma_obs, d: (...) [m]; observed, ranged:
    (...) bool; sigma_d: UWB std [m]. Returns (..., 3) optimized positions [m].
    """
    t = t_prior
    eye = torch.eye(3, dtype=t.dtype)
    s_d = torch.full_like(d, sigma_d)
    d_safe = torch.where(ranged, d, torch.zeros_like(d))
    for _ in range(iters):
        r_p = (t - t_prior) / sigma_prior[..., None]
        r_o, J_o = detection_factor(t, z, sigma_obs)
        r_d, J_d = range_factor(t, d_safe, s_d)
        obs3 = observed[..., None].expand(r_o.shape)
        w_o = huber_sqrt_weights(r_o, obs3, huber_delta)
        w_o = torch.where(obs3, w_o, torch.zeros_like(w_o)) ** 2  # per component, as scipy
        w_d = huber_sqrt_weights(r_d, ranged, huber_delta)
        w_d = torch.where(ranged, w_d, torch.zeros_like(w_d)) ** 2
        H = eye / sigma_prior[..., None, None] ** 2
        H = H + J_o.transpose(-1, -2) @ (w_o[..., :, None] * J_o)
        H = H + w_d[..., None, None] * (J_d[..., :, None] * J_d[..., None, :])
        grad = r_p / sigma_prior[..., None]
        grad = grad + (J_o.transpose(-1, -2) @ (w_o * r_o)[..., None])[..., 0]
        grad = grad + w_d[..., None] * J_d * r_d[..., None]
        t = t - torch.linalg.solve(H, grad[..., None])[..., 0]
    return t
