"""Handing a localized neighbour over to the local estimator."""

from __future__ import annotations

import numpy as np

from estimator.local import LocalEstimator


def seat(estimator: LocalEstimator, drone: int, T: np.ndarray, cov: np.ndarray) -> None:
    """Make ``drone``'s pose (4, 4) T_i_j and (6, 6) covariance over [phi (rad), t (m)]
    the estimator's: its prior from the next frame on. Its correlations with the other
    neighbours are dropped (the cold start estimated it alone)."""
    slots = np.flatnonzero(estimator.others == drone)
    if slots.size == 0:
        raise ValueError(f"drone {drone} is not a neighbour of drone {estimator.config.self_id}")
    k = int(slots[0])
    estimator.T[k] = np.asarray(T, dtype=float)
    estimator.cov[k] = np.asarray(cov, dtype=float)
    if estimator.cov_joint is not None:
        rows = slice(6 * k, 6 * k + 6)
        estimator.cov_joint[rows, :] = 0.0
        estimator.cov_joint[:, rows] = 0.0
        estimator.cov_joint[rows, rows] = estimator.cov[k]
