"""The set of drones an observer estimates, and carrying its state over when the set
changes (:meth:`estimator.local.LocalEstimator.set_neighbours`)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from estimator.propagation import block_diagonal


def neighbour_ids(
    n: int, self_id: int, neighbours: Sequence[int] | np.ndarray | None
) -> np.ndarray:
    """The sorted ids (P,) of the drones estimated: ``neighbours`` (default every drone
    but the observer), checked."""
    if neighbours is None:
        return np.array([j for j in range(n) if j != self_id], dtype=np.int64)
    ids = np.unique(np.asarray(list(neighbours), dtype=np.int64))
    if ids.size and (ids[0] < 0 or ids[-1] >= n or self_id in ids):
        raise ValueError(
            f"neighbours {ids.tolist()} must be drones of [0, {n}) other than {self_id}"
        )
    return ids


def diagonal_covariances(var_t: np.ndarray, var_r: np.ndarray) -> np.ndarray:
    """(P, 6, 6) covariances over [phi (rad), t (m)] with isotropic ``var_r`` [rad^2] and
    ``var_t`` [m^2] (P,) on the diagonal, no correlation."""
    vt, vr = np.asarray(var_t, dtype=float), np.asarray(var_r, dtype=float)
    cov = np.zeros((vt.size, 6, 6))
    cov[:, [0, 1, 2], [0, 1, 2]] = vr[:, None]
    cov[:, [3, 4, 5], [3, 4, 5]] = vt[:, None]
    return cov


def carried_joint(joint: np.ndarray, old_slot: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """The joint covariance (6P', 6P') of a new set: the old ``joint`` (6P, 6P) among the
    drones that stay (``old_slot`` (P',): each new variable's old index, < 0 if it
    enters), ``blocks`` (P', 6, 6) on the diagonal of those that enter."""
    kept = old_slot >= 0
    out = block_diagonal(blocks)
    rows = (6 * old_slot[kept, None] + np.arange(6)).reshape(-1)
    at = (6 * np.flatnonzero(kept)[:, None] + np.arange(6)).reshape(-1)
    out[np.ix_(at, at)] = joint[np.ix_(rows, rows)]
    return out
