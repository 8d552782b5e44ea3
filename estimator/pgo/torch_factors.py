"""The pose-graph factors in torch (same parametrization and whitening as
:mod:`estimator.pgo.factors`), and the variables the factor kinds' torch residuals read
(:meth:`estimator.pgo.block.FactorBlock.torch_residual`)."""

from __future__ import annotations

import numpy as np
import torch


class TorchVariables:
    """The P variables at one x as torch tensors, as :class:`estimator.pgo.block.Variables`.

    prior_R: (P, 3, 3) linearization rotations R0_j. phi: (P, 3) rotation increments
    [rad]. t: (P, 3) positions t_k_j [m; k's body frame]. float64, differentiable.
    """

    def __init__(self, prior_R: torch.Tensor, phi: torch.Tensor, t: torch.Tensor) -> None:
        self.prior_R, self.phi = prior_R, phi
        self._t0 = torch.cat([t, torch.zeros(1, 3, dtype=t.dtype)])  # row -1: drone k, at 0

    def position(self, idx: np.ndarray) -> torch.Tensor:
        """(N, 3) positions of variables idx (N,) [m; k's body frame]; zeros where -1."""
        return self._t0[torch.as_tensor(idx)]

    def const(self, a: np.ndarray) -> torch.Tensor:
        """A factor's numpy data as a constant tensor of the variables' dtype."""
        return torch.as_tensor(a, dtype=self._t0.dtype)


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
