"""Whitened residuals and analytic Jacobians of the relative-pose-graph factors, and the
measurement factor kinds built on them (:class:`estimator.pgo.block.FactorBlock`).

All functions are vectorized over factors. Every variable is a neighbour j != k of the
reference drone k, parametrized as x_j = [phi_j (3) [rad], t_j (3) [m]] with
``R_k_j = R0_j @ so3_exp(phi_j)`` (R0_j: fixed linearization rotation, the prior) and
``t_k_j = t_j``. The reference drone k is a fixed node (R = I, t = 0). Residuals are divided
by their standard deviation sigma, so each is in units of sigma.

The kinds, in the order the estimator puts them in a graph (the order of the residual
rows): :class:`DetectionFactors`, :class:`RangeFactors`, :class:`ShareFactors`,
:class:`PairRangeFactors`. Their torch residuals are in :mod:`estimator.pgo.torch_factors`
(imported when first asked for: this module imports neither torch nor scipy).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from estimator.geometry import right_jacobian, skew, so3_exp, unit
from estimator.pgo.block import (
    PHI,
    POS,
    FactorBlock,
    FactorEval,
    Variables,
    WhiteningRows,
    as_float,
    as_index,
)

if TYPE_CHECKING:
    import torch

    from estimator.pgo.torch_factors import TorchVariables


@dataclass(frozen=True)
class PriorEval:
    """residual: (P, 6) [phi / sigma_r, (t - t_prior) / sigma_t]; jac_diag: (P, 6) dr/dx."""

    residual: np.ndarray
    jac_diag: np.ndarray


@dataclass(frozen=True)
class PointEval:
    """residual: (M, 3) whitened position error; jac_t: (M, 3, 3) dr/dt_j."""

    residual: np.ndarray
    jac_t: np.ndarray


@dataclass(frozen=True)
class RangeEval:
    """residual: (K,) whitened range error; jac_t: (K, 3) dr/dt_j."""

    residual: np.ndarray
    jac_t: np.ndarray


@dataclass(frozen=True)
class ShareEval:
    """residual: (S, 3); jac_phi_i, jac_t_i, jac_t_j: (S, 3, 3) dr/dphi_i, dr/dt_i, dr/dt_j."""

    residual: np.ndarray
    jac_phi_i: np.ndarray
    jac_t_i: np.ndarray
    jac_t_j: np.ndarray


def prior_factor(
    phi: np.ndarray,
    t: np.ndarray,
    t_prior: np.ndarray,
    sigma_r: np.ndarray,
    sigma_t: np.ndarray,
) -> PriorEval:
    """Prior on each variable; R0 is the prior rotation, so the rotation residual is phi.

    phi: (P, 3) rotation increment of neighbour j w.r.t. its prior rotation [rad].
    t: (P, 3) position of neighbour j in the reference body frame [m].
    t_prior: (P, 3) prior position of neighbour j in the reference body frame [m].
    sigma_r: (P,) prior rotation standard deviation [rad].
    sigma_t: (P,) prior position standard deviation [m].
    """
    inv_s = np.concatenate(
        [np.repeat(1.0 / sigma_r[:, None], 3, 1), np.repeat(1.0 / sigma_t[:, None], 3, 1)], 1
    )
    residual = np.concatenate([phi, t - t_prior], axis=1) * inv_s
    return PriorEval(residual=residual, jac_diag=inv_s)


def detection_factor(t: np.ndarray, z: np.ndarray, sigma: np.ndarray) -> PointEval:
    """Own mutual-state measurement of a neighbour position, r = (t_j - z) / sigma.

    t: (M, 3) current position of the observed neighbour [m; reference body frame].
    z: (M, 3) measured position of that neighbour [m; reference body frame].
    sigma: (M,) isotropic measurement standard deviation [m].
    """
    inv_s = 1.0 / sigma
    residual = (t - z) * inv_s[:, None]
    jac_t = np.eye(3)[None] * inv_s[:, None, None]
    return PointEval(residual=residual, jac_t=jac_t)


def range_factor(t: np.ndarray, d: np.ndarray, sigma: np.ndarray) -> RangeEval:
    """UWB range to a neighbour, r = (||t_j|| - d) / sigma.

    t: (K, 3) current position of the ranged neighbour [m; reference body frame].
    d: (K,) measured range [m].
    sigma: (K,) range standard deviation [m].
    """
    inv_s = 1.0 / sigma
    residual = (np.linalg.norm(t, axis=1) - d) * inv_s
    return RangeEval(residual=residual, jac_t=unit(t) * inv_s[:, None])


def share_factor(
    R0_i: np.ndarray,
    phi_i: np.ndarray,
    t_i: np.ndarray,
    t_j: np.ndarray,
    z: np.ndarray,
    sigma: np.ndarray,
) -> ShareEval:
    """Neighbour i's shared estimate of target j, r = (z - R_i^T (t_j - t_i)) / sigma.

    With u = R_i^T (t_j - t_i) and R_i = R0_i Exp(phi_i):
    du/dphi_i = skew(u) Jr(phi_i), du/dt_j = R_i^T, du/dt_i = -R_i^T.

    R0_i: (S, 3, 3) linearization rotation of neighbour i in the reference body frame.
    phi_i: (S, 3) rotation increment of neighbour i [rad].
    t_i: (S, 3) position of neighbour i [m; reference body frame].
    t_j: (S, 3) position of target j [m; reference body frame]; zeros for the reference drone.
    z: (S, 3) neighbour i's estimate of t_i_j [m; neighbour i's body frame].
    sigma: (S,) isotropic standard deviation of z [m].
    """
    R_i = R0_i @ so3_exp(phi_i)
    return share_factor_at(R_i, right_jacobian(phi_i), t_i, t_j, z, sigma)


def share_factor_at(
    R_i: np.ndarray,
    Jr_i: np.ndarray,
    t_i: np.ndarray,
    t_j: np.ndarray,
    z: np.ndarray,
    sigma: np.ndarray,
) -> ShareEval:
    """:func:`share_factor` given R_i = R0_i Exp(phi_i) (S, 3, 3) and Jr(phi_i) (S, 3, 3),
    so a solver computes both once per variable rather than once per share."""
    Rt = np.swapaxes(R_i, 1, 2)
    u = (Rt @ (t_j - t_i)[:, :, None])[:, :, 0]
    inv_s = (1.0 / sigma)[:, None, None]
    residual = (z - u) * inv_s[:, :, 0]
    jac_phi_i = -(skew(u) @ Jr_i) * inv_s
    jac_t_j = -Rt * inv_s
    return ShareEval(residual=residual, jac_phi_i=jac_phi_i, jac_t_i=-jac_t_j, jac_t_j=jac_t_j)


@dataclass(frozen=True)
class PairRangeEval:
    """residual: (Q,); jac_a, jac_b: (Q, 3) dr/dt_a, dr/dt_b."""

    residual: np.ndarray
    jac_a: np.ndarray
    jac_b: np.ndarray


def pair_range_factor(
    t_a: np.ndarray, t_b: np.ndarray, d: np.ndarray, sigma: np.ndarray
) -> PairRangeEval:
    """A neighbour's UWB range between two drones, r = (||t_b - t_a|| - d) / sigma.

    It needs no rotation: the distance is the same in every frame.
    t_a: (Q, 3) position of the ranging neighbour [m; reference body frame].
    t_b: (Q, 3) position of the ranged drone [m; reference body frame] (zeros = reference).
    d: (Q,) measured range [m]. sigma: (Q,) range standard deviation [m].
    """
    inv_s = 1.0 / sigma
    diff = t_b - t_a
    u = unit(diff) * inv_s[:, None]
    return PairRangeEval(residual=(np.linalg.norm(diff, axis=1) - d) * inv_s, jac_a=-u, jac_b=u)


class _Measured(FactorBlock):
    """A kind whose factors have one variance each, ``var`` (N,) [m^2]."""

    var: np.ndarray

    @cached_property
    def sigma(self) -> np.ndarray:
        """(N,) standard deviations [m], computed once."""
        return np.sqrt(self.var)


@dataclass(frozen=True, eq=False)
class DetectionFactors(_Measured):
    """Own mutual-state measurements (matched detections), :func:`detection_factor`.

    idx: (M,) variable index j of each detection. t: (M, 3) measured t_k_j [m; k's body
    frame]. var: (M,) isotropic variance [m^2].
    """

    idx: np.ndarray
    t: np.ndarray
    var: np.ndarray
    dim: ClassVar[int] = 3
    layout: ClassVar[tuple[tuple[int, int], ...]] = ((0, POS),)
    reference: ClassVar[tuple[bool, ...]] = (False,)

    def __post_init__(self) -> None:
        m = as_index(self.idx).size
        self._set(idx=as_index(self.idx), t=as_float(self.t, (m, 3)), var=as_float(self.var, (m,)))

    @property
    def variables(self) -> tuple[np.ndarray, ...]:
        return (self.idx,)

    def evaluate(self, v: Variables) -> FactorEval:
        ev = detection_factor(v.position(self.idx), self.t, self.sigma)
        return FactorEval(ev.residual, (ev.jac_t,))

    def torch_residual(self, v: TorchVariables) -> torch.Tensor:
        from estimator.pgo import torch_factors

        z, sigma = v.const(self.t), v.const(self.sigma)
        return torch_factors.detection_factor(v.position(self.idx), z, sigma)[0]

    def gather(self, M: WhiteningRows) -> tuple[np.ndarray, ...]:
        """The Jacobian is constant, dr/dt_j = I / sigma: its (3M, n) product with M."""
        return ((M.at(self.idx, POS) * (1.0 / self.sigma)[:, None, None]).reshape(-1, M.n),)

    def times(self, ev: FactorEval, G: tuple[np.ndarray, ...]) -> np.ndarray:
        return G[0]


@dataclass(frozen=True, eq=False)
class RangeFactors(_Measured):
    """The observer's own UWB ranges, :func:`range_factor`.

    idx: (K,) variable index j of each range. d: (K,) measured range from k [m].
    var: (K,) range variance [m^2].
    """

    idx: np.ndarray
    d: np.ndarray
    var: np.ndarray
    dim: ClassVar[int] = 1
    layout: ClassVar[tuple[tuple[int, int], ...]] = ((0, POS),)
    reference: ClassVar[tuple[bool, ...]] = (False,)

    def __post_init__(self) -> None:
        k = as_index(self.idx).size
        self._set(idx=as_index(self.idx), d=as_float(self.d, (k,)), var=as_float(self.var, (k,)))

    @property
    def variables(self) -> tuple[np.ndarray, ...]:
        return (self.idx,)

    def evaluate(self, v: Variables) -> FactorEval:
        ev = range_factor(v.position(self.idx), self.d, self.sigma)
        return FactorEval(ev.residual[:, None], (ev.jac_t[:, None, :],))

    def torch_residual(self, v: TorchVariables) -> torch.Tensor:
        from estimator.pgo import torch_factors

        d, sigma = v.const(self.d), v.const(self.sigma)
        return torch_factors.range_factor(v.position(self.idx), d, sigma)[0][:, None]


@dataclass(frozen=True, eq=False)
class ShareFactors(_Measured):
    """Neighbours' shared same-frame observations of other drones, :func:`share_factor`.

    src: (S,) variable index of the sharing neighbour i. dst: (S,) variable index of the
    target j, or -1 for the reference drone k. t: (S, 3) neighbour i's estimate of t_i_j
    [m; neighbour i's body frame]. var: (S,) isotropic variance of t [m^2].
    """

    src: np.ndarray
    dst: np.ndarray
    t: np.ndarray
    var: np.ndarray
    dim: ClassVar[int] = 3
    layout: ClassVar[tuple[tuple[int, int], ...]] = ((0, PHI), (0, POS), (1, POS))
    reference: ClassVar[tuple[bool, ...]] = (False, True)

    def __post_init__(self) -> None:
        s = as_index(self.src).size
        self._set(
            src=as_index(self.src),
            dst=as_index(self.dst, s),
            t=as_float(self.t, (s, 3)),
            var=as_float(self.var, (s,)),
        )

    @property
    def variables(self) -> tuple[np.ndarray, ...]:
        return self.src, self.dst

    def evaluate(self, v: Variables) -> FactorEval:
        R, Jr = v.rotation  # once per variable, not per share
        src = self.src
        t_i, t_j = v.position(src), v.position(self.dst)
        ev = share_factor_at(R[src], Jr[src], t_i, t_j, self.t, self.sigma)
        return FactorEval(ev.residual, (ev.jac_phi_i, ev.jac_t_i, ev.jac_t_j))

    def torch_residual(self, v: TorchVariables) -> torch.Tensor:
        from estimator.pgo import torch_factors

        src, z, sigma = self.src, v.const(self.t), v.const(self.sigma)
        t_i, t_j = v.position(src), v.position(self.dst)
        return torch_factors.share_residual(v.prior_R[src], v.phi[src], t_i, t_j, z, sigma)

    def gather(self, M: WhiteningRows) -> tuple[np.ndarray, ...]:
        """M at phi_i, and M at t_j minus M at t_i (dr/dt_i = -dr/dt_j), (S, 3, n) each."""
        return M.at(self.src, PHI), M.at(self.dst, POS) - M.at(self.src, POS)

    def times(self, ev: FactorEval, G: tuple[np.ndarray, ...]) -> np.ndarray:
        """dr/dphi_i M_phi_i + dr/dt_j (M_t_j - M_t_i), (3S, n)."""
        jac_phi_i, _, jac_t_j = ev.jacobians
        return (jac_phi_i @ G[0] + jac_t_j @ G[1]).reshape(-1, G[0].shape[-1])


@dataclass(frozen=True, eq=False)
class PairRangeFactors(_Measured):
    """Neighbours' own UWB ranges to other drones, :func:`pair_range_factor` (no rotation).

    src: (Q,) variable index of the ranging neighbour. dst: (Q,) variable index of the
    ranged drone, or -1 for the reference drone k. d: (Q,) range [m]. var: (Q,) [m^2].
    """

    src: np.ndarray
    dst: np.ndarray
    d: np.ndarray
    var: np.ndarray
    dim: ClassVar[int] = 1
    layout: ClassVar[tuple[tuple[int, int], ...]] = ((0, POS), (1, POS))
    reference: ClassVar[tuple[bool, ...]] = (False, True)

    def __post_init__(self) -> None:
        q = as_index(self.src).size
        self._set(
            src=as_index(self.src),
            dst=as_index(self.dst, q),
            d=as_float(self.d, (q,)),
            var=as_float(self.var, (q,)),
        )

    @property
    def variables(self) -> tuple[np.ndarray, ...]:
        return self.src, self.dst

    def evaluate(self, v: Variables) -> FactorEval:
        t_a, t_b = v.position(self.src), v.position(self.dst)
        ev = pair_range_factor(t_a, t_b, self.d, self.sigma)
        return FactorEval(ev.residual[:, None], (ev.jac_a[:, None, :], ev.jac_b[:, None, :]))

    def torch_residual(self, v: TorchVariables) -> torch.Tensor:
        from estimator.pgo import torch_factors

        t_a, t_b = v.position(self.src), v.position(self.dst)
        d, sigma = v.const(self.d), v.const(self.sigma)
        return torch_factors.pair_range_residual(t_a, t_b, d, sigma)[:, None]
