"""How far a neighbour's word is from what this drone measures itself (pure, no I/O).

Two tests, in standard deviations, for a drone to notice a neighbour that lies (or is
broken): its odometry against this drone's own UWB range to it, and its shared estimates
against this drone's own estimates of the same drones. The agent quarantines a neighbour
that keeps failing them (:mod:`agents.trust`).
"""

from __future__ import annotations

import numpy as np


def range_innovations(
    t_prior: np.ndarray, var_t: np.ndarray, ranges_m: np.ndarray, sigma_m: float
) -> np.ndarray:
    """|| ||t_j|| - d_j || / sqrt(var_j + sigma^2) of each neighbour with a range.

    t_prior: (P, 3) propagated prior positions [m; observer body frame]. var_t: (P,) their
    isotropic variances [m^2]. ranges_m: (P,) own UWB ranges [m], nan = none. sigma_m:
    the range's standard deviation [m]. Returns (P,) [sigmas], nan where no range.
    """
    d = np.linalg.norm(np.asarray(t_prior, dtype=float), axis=1)
    nu = np.abs(d - np.asarray(ranges_m, dtype=float))
    return nu / np.sqrt(np.maximum(np.asarray(var_t, dtype=float), 0.0) + sigma_m**2)


def share_disagreement(
    T_prior: np.ndarray,
    var_t: np.ndarray,
    var_r: np.ndarray,
    src: int,
    dst: np.ndarray,
    z: np.ndarray,
    var_z: np.ndarray,
) -> float:
    """The median over a share's targets of ||z - R_i_s^T (t_i_k - t_i_s)|| / sigma.

    T_prior: (P, 4, 4) this drone's priors of its neighbours [observer body frame];
    var_t, var_r: (P,) their isotropic position [m^2] and rotation [rad^2] variances.
    src: the sharing neighbour's index in them; dst: (K,) the targets' indices, -1 for
    this drone (at the origin). z: (K, 3) the neighbour's estimates t_s_k [m; its body
    frame], var_z: (K,) their variances [m^2]. sigma combines z's, both priors' and the
    sharer's heading error over the distance. Returns [sigmas], nan without targets.
    """
    if len(dst) == 0:
        return float("nan")
    dst = np.asarray(dst, dtype=np.int64)
    t = np.concatenate([T_prior[:, :3, 3], np.zeros((1, 3))])  # row -1: this drone
    var = np.concatenate([np.asarray(var_t, dtype=float), [0.0]])
    R_s = T_prior[src, :3, :3]
    diff = t[dst] - t[src]
    u = diff @ R_s  # R_s^T (t_k - t_s), one row per target
    dist2 = np.sum(diff * diff, axis=1)
    sigma2 = np.asarray(var_z, dtype=float) + var[dst] + var[src] + var_r[src] * dist2
    r = np.linalg.norm(np.asarray(z, dtype=float) - u, axis=1) / np.sqrt(np.maximum(sigma2, 1e-12))
    return float(np.median(r))
