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
from estimator.pgo.factors import DetectionFactors, RangeFactors


def kalman_update(
    T: np.ndarray,
    cov_joint: np.ndarray,
    detections: DetectionFactors,
    ranges: RangeFactors,
    huber_delta: float = 2.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Fuse position and range measurements with the joint prior.

    T: (P, 4, 4) prior poses of the neighbours [observer body frame]. cov_joint: (6P, 6P)
    prior covariance over [phi_j (rad), t_j (m)] per neighbour. detections: the PGO's
    detection factors of the frame (M matched neighbours, positions [m; observer body
    frame], isotropic variances [m^2]); ranges: its UWB range factors (K neighbours, [m],
    variances [m^2]). Only their data are read: the update linearizes them itself (its
    rows are not whitened). Returns the posterior (P, 4, 4) poses and (6P, 6P) covariance
    (new arrays; the inputs are not changed).
    """
    p = T.shape[0]
    t = T[:, :3, 3]
    obs_idx, range_idx = detections.idx, ranges.idx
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
        nu[: 3 * m] = (detections.t - t[obs_idx]).reshape(-1)
        var[: 3 * m] = np.repeat(detections.var, 3)
    if k:
        tk = t[range_idx]
        dist = np.maximum(np.linalg.norm(tk, axis=1), 1e-6)
        rk = 3 * m + np.arange(k)
        H[rk[:, None], 6 * range_idx[:, None] + 3 + np.arange(3)] = tk / dist[:, None]
        nu[3 * m :] = ranges.d - dist
        var[3 * m :] = ranges.var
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
