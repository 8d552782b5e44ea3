"""The factor-block protocol: what a kind of pose-graph factor declares and provides.

A block holds the N factors of one kind, vectorized (one numpy call per kind, never one
per factor), as GTSAM's ``CustomFactor`` or Theseus's cost functions hold one. Every
variable is a neighbour j of the reference drone k with the 6-block x_j = [phi_j (3)
[rad], t_j (3) [m]] (see :mod:`estimator.pgo.factors`); k itself is fixed at the origin.

A kind (a subclass of :class:`FactorBlock`) declares

- ``dim``: the whitened residual rows of one factor;
- :attr:`FactorBlock.variables`: per slot, the (N,) variable index that each factor
  touches; -1 is the reference drone k where the slot's ``reference`` flag allows it (a
  derivative w.r.t. k is dropped: k does not move);
- ``layout``: its Jacobian blocks, one (slot, half) per block, ``half`` being
  :data:`PHI` (the rotation increment) or :data:`POS` (the position) of the slot's
  variable; the halves not listed have a zero Jacobian;
- ``robust``: whether the Huber loss applies to its residuals (every measurement kind);

and provides

- :meth:`FactorBlock.evaluate`: the whitened residual (N, dim) and the Jacobian blocks
  (N, dim, 3), in ``layout`` order, at the :class:`Variables` of one x (numpy);
- :meth:`FactorBlock.torch_residual`: the same residual with torch ops (the
  differentiable PGO, :mod:`estimator.pgo.torch_pgo`);
- optionally :meth:`FactorBlock.gather` and :meth:`FactorBlock.times`: its Jacobian rows
  times the whitening M of the preconditioned solver. The default multiplies each
  Jacobian block by the rows of M of its variable half; a kind overrides them where its
  structure saves work (a constant Jacobian, two blocks that are opposite).

The solver, the posterior and the torch PGO loop over the blocks of a graph in their
order, which is the order of the residual rows. Nothing here imports scipy or torch.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from estimator.geometry import so3_exp_and_right_jacobian

if TYPE_CHECKING:
    import torch

    from estimator.pgo.torch_factors import TorchVariables

PHI = 0  # the rotation increment's columns in a variable's 6-block
POS = 3  # the position's columns in a variable's 6-block


def as_float(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """``a`` as a float array of ``shape`` (a ValueError if its size differs)."""
    return np.asarray(a, dtype=float).reshape(shape)


def as_index(a: np.ndarray, n: int = -1) -> np.ndarray:
    """``a`` as a flat int64 index array (of n entries, a ValueError otherwise; -1: any)."""
    return np.asarray(a, dtype=np.int64).reshape(n)


def columns(idx: np.ndarray, half: int, ref: int) -> np.ndarray:
    """(N, 3) columns of the half (PHI or POS) of variables idx (N,) in x; ``ref`` + 0..2
    where idx is -1 (the reference drone: rows of zeros appended after x's)."""
    a3 = np.arange(3)
    return np.where(idx[:, None] >= 0, 6 * idx[:, None] + half + a3, ref + a3)


class Variables:
    """The P variables at one x, as the factors read them.

    prior_R: (P, 3, 3) linearization rotations R0_j (the priors), R_k_j = R0_j Exp(phi_j).
    phi: (P, 3) rotation increments [rad]. t: (P, 3) positions t_k_j [m; k's body frame].
    """

    def __init__(self, prior_R: np.ndarray, phi: np.ndarray, t: np.ndarray) -> None:
        self.prior_R, self.phi = prior_R, phi
        self._t0 = np.concatenate([t, np.zeros((1, 3))])  # row -1: the reference drone, at 0

    def position(self, idx: np.ndarray) -> np.ndarray:
        """(N, 3) positions of variables idx (N,) [m; k's body frame]; zeros where -1."""
        out: np.ndarray = self._t0[idx]
        return out

    @cached_property
    def rotation(self) -> tuple[np.ndarray, np.ndarray]:
        """R_k_j = R0_j Exp(phi_j) and the right Jacobian Jr(phi_j), (P, 3, 3) each:
        computed once per variable on first use, not once per factor."""
        dR, Jr = so3_exp_and_right_jacobian(self.phi)
        return self.prior_R @ dR, Jr


class WhiteningRows:
    """The rows of a whitening M (n_x, n) by variable half, for :meth:`FactorBlock.gather`
    (x = x0 + M y, so dx_j = M[rows of j] dy); the reference drone's rows are zeros."""

    def __init__(self, M: np.ndarray) -> None:
        self.n_x, self.n = M.shape
        self._M0 = np.concatenate([M, np.zeros((3, self.n))])

    def at(self, idx: np.ndarray, half: int) -> np.ndarray:
        """(N, 3, n) rows of M of the half (PHI or POS) of variables idx (N,)."""
        out: np.ndarray = self._M0[columns(idx, half, self.n_x)]
        return out


@dataclass(frozen=True)
class FactorEval:
    """One block evaluated at x.

    residual: (N, dim) whitened residuals [sigmas]. jacobians: one (N, dim, 3) array per
    ``layout`` entry, d residual / d (that variable half) [sigmas per rad or per m].
    """

    residual: np.ndarray
    jacobians: tuple[np.ndarray, ...]


class FactorBlock(ABC):
    """N factors of one kind (see the module docstring for the protocol)."""

    dim: ClassVar[int]
    layout: ClassVar[tuple[tuple[int, int], ...]]
    reference: ClassVar[tuple[bool, ...]]  # per slot: may an index be -1 (drone k)?
    robust: ClassVar[bool] = True

    @property
    @abstractmethod
    def variables(self) -> tuple[np.ndarray, ...]:
        """Per slot, the (N,) int64 variable index of each factor (-1: drone k)."""

    @property
    def size(self) -> int:
        """N, the number of factors."""
        return int(self.variables[0].size)

    @abstractmethod
    def evaluate(self, v: Variables) -> FactorEval:
        """The whitened residuals and Jacobian blocks at the variables v."""

    @abstractmethod
    def torch_residual(self, v: TorchVariables) -> torch.Tensor:
        """(N, dim) the whitened residuals at the torch variables v, as :meth:`evaluate`."""

    def gather(self, M: WhiteningRows) -> tuple[np.ndarray, ...]:
        """What :meth:`times` needs of the whitening M, once per M: by default the (N, 3, n)
        rows of M of each ``layout`` entry's variable half."""
        var = self.variables
        return tuple(M.at(var[slot], half) for slot, half in self.layout)

    def times(self, ev: FactorEval, G: tuple[np.ndarray, ...]) -> np.ndarray:
        """(N dim, n) the Jacobian rows of ev times M, from :meth:`gather`'s G: by default
        the sum over the Jacobian blocks of block @ rows of M."""
        out = ev.jacobians[0] @ G[0]
        for J, rows in zip(ev.jacobians[1:], G[1:], strict=True):
            out = out + J @ rows
        return out.reshape(-1, G[0].shape[-1])

    def _set(self, **fields: np.ndarray) -> None:
        """Set coerced fields on a frozen dataclass (from its ``__post_init__``)."""
        for name, value in fields.items():
            object.__setattr__(self, name, value)
