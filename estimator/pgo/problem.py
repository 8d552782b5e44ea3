"""Residual and Jacobian evaluation of one pose graph, for scipy's least_squares.

x = the P variables' 6-blocks [phi (3) [rad], t (3) [m]], then the ego variable (6) if
the graph has one. The residual rows: the priors (6P), each factor block's N dim rows in
the graph's order, the ego variable's (6). The prior and ego rows are linear in x
(:mod:`estimator.pgo.prior`); the blocks' rows, the "varying" ones, are assembled from
each block's Jacobian blocks (:mod:`estimator.pgo.block`), generically.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from estimator.pgo.block import FactorEval, Variables, WhiteningRows, columns
from estimator.pgo.graph import PoseGraph
from estimator.pgo.prior import PriorRows

Gathered = tuple[tuple[np.ndarray, ...], ...]  # per block, what its gather returned


class Problem:
    """Residual / Jacobian evaluation for one graph (see the module docstring)."""

    def __init__(self, g: PoseGraph) -> None:
        self.g = g
        self.prior = PriorRows(g)
        self.ego, self.joint = self.prior.ego, g.prior_cov_joint is not None
        self.blocks = tuple(b for b in g.factors if b.size)
        ends = 6 * g.n_vars + np.cumsum([0] + [b.size * b.dim for b in self.blocks])
        self.spans = tuple(slice(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:], strict=True))
        # rows whose Jacobian depends on x: the factor blocks' (priors and ego are fixed)
        self.varying = slice(int(ends[0]), int(ends[-1]))
        self.n_x = g.n_x
        self.n_res = self.varying.stop + (6 if self.ego else 0)
        self.robust_mask = g.robust_rows()
        self.J_prior = self.prior.jacobian(self.n_res)
        # per block and Jacobian block, which factors' variable is not the reference drone
        # (None: all of them)
        self._keep = tuple(
            tuple(_unless_all(b.variables[slot] >= 0) for slot, _ in b.layout) for b in self.blocks
        )
        self._cached: tuple[np.ndarray, tuple[FactorEval, ...]] | None = None

    @cached_property
    def _pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Rows and columns of the x-dependent Jacobian entries, flat, in the order of
        :meth:`_values` (each Jacobian block broadcast to the shape of its values); built
        on the first dense :meth:`jacobian` (the Gauss-Newton path never asks)."""
        rows_l, cols_l = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
        for b, span, keeps in zip(self.blocks, self.spans, self._keep, strict=True):
            rows = np.arange(span.start, span.stop).reshape(b.size, b.dim)
            for (slot, half), keep in zip(b.layout, keeps, strict=True):
                idx = b.variables[slot] if keep is None else b.variables[slot][keep]
                kept = rows if keep is None else rows[keep]
                cols = columns(idx, half, -1)
                r, c = np.broadcast_arrays(kept[:, :, None], cols[:, None, :])
                rows_l.append(r.ravel())
                cols_l.append(c.ravel())
        return np.concatenate(rows_l), np.concatenate(cols_l)

    def _values(self, x: np.ndarray) -> np.ndarray:
        """The x-dependent Jacobian entries at x, flat, in the order of :meth:`_pattern`."""
        parts = [np.zeros(0)]
        for ev, keeps in zip(self._evals(x), self._keep, strict=True):
            for J, keep in zip(ev.jacobians, keeps, strict=True):
                parts.append((J if keep is None else J[keep]).ravel())
        return np.concatenate(parts)

    def gather(self, M: np.ndarray) -> Gathered:
        """What each block's Jacobian rows need of M (n_x, n) for :meth:`varying_times`
        (:meth:`estimator.pgo.block.FactorBlock.gather`); constant while M is."""
        rows = WhiteningRows(M)
        return tuple(b.gather(rows) for b in self.blocks)

    def varying_times(self, x: np.ndarray, G: Gathered, out: np.ndarray) -> None:
        """out (varying rows, n) = the x-dependent Jacobian rows at x times M (see
        :meth:`gather`), block by block (:meth:`estimator.pgo.block.FactorBlock.times`)."""
        v0 = self.varying.start
        for b, ev, g, span in zip(self.blocks, self._evals(x), G, self.spans, strict=True):
            out[span.start - v0 : span.stop - v0] = b.times(ev, g)

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """phi (P, 3) [rad], t (P, 3) [m] and the ego variable (6,) (or (0,)) of x (views)."""
        p6 = 6 * self.g.n_vars
        xb = x[:p6].reshape(-1, 6)
        return xb[:, :3], xb[:, 3:], x[p6:]

    def evaluate(self, x: np.ndarray) -> tuple[FactorEval, ...]:
        """Every block's residual and Jacobian blocks at x, in block order (cached for the
        last x)."""
        return self._evals(x)

    def _evals(self, x: np.ndarray) -> tuple[FactorEval, ...]:
        """Every block evaluated at x, cached for the last x (scipy asks the Jacobian where
        it evaluated the residual last)."""
        if self._cached is not None and np.array_equal(self._cached[0], x):
            return self._cached[1]
        phi, t, _ = self.unpack(x)
        v = Variables(self.g.prior_R, phi, t)
        evs = tuple(b.evaluate(v) for b in self.blocks)
        self._cached = (x.copy(), evs)
        return evs

    def residual(self, x: np.ndarray) -> np.ndarray:
        """(n_res,) every whitened residual at x, in row order."""
        evs = self._evals(x)
        phi, t, e = self.unpack(x)
        parts = [self.prior.residual(phi, t, e).ravel()]
        parts += [ev.residual.ravel() for ev in evs]
        parts.append(self.prior.ego_residual(e))
        return np.concatenate(parts)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """(n_res, n_x) dense Jacobian at x (a new array)."""
        J = self.J_prior.copy()  # the prior (and ego) blocks do not depend on x
        rows, cols = self._pattern
        J[rows, cols] = self._values(x)
        return J


def _unless_all(mask: np.ndarray) -> np.ndarray | None:
    """mask, or None where it is all True (no indexing needed)."""
    return None if mask.all() else mask
