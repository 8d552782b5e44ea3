"""(Re)joining without ground truth: a neighbour's full state as this drone's start.

A restarted or late agent waits for every live neighbour's :class:`StateMsg` (sent every
second and at once when a neighbour's liveliness token comes back), starts from the best
one (:func:`best_first`), and re-anchors the borrowed view on its first detections
(:func:`realigned`). docs/reliability.md has the protocol and the figures.
"""

from __future__ import annotations

import numpy as np

from estimator.geometry import pose_from_rotvec, rotvec_of
from estimator.local import MAX_VAR_M2, MAX_VAR_RAD2, LocalEstimator
from estimator.relocalize import align_rotation, level, rotate_view_by
from swarm_runtime.wire import StateMsg

REJOIN_ROT_SIGMA_RAD = float(np.deg2rad(10.0))  # [rad] a neighbour's stale view of us
STATE_PERIOD_FRAMES = 10  # full-state broadcast period (and on a neighbour's (re)join)


def state_due(frame: int, drone: int) -> bool:
    """Whether ``drone`` broadcasts its full state after ``frame``: every
    ``STATE_PERIOD_FRAMES``-th frame, staggered by drone id (measured at 16 drones on 2
    cores: every agent's state on the same frames made those frames late together)."""
    return (frame - drone) % STATE_PERIOD_FRAMES == 0


def state_of(est: LocalEstimator, drone: int, frame: int) -> StateMsg:
    """``drone``'s full estimate at ``frame`` as the state message it broadcasts."""
    full = est.estimate()
    o = est.others
    return StateMsg(
        frame=max(frame, 0),
        drone=drone,
        ids=o.copy(),
        rotvec=rotvec_of(full.T_i_j[o]),
        t=full.t_i_j[o],
        var=full.var_t[o],
    )


def best_first(states: list[StateMsg], drone: int) -> list[StateMsg]:
    """The states in the order to try them: newest first, then the neighbour most
    certain about ``drone`` (a reproducible choice)."""

    def quality(state: StateMsg) -> tuple[int, float]:
        mine = [v for j, v in zip(state.ids, state.var, strict=True) if int(j) == drone]
        return (-state.frame, mine[0] if mine else float("inf"))

    return sorted(states, key=quality)


def start_from(
    state: StateMsg, drone: int, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Drone ``drone``'s start from neighbour s's state: T_i_j = inv(T_s_i) T_s_j over the
    ``n`` drones (levelled: only the yaw of each rotation is kept) and variances grown by
    a 10-degree heading error over each distance, the caps for drones s's state does not
    hold; (T (n, 4, 4), var_t (n,) [m^2], var_r (n,) [rad^2]), or None if s's state has no
    estimate of ``drone``."""
    ids = [int(j) for j in state.ids]
    if drone not in ids:
        return None
    s = state.drone
    T_s = np.tile(np.eye(4), (n, 1, 1))
    var_s = np.zeros(n)
    for k, j in enumerate(ids):
        if 0 <= j < n:
            T_s[j] = pose_from_rotvec(state.rotvec[k], state.t[k])
            var_s[j] = state.var[k]
    T_s = level(T_s)
    T = np.linalg.inv(T_s[drone])[None] @ T_s
    T[drone] = np.eye(4)
    d = np.linalg.norm(T[:, :3, 3], axis=1)
    var_r = np.full(n, REJOIN_ROT_SIGMA_RAD**2)
    var_t = var_s + var_s[drone] + (REJOIN_ROT_SIGMA_RAD * d) ** 2 + 0.05
    var_t[s] = var_s[drone] + 0.05
    # a state lists the sender's neighbourhood only (estimator.max_neighbours): the drones
    # it does not hold are unknown, at the variance caps
    known = np.zeros(n, dtype=bool)
    known[[j for j in ids if 0 <= j < n]] = True
    known[s] = True
    var_t[~known], var_r[~known] = MAX_VAR_M2, MAX_VAR_RAD2
    return T, var_t, var_r


def realigned(est: LocalEstimator, drone: int, bearings: np.ndarray, span_deg: float) -> bool:
    """Remove the common rotation error of a borrowed view, the one that best explains
    this frame's ``bearings`` (D, 3); False if there was none to remove.

    (Tried also when detections matched nothing for 5 frames, e.g. after a blackout: it
    made blackout-5 worse, 1.01 m vs 0.35 m, so it is used only on rejoin.)"""
    R = align_rotation(est.T[:, :3, 3], bearings, span_deg=span_deg)
    if np.allclose(R, np.eye(3)):
        return False
    full = est.estimate()
    T = rotate_view_by(full.T_i_j, R)
    T[drone] = np.eye(4)
    est.reset(T, full.var_t, full.var_r)
    return True
