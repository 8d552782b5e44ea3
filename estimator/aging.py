"""A neighbour's share of an earlier frame, brought to the current frame by odometry.

On a network that delays, a neighbour's front end of frame k' often comes after this
agent optimized frame k' (:mod:`agents.core`). It still holds information: the share's
positions t_s_j(k') of the targets j in the sender s's body frame, carried to frame
k > k' through the odometry increments of s and of j between the two frames,

    T_s_j(k) = inv(D_s) T_s_j(k') D_j,    so    t_s_j(k) = inv(D_s) (t_s_j(k') + R_s_j(k') t(D_j)),

with D_x the motion of drone x from k' to k (the product of its increments k'+1 .. k,
:meth:`agents.neighbours.NeighbourTable.chain`). The share carries no rotation R_s_j; it is
taken from the observer's own estimate at frame k, R_s_j(k') = R(D_s) R_s_i R_i_j R(D_j)^T,
which enters only through the targets' motion t(D_j), a fraction of a metre.

The odometry between the frames is noisy (per axis and frame ``trans_sigma_m`` and
``rot_sigma_rad``, :class:`estimator.propagation.ProcessNoise`) and that noise is not in
the share: every frame of age adds, per axis, the translation noise of both increments
(s's and j's) and the rotation noise of s's increment acting on the lever t_s_j,

    var += age (2 trans_sigma_m^2 + (rot_sigma_rad |t_s_j|)^2),

so an old share weighs less and a fresh one (age 0) is used as it came.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from estimator.frame import Share
from estimator.propagation import ProcessNoise

Chain = Callable[[int], np.ndarray | None]
"""drone id -> its (4, 4) motion from the share's frame to now, None where unknown."""


def bring_forward(
    share: Share,
    age: int,
    chain: Chain,
    rotation: Callable[[int], np.ndarray],
    noise: ProcessNoise,
) -> Share | None:
    """``share`` (of ``age`` frames ago) as a share of the current frame; None when the
    sender's own motion since is unknown.

    chain: each drone's motion since the share's frame (:data:`Chain`); a target whose
        motion is unknown is dropped from the share.
    rotation: drone id -> R_i_j (3, 3), the observer's current estimate of its rotation
        (the identity for the observer itself).
    """
    if age <= 0:
        return share
    D_s = chain(share.src)
    if D_s is None:
        return None
    ids = np.asarray(share.ids, dtype=np.int64).reshape(-1)
    t = np.asarray(share.t, dtype=float).reshape(-1, 3)
    R_s_now = rotation(share.src).T  # R_s_i(k): the sender's frame from ours, now
    R_back = D_s[:3, :3]  # s at k' <- s at k
    chains = [chain(int(j)) for j in ids]
    keep = np.array([D is not None for D in chains], dtype=bool)
    out = t.copy()
    if keep.any():
        D = np.stack([c for c in chains if c is not None])  # (K, 4, 4) the kept targets'
        R_j = np.stack([rotation(int(j)) for j in ids[keep]])  # (K, 3, 3) R_i_j now
        R_s_j_then = R_back @ R_s_now @ R_j @ np.swapaxes(D[:, :3, :3], 1, 2)
        p = t[keep] + (R_s_j_then @ D[:, :3, 3, None])[..., 0]
        out[keep] = (p - D_s[:3, 3]) @ D_s[:3, :3]  # D_s^T (p - t_s), row-wise
    lever = np.linalg.norm(t, axis=1)
    var = np.asarray(share.var, dtype=float).reshape(-1) + age * (
        2.0 * noise.trans_sigma_m**2 + (noise.rot_sigma_rad * lever) ** 2
    )
    ranges = None if share.ranges_m is None else np.full(ids.size, np.nan)  # of then, not now
    observed = np.asarray(share.observed, dtype=bool).reshape(-1) & keep
    return replace(share, t=out, var=var, observed=observed, ranges_m=ranges)
