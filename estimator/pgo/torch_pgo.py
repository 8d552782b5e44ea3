"""The pose-graph optimization in torch: differentiable, for training the learned matcher.

The factors are those of :mod:`estimator.pgo.factors` (same parametrization, same
whitening, same residual order as :mod:`estimator.pgo.solver`) written with torch ops, so
gradients flow from the optimized poses back into the matcher's positions and variances.

Two solvers:

- :func:`solve_graph`: any :class:`~estimator.pgo.solver.PoseGraph` (priors, detections,
  ranges, shares, pair ranges, ego variable), Levenberg-Marquardt on the Huber cost with
  the Jacobian from autograd. It reaches the scipy solution (tested to 1e-4); used to
  check the torch factors against the scipy PGO.
- :func:`solve_positions`: the batched observer-only graph of a training frame (each
  neighbour's position with its prior, its matched detection and its UWB range; the
  neighbours decouple), a few unrolled Gauss-Newton steps with analytic 3 x 3 blocks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from estimator.pgo.graph import PoseGraph


def skew(v: torch.Tensor) -> torch.Tensor:
    """(..., 3) -> (..., 3, 3) cross-product matrices."""
    z = torch.zeros_like(v[..., 0])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return torch.stack(
        [torch.stack([z, -w, y], -1), torch.stack([w, z, -x], -1), torch.stack([-y, x, z], -1)],
        -2,
    )


def so3_exp(phi: torch.Tensor) -> torch.Tensor:
    """(..., 3) rotation vectors [rad] -> (..., 3, 3) rotations (Rodrigues, smooth at 0)."""
    theta2 = (phi * phi).sum(-1)[..., None, None]
    small = theta2 < 1e-10
    theta2s = torch.where(small, torch.ones_like(theta2), theta2)
    theta = torch.sqrt(theta2s)
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2s)
    K = skew(phi)
    eye = torch.eye(3, dtype=phi.dtype).expand(K.shape)
    return eye + a * K + b * (K @ K)


def detection_factor(
    t: torch.Tensor, z: torch.Tensor, sigma: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """r = (t_j - z) / sigma: (..., 3) residual and (..., 3, 3) dr/dt_j (as factors.py)."""
    inv_s = 1.0 / sigma
    eye = torch.eye(3, dtype=t.dtype).expand(*t.shape[:-1], 3, 3)
    return (t - z) * inv_s[..., None], eye * inv_s[..., None, None]


def range_factor(
    t: torch.Tensor, d: torch.Tensor, sigma: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """r = (||t_j|| - d) / sigma: (...,) residual and (..., 3) dr/dt_j (as factors.py)."""
    norm = torch.clamp(torch.linalg.vector_norm(t, dim=-1), min=1e-9)
    inv_s = 1.0 / sigma
    return (norm - d) * inv_s, t / norm[..., None] * inv_s[..., None]


def share_residual(
    R0_i: torch.Tensor,
    phi_i: torch.Tensor,
    t_i: torch.Tensor,
    t_j: torch.Tensor,
    z: torch.Tensor,
    sigma: torch.Tensor,
) -> torch.Tensor:
    """r = (z - R_i^T (t_j - t_i)) / sigma with R_i = R0_i Exp(phi_i) (as factors.py)."""
    R_i = R0_i @ so3_exp(phi_i)
    u = (R_i.transpose(-1, -2) @ (t_j - t_i)[..., None])[..., 0]
    return (z - u) / sigma[..., None]


def pair_range_residual(
    t_a: torch.Tensor, t_b: torch.Tensor, d: torch.Tensor, sigma: torch.Tensor
) -> torch.Tensor:
    """r = (||t_b - t_a|| - d) / sigma (as factors.py)."""
    return (torch.linalg.vector_norm(t_b - t_a, dim=-1) - d) / sigma


@dataclass
class TorchGraph:
    """A :class:`PoseGraph` as float64 tensors (index arrays as long tensors)."""

    g: PoseGraph
    prior_R: torch.Tensor
    prior_t: torch.Tensor
    W: torch.Tensor | None
    n_res_robust: tuple[int, int]

    @classmethod
    def from_graph(cls, g: PoseGraph) -> TorchGraph:
        p, m, k, s, q = (
            g.n_vars, g.obs_idx.size, g.range_idx.size, g.share_src.size, g.pair_src.size,
        )  # fmt: skip
        W = None if g.prior_sqrt_info is None else torch.as_tensor(g.prior_sqrt_info)
        return cls(
            g,
            torch.as_tensor(g.prior_R),
            torch.as_tensor(g.prior_t),
            W,
            (6 * p, 6 * p + 3 * m + k + 3 * s + q),
        )


def graph_residual(tg: TorchGraph, x: torch.Tensor) -> torch.Tensor:
    """All whitened residuals of the graph at x, in the order of ``solve._Problem``."""
    g = tg.g
    p = g.n_vars
    xb = x[: 6 * p].reshape(p, 6)
    phi, t = xb[:, :3], xb[:, 3:]

    def f(a: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(a, dtype=x.dtype)

    if tg.W is not None:
        d = torch.cat([phi, t - tg.prior_t], 1)
        if g.ego_sigma is not None:
            e = x[6 * p :]
            eps_rot = -(tg.prior_R.transpose(1, 2) @ e[:3])
            eps_t = skew(tg.prior_t) @ e[:3] - e[3:]
            d = d - torch.cat([eps_rot, eps_t], 1)
        prior = (tg.W @ d[:, :, None])[:, :, 0]
    else:
        s_r, s_t = f(np.sqrt(g.prior_var_r)), f(np.sqrt(g.prior_var_t))
        prior = torch.cat([phi / s_r[:, None], (t - tg.prior_t) / s_t[:, None]], 1)
    obs, _ = detection_factor(t[g.obs_idx], f(g.obs_t), f(np.sqrt(g.obs_var)))
    rng, _ = range_factor(t[g.range_idx], f(g.range_m), f(np.sqrt(g.range_var)))
    has_dst = torch.as_tensor(g.share_dst >= 0)
    t_dst = torch.where(
        has_dst[:, None], t[torch.as_tensor(np.maximum(g.share_dst, 0))], torch.zeros(1, 3)
    )
    src = g.share_src
    sh = share_residual(
        tg.prior_R[src], phi[src], t[src], t_dst, f(g.share_t), f(np.sqrt(g.share_var))
    )
    has_b = torch.as_tensor(g.pair_dst >= 0)
    t_b = torch.where(
        has_b[:, None], t[torch.as_tensor(np.maximum(g.pair_dst, 0))], torch.zeros(1, 3)
    )
    pr = pair_range_residual(t[g.pair_src], t_b, f(g.pair_m), f(np.sqrt(g.pair_var)))
    parts = [prior.reshape(-1), obs.reshape(-1), rng, sh.reshape(-1), pr]
    if g.ego_sigma is not None:
        parts.append(x[6 * p :] / f(g.ego_sigma))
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
    rows = torch.arange(r.numel())
    lo, hi = tg.n_res_robust
    robust = (
        (rows >= lo) & (rows < hi) if np.isfinite(huber_delta) and huber_delta > 0 else rows < 0
    )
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
