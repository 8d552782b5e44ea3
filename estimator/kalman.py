"""A Kalman update of the neighbours' priors with the frame's own measurements.

The frames on which an agent does not run its PGO (``pgo.period_frames`` > 1, or a
realtime agent behind, see :mod:`agents.agent`) end with this update instead of letting
the matched positions replace their priors: the matched detections' positions and the
observer's own UWB ranges are fused with the propagated joint prior, one linearization,
in the PGO's error convention (R = R_prior exp(phi), t = t_prior + dt). The neighbours'
shared observations stay the PGO's: they need the sender's pose and its correlations.

Robustness as in the PGO: a measurement whose innovation is more than ``huber_delta``
standard deviations gets the Huber weight (its variance scaled up once, IRLS).
"""

from __future__ import annotations

import numpy as np

from estimator.geometry import so3_exp


def kalman_update(
    T: np.ndarray,
    cov_joint: np.ndarray,
    obs_idx: np.ndarray,
    obs_t: np.ndarray,
    obs_var: np.ndarray,
    range_idx: np.ndarray,
    range_m: np.ndarray,
    range_var: float,
    huber_delta: float = 2.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Fuse position and range measurements with the joint prior.

    T: (P, 4, 4) prior poses of the neighbours [observer body frame]. cov_joint: (6P, 6P)
    prior covariance over [phi_j (rad), t_j (m)] per neighbour. obs_idx: (M,) neighbours
    with a matched detection, obs_t: (M, 3) its position [m], obs_var: (M,) isotropic
    variance [m^2]. range_idx: (K,) neighbours with a UWB range, range_m: (K,) [m],
    range_var: range variance [m^2]. Returns the posterior (P, 4, 4) poses and (6P, 6P)
    covariance (new arrays; the inputs are not changed).
    """
    p = T.shape[0]
    t = T[:, :3, 3]
    m, k = obs_idx.size, range_idx.size
    rows = 3 * m + k
    if rows == 0:
        return T.copy(), cov_joint.copy()
    H = np.zeros((rows, 6 * p))
    nu = np.empty(rows)
    var = np.empty(rows)
    if m:
        r3 = np.arange(3 * m)
        H[r3, (6 * np.repeat(obs_idx, 3) + 3 + np.tile(np.arange(3), m))] = 1.0
        nu[: 3 * m] = (obs_t - t[obs_idx]).reshape(-1)
        var[: 3 * m] = np.repeat(obs_var, 3)
    if k:
        tk = t[range_idx]
        dist = np.maximum(np.linalg.norm(tk, axis=1), 1e-6)
        rk = 3 * m + np.arange(k)
        H[rk[:, None], 6 * range_idx[:, None] + 3 + np.arange(3)] = tk / dist[:, None]
        nu[3 * m :] = range_m - dist
        var[3 * m :] = range_var
    PHt = cov_joint @ H.T  # (6P, rows)
    s = np.einsum("ij,ji->i", H, PHt) + var  # innovation variances, one by one
    z = np.abs(nu) / np.sqrt(s)
    var = np.where(z > huber_delta, var + s * (z / huber_delta - 1.0), var)  # Huber weight
    S = H @ PHt + np.diag(var)
    K = np.linalg.solve(S, PHt.T).T  # (6P, rows)
    dx = (K @ nu).reshape(p, 6)
    out = T.copy()
    out[:, :3, :3] = T[:, :3, :3] @ so3_exp(dx[:, :3])
    out[:, :3, 3] = t + dx[:, 3:]
    post = cov_joint - K @ PHt.T
    return out, 0.5 * (post + post.T)


__all__ = ["kalman_update"]
