"""Odometry propagation of relative poses and of neighbours' shared estimates.

Frames: observer i's body frame at time t. ``dT`` is a body-frame increment, the pose of a
drone's body at t in its own body frame at t-1 (4 x 4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimator.geometry import propagate_relative, skew


@dataclass(frozen=True)
class ProcessNoise:
    """Odometry noise per frame and per axis of *one* drone.

    trans_sigma_m: translation std per axis [m]. rot_sigma_rad: rotation std per axis [rad].
    stale_factor: variance multiplier applied when a neighbour's increment was lost and the
    last one is held instead [-].
    """

    trans_sigma_m: float = 0.1
    rot_sigma_rad: float = float(np.deg2rad(1.0))
    stale_factor: float = 4.0


def propagate_priors(T_i_j: np.ndarray, dT_i: np.ndarray, dT_j: np.ndarray) -> np.ndarray:
    """T_i_j(t) = inv(dT_i) T_i_j(t-1) dT_j.

    T_i_j: (P, 4, 4) neighbours in observer frame at t-1. dT_i: (4, 4). dT_j: (P, 4, 4).
    Returns (P, 4, 4) neighbours in observer frame at t.
    """
    return propagate_relative(T_i_j, dT_i, dT_j)


def _transition(
    T_prev: np.ndarray, T_new: np.ndarray, dT_i: np.ndarray, dT_j: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """F (P, 6, 6), each neighbour's error transition, and G (P, 6, 3), how the observer's
    rotation noise enters each neighbour's error (see :func:`propagate_covariance`)."""
    p = T_prev.shape[0]
    Ri_t = dT_i[:3, :3].T
    F = np.zeros((p, 6, 6))
    F[:, :3, :3] = np.swapaxes(dT_j[:, :3, :3], 1, 2)
    F[:, 3:, 3:] = Ri_t
    F[:, 3:, :3] = -Ri_t @ T_prev[:, :3, :3] @ skew(dT_j[:, :3, 3])
    return F, _observer_rotation_jacobian(T_new)


def _observer_rotation_jacobian(T_new: np.ndarray) -> np.ndarray:
    """G (P, 6, 3): how the observer's rotation noise enters each neighbour's error at
    T_new (P, 4, 4): dphi' -= R'^T m, dt' += skew(t') m."""
    return np.concatenate([-np.swapaxes(T_new[:, :3, :3], 1, 2), skew(T_new[:, :3, 3])], axis=1)


def propagate_covariance(
    cov: np.ndarray,
    T_prev: np.ndarray,
    T_new: np.ndarray,
    dT_i: np.ndarray,
    dT_j: np.ndarray,
    noise: ProcessNoise,
    stale: np.ndarray,
    include_observer: bool = True,
) -> np.ndarray:
    """First-order propagation of each neighbour's 6 x 6 error covariance.

    Error state of T_i_j: R = R_hat Exp(dphi), t = t_hat + dt, over x = [dphi (rad), dt (m)].
    With T' = inv(dT_i) T dT_j: dphi' = R_dTj^T dphi, dt' = R_dTi^T dt - R_dTi^T R_hat
    skew(p_dTj) dphi; the observer's rotation noise m enters as dphi' -= R'^T m and
    dt' += skew(t') m (so it couples rotation and position), the translation noises of both
    drones and the neighbour's rotation noise add isotropically.

    cov: (P, 6, 6). T_prev, T_new: (P, 4, 4) before / after. dT_i: (4, 4). dT_j: (P, 4, 4).
    stale: (P,) bool, noise times ``noise.stale_factor``. include_observer: False when the
    observer's own odometry error is estimated as a common variable (the PGO's ego
    variable) instead of being added to every neighbour independently. Returns (P, 6, 6).
    """
    p = cov.shape[0]
    F, G = _transition(T_prev, T_new, dT_i, dT_j)
    sr2, st2 = noise.rot_sigma_rad**2, noise.trans_sigma_m**2
    Q = sr2 * (G @ np.swapaxes(G, 1, 2)) if include_observer else np.zeros((p, 6, 6))
    Q[:, :3, :3] += sr2 * np.eye(3)
    Q[:, 3:, 3:] += (2.0 if include_observer else 1.0) * st2 * np.eye(3)
    Q *= np.where(stale, noise.stale_factor, 1.0)[:, None, None]
    out: np.ndarray = F @ cov @ np.swapaxes(F, 1, 2) + Q
    return 0.5 * (out + np.swapaxes(out, 1, 2))


def propagate_joint_covariance(
    cov: np.ndarray,
    T_prev: np.ndarray,
    T_new: np.ndarray,
    dT_i: np.ndarray,
    dT_j: np.ndarray,
    noise: ProcessNoise,
    stale: np.ndarray,
    include_observer: bool = True,
) -> np.ndarray:
    """:func:`propagate_covariance` of the joint (6P, 6P) covariance of all P neighbours.

    The neighbours' errors stay correlated after an optimization (through the shared
    factors and the ego variable); each block propagates as C'_ab = F_a C_ab F_b^T. The
    neighbours' own noises are independent (block-diagonal, times ``stale_factor`` for a
    stale one). The observer's own noise, with include_observer, is common to every
    neighbour: rotation through G_a, translation -I on each position, so it adds to the
    off-diagonal blocks too. Arguments as :func:`propagate_covariance`; cov: (6P, 6P).
    Returns (6P, 6P).
    """
    p = T_prev.shape[0]
    F, G = _transition(T_prev, T_new, dT_i, dT_j)
    sr2, st2 = noise.rot_sigma_rad**2, noise.trans_sigma_m**2
    own = np.zeros((p, 6, 6))
    own[:, :3, :3] = sr2 * np.eye(3)
    own[:, 3:, 3:] = st2 * np.eye(3)
    own *= np.where(stale, noise.stale_factor, 1.0)[:, None, None]
    # F C F^T block by block: rows a by F_a, then columns b by F_b (batched 6 x 6 products)
    left = (F @ cov.reshape(p, 6, 6 * p)).reshape(6 * p, p, 6).transpose(1, 0, 2)
    out: np.ndarray = (left @ np.swapaxes(F, 1, 2)).transpose(1, 0, 2).reshape(6 * p, 6 * p)
    out += block_diagonal(own)
    if include_observer:
        out += _observer_noise(G, noise)
    return 0.5 * (out + out.T)


def observer_noise(T_new: np.ndarray, noise: ProcessNoise) -> np.ndarray:
    """(6P, 6P) covariance that one frame of the observer's own odometry noise adds to its
    P neighbours at T_new (P, 4, 4): what :func:`propagate_joint_covariance` adds with
    include_observer. For a frame propagated without it (left to the PGO's ego variable)
    whose PGO then did not run."""
    return _observer_noise(_observer_rotation_jacobian(T_new), noise)


def _observer_noise(G: np.ndarray, noise: ProcessNoise) -> np.ndarray:
    """The observer's noise through G (P, 6, 3) for its rotation and -I on each position
    for its translation, common to every neighbour: (6P, 6P)."""
    p = G.shape[0]
    H = np.zeros((p, 6, 3))
    H[:, 3:, :] = -np.eye(3)
    Gs, Hs = G.reshape(6 * p, 3), H.reshape(6 * p, 3)
    out: np.ndarray = noise.rot_sigma_rad**2 * (Gs @ Gs.T) + noise.trans_sigma_m**2 * (Hs @ Hs.T)
    return out


def _block_index(p: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices (P, 6, 1), (P, 1, 6) of the P diagonal 6 x 6 blocks."""
    blk = 6 * np.arange(p)[:, None] + np.arange(6)
    return blk[:, :, None], blk[:, None, :]


def block_diagonal(blocks: np.ndarray) -> np.ndarray:
    """(P, 6, 6) blocks -> the (6P, 6P) block-diagonal matrix."""
    p = blocks.shape[0]
    out = np.zeros((6 * p, 6 * p))
    out[_block_index(p)] = blocks
    return out


def diagonal_blocks(joint: np.ndarray) -> np.ndarray:
    """(6P, 6P) -> its (P, 6, 6) diagonal blocks (a copy)."""
    out: np.ndarray = joint[_block_index(joint.shape[0] // 6)]
    return out


def bound_joint_covariance(cov: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """:func:`bound_covariance` of a joint (6P, 6P) covariance: rows and columns scaled so
    each variance lies in [lo, hi] (6,), keeping every correlation."""
    p = cov.shape[0] // 6
    d = np.clip(np.diagonal(cov), 1e-300, None)
    s = np.sqrt(np.clip(d, np.tile(lo, p), np.tile(hi, p)) / d)
    out: np.ndarray = cov * s[:, None] * s[None, :]
    return out


def sqrt_information(cov: np.ndarray) -> np.ndarray:
    """W with W^T W = inv(cov), stacked. cov: (P, 6, 6) symmetric positive definite."""
    info = np.linalg.inv(cov)
    info = 0.5 * (info + np.swapaxes(info, 1, 2))
    L = np.linalg.cholesky(info)
    out: np.ndarray = np.swapaxes(L, 1, 2)
    return out


def bound_covariance(cov: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Scale rows/columns so each variance lies in [lo, hi] (6,), keeping correlations."""
    d = np.clip(np.diagonal(cov, axis1=1, axis2=2), 1e-300, None)
    s = np.sqrt(np.clip(d, lo, hi) / d)
    out: np.ndarray = cov * s[:, :, None] * s[:, None, :]
    return out
