"""The normal equations of a :class:`~estimator.pgo.problem.Problem`'s x-dependent rows,
assembled factor by factor, for the Gauss-Newton solver (:mod:`estimator.pgo.gauss_newton`).

A factor's rows touch only its variables' halves: 3 columns per Jacobian block (``layout``
entry), 9 for a share, 3 for a detection or a range. So J^T W J and J^T u are sums of
small per-factor products (N, 3K, 3K) and (N, 3K), scattered into (n_x, n_x) and (n_x,) by
one ``np.bincount`` each, instead of dense products of the (rows, n_x) Jacobian with
itself. Measured on recorded graphs: 98 against 175 us a linearization at 16 drones (327
rows, 96 unknowns), 220 against 1830 us at 32 (1071 rows, 192 unknowns).

Columns of the reference drone (index -1, whose derivatives are dropped) go to three
extra columns n_x..n_x+2, cut off at the end.
"""

from __future__ import annotations

import numpy as np

from estimator.pgo.block import columns
from estimator.pgo.problem import Problem


class NormalRows:
    """J^T W J and J^T u of one problem's x-dependent rows (see the module docstring)."""

    def __init__(self, prob: Problem) -> None:
        self.prob = prob
        self.n = prob.n_x
        self.m = self.n + 3  # the reference drone's columns appended
        v0 = prob.varying.start
        self.rows = tuple(slice(s.start - v0, s.stop - v0) for s in prob.spans)
        # per block: (N, 3K) the columns of each factor's Jacobian blocks, in layout order
        self.cols = tuple(
            np.concatenate([columns(b.variables[slot], half, self.n) for slot, half in b.layout], 1)
            for b in prob.blocks
        )
        # per block: (N, 3K, 3K) flat indices into the (m, m) information
        self.pairs = tuple(c[:, :, None] * self.m + c[:, None, :] for c in self.cols)
        self.flat = np.concatenate([np.zeros(0, np.int64), *(c.ravel() for c in self.cols)])

    def values(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        """Per block, (N, dim, 3K) each factor's rows at x over its columns."""
        return tuple(np.concatenate(ev.jacobians, axis=2) for ev in self.prob.evaluate(x))

    def information(
        self, V: tuple[np.ndarray, ...], w: np.ndarray, only: np.ndarray | None = None
    ) -> np.ndarray:
        """(n_x, n_x) sum over the rows of w_r J_r^T J_r, with V from :meth:`values` and
        w (varying rows,) the row weights; ``only`` (varying rows,) bool: just the factors
        with such a row."""
        vals, idx = [np.zeros(0)], [np.zeros(0, np.int64)]
        for Vb, pairs, rows in zip(V, self.pairs, self.rows, strict=True):
            wb = w[rows].reshape(Vb.shape[0], Vb.shape[1], 1)
            if only is not None:
                sel = only[rows].reshape(Vb.shape[0], -1).any(axis=1)
                Vb, wb, pairs = Vb[sel], wb[sel], pairs[sel]
            vals.append(np.matmul(np.swapaxes(Vb, 1, 2), Vb * wb).ravel())
            idx.append(pairs.ravel())
        H = np.bincount(np.concatenate(idx), np.concatenate(vals), minlength=self.m * self.m)
        return H.reshape(self.m, self.m)[: self.n, : self.n]

    def gradient(self, V: tuple[np.ndarray, ...], u: np.ndarray) -> np.ndarray:
        """(n_x,) J^T u over the rows, u (varying rows,)."""
        vals = [np.zeros(0)] + [
            (Vb * u[rows].reshape(Vb.shape[0], Vb.shape[1], 1)).sum(axis=1).ravel()
            for Vb, rows in zip(V, self.rows, strict=True)
        ]
        g = np.bincount(self.flat, np.concatenate(vals), minlength=self.m)
        out: np.ndarray = g[: self.n]
        return out
