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
    dst = np.asarray(dst, dtype=np.int64).reshape(-1)
    src_rows = np.full(dst.size, src, dtype=np.int64)
    group = np.zeros(dst.size, dtype=np.int64)
    return float(share_disagreements(T_prior, var_t, var_r, src_rows, dst, z, var_z, group, 1)[0])


def share_disagreements(
    T_prior: np.ndarray,
    var_t: np.ndarray,
    var_r: np.ndarray,
    src: np.ndarray,
    dst: np.ndarray,
    z: np.ndarray,
    var_z: np.ndarray,
    group: np.ndarray,
    n_groups: int,
) -> np.ndarray:
    """:func:`share_disagreement` of several shares at once: one row per (share, target).

    src, dst: (R,) the row's sharer and target indices in T_prior (dst -1: this drone);
    z: (R, 3), var_z: (R,) as there; group: (R,) the share of each row, 0 .. n_groups - 1.
    Returns (n_groups,) the median of each share's rows [sigmas], nan for a share
    without rows (one pass for all of a frame's shares: the loop over them had cost
    0.7-1.3 ms a frame at 16 drones).
    """
    out = np.full(n_groups, np.nan)
    if len(dst) == 0:
        return out
    src = np.asarray(src, dtype=np.int64)
    dst = np.asarray(dst, dtype=np.int64)
    t = np.concatenate([T_prior[:, :3, 3], np.zeros((1, 3))])  # row -1: this drone
    var = np.concatenate([np.asarray(var_t, dtype=float), [0.0]])
    diff = t[dst] - t[src]
    u = np.einsum("rk,rkl->rl", diff, T_prior[src, :3, :3])  # R_s^T (t_k - t_s) per row
    dist2 = np.sum(diff * diff, axis=1)
    sigma2 = np.asarray(var_z, dtype=float) + var[dst] + var[src] + var_r[src] * dist2
    r = np.linalg.norm(np.asarray(z, dtype=float) - u, axis=1) / np.sqrt(np.maximum(sigma2, 1e-12))
    order = np.lexsort((r, group))  # by share, then by value
    g, r = np.asarray(group)[order], r[order]
    first = np.searchsorted(g, np.arange(n_groups), side="left")
    count = np.searchsorted(g, np.arange(n_groups), side="right") - first
    has = count > 0
    lo = first[has] + (count[has] - 1) // 2
    hi = first[has] + count[has] // 2
    out[has] = 0.5 * (r[lo] + r[hi])
    return out
