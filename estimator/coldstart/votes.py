"""A window of one observer's per-frame relative poses, propagated with the odometry,
and the vote on each neighbour: how many frames agree.

Every candidate pose T_i_j (a layout snapshot, a registration of a neighbour's shared
observations) is kept with its frame and carried forward with both drones' increments,
T <- inv(dT_i) T dT_j, the estimator's own propagation. Right poses of different frames
then agree within their odometry drift; a wrong one (a mirror image of the formation, a
heading fooled by fakes) is carried the wrong way by the neighbour's own motion, and
falls out of the agreement as soon as the drones have moved. A neighbour's vote is the
largest set of its candidates that agree with one of them (count of distinct frames).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from estimator.coldstart.layout import level_pose, wrap, yaw_of
from estimator.propagation import ProcessNoise

SNAPSHOT_SIGMA_M = 0.15  # [m] horizontal error of one candidate (range noise, NLOS bias)
SNAPSHOT_SIGMA_RAD = float(np.deg2rad(2.5))  # [rad] yaw error of one candidate
UNKNOWN_HEIGHT_SIGMA_M = 1.0  # [m] height of a neighbour no detection explained
SINGLE_HEIGHT_SIGMA_M = 0.5  # [m] height of a neighbour one detection explained
GATE_SIGMAS = 2.5  # candidates agree within this many standard deviations
MIN_VAR_M2 = 0.05  # [m^2] floor of a localized neighbour's position variance per axis
MIN_HEIGHT_VAR_M2 = 0.1  # [m^2] floor of its height variance
MIN_VAR_RAD2 = float(np.deg2rad(3.0) ** 2)  # [rad^2] floor of its yaw variance
# The candidates of one neighbour share their errors (a biased range biases the layout in
# every frame): their fused variance is inflated by this factor (measured on 8 rings: the
# normalized errors' 90th percentile 2.7 sigmas without it)
COV_INFLATION = 2.0
TILT_VAR_RAD2 = float(np.deg2rad(3.0) ** 2)  # [rad^2] roll and pitch: level flight


@dataclass(frozen=True)
class Vote:
    """Neighbour j's vote: ``count`` agreeing frames out of ``frames`` with a candidate,
    their fused pose (4, 4) T_i_j at the current frame and its (6, 6) covariance over
    [phi (rad), t (m)] (the estimator's convention); ``travel_m``: how far the neighbour
    moved horizontally since the oldest agreeing candidate [m; its own odometry]."""

    count: int
    frames: int
    T: np.ndarray
    cov: np.ndarray
    travel_m: float = 0.0


@dataclass
class PoseVotes:
    """The window of one observer's candidates for its N - 1 neighbours (one mirror
    hypothesis). Candidates older than ``window`` frames are dropped."""

    n: int
    window: int
    noise: ProcessNoise
    frames: list[int] = field(default_factory=list)
    poses: list[np.ndarray] = field(default_factory=list)  # (N, 4, 4) T_i_j per candidate set
    valid: list[np.ndarray] = field(default_factory=list)  # (N,) bool
    height: list[np.ndarray] = field(default_factory=list)  # (N,) bool, height known
    moved: list[np.ndarray] = field(default_factory=list)  # (N, 4, 4) each drone's motion since

    def propagate(self, frame: int, dT_self: np.ndarray, dT_others: np.ndarray) -> None:
        """Carry every candidate to ``frame`` with the increments of that frame.

        dT_self: (4, 4) own increment; dT_others: (N, 4, 4) the neighbours' (row i any).
        """
        inv_i = np.linalg.inv(dT_self)
        keep = [k for k, f in enumerate(self.frames) if frame - f < self.window]
        self.frames = [self.frames[k] for k in keep]
        self.poses = [inv_i[None] @ self.poses[k] @ dT_others for k in keep]
        self.valid = [self.valid[k] for k in keep]
        self.height = [self.height[k] for k in keep]
        self.moved = [self.moved[k] @ dT_others for k in keep]

    def add(self, frame: int, T: np.ndarray, valid: np.ndarray, height: np.ndarray) -> None:
        """Candidates of ``frame``: (N, 4, 4) poses, (N,) valid, (N,) height known."""
        if np.any(valid):
            self.frames.append(frame)
            self.poses.append(np.array(T, dtype=float))
            self.valid.append(np.array(valid, dtype=bool))
            self.height.append(np.array(height, dtype=bool))
            self.moved.append(np.tile(np.eye(4), (len(valid), 1, 1)))

    def check_range(self, j: int, frame: int, range_m: float, sigma_m: float) -> None:
        """Drop neighbour ``j``'s candidates whose distance disagrees with its range of
        this ``frame`` [m] (std ``sigma_m``) by more than GATE_SIGMAS, given their drift
        since their frames: a wrong heading carries the neighbour the wrong way, and its
        distance drifts off the ranges that come later."""
        for k, f in enumerate(self.frames):
            if not self.valid[k][j]:
                continue
            var = sigma_m**2 + 2.0 * (frame - f) * self.noise.trans_sigma_m**2
            if abs(np.linalg.norm(self.poses[k][j, :3, 3]) - range_m) > GATE_SIGMAS * np.sqrt(var):
                self.valid[k] = self.valid[k].copy()
                self.valid[k][j] = False

    def vote(self, j: int, frame: int) -> Vote | None:
        """Neighbour ``j``'s vote at ``frame`` (None without a candidate)."""
        rows = [k for k, v in enumerate(self.valid) if v[j]]
        if not rows:
            return None
        T = np.stack([self.poses[k][j] for k in rows])
        f = np.array([self.frames[k] for k in rows])
        agree = self._agreement(T, f)
        best = int(np.argmax([len(set(f[a])) for a in agree]))
        members = _clique(agree, agree[best])
        known = np.array([self.height[k][j] for k in rows])[members]
        pose, cov = self._fuse(T[members], frame - f[members], known)
        oldest = rows[int(np.flatnonzero(members)[np.argmin(f[members])])]
        travel = float(np.linalg.norm(self.moved[oldest][j, :2, 3]))
        return Vote(len(set(f[members])), len(set(f)), pose, cov, travel)

    def _agreement(self, T: np.ndarray, f: np.ndarray) -> np.ndarray:
        """(C, C) bool: candidate pairs within GATE_SIGMAS of each other, horizontally
        and in yaw, given both candidates' errors and the drift between their frames."""
        gap = np.abs(f[:, None] - f[None, :])
        drift_t = 2.0 * gap * self.noise.trans_sigma_m**2  # two drones' increments
        drift_r = 2.0 * gap * self.noise.rot_sigma_rad**2
        xy = T[:, :2, 3]
        d = np.linalg.norm(xy[:, None] - xy[None, :], axis=2)
        dyaw = np.abs(wrap(yaw_of(T)[:, None] - yaw_of(T)[None, :]))
        var_t = 2.0 * SNAPSHOT_SIGMA_M**2 + drift_t
        var_r = 2.0 * SNAPSHOT_SIGMA_RAD**2 + drift_r
        out: np.ndarray = (d < GATE_SIGMAS * np.sqrt(var_t)) & (dyaw < GATE_SIGMAS * np.sqrt(var_r))
        return out

    def _fuse(
        self, T: np.ndarray, age: np.ndarray, known: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Inverse-variance mean of agreeing candidates (C, 4, 4) of ages (C,) [frames];
        heights only from the candidates whose height is known (``known``, (C,) bool)."""
        w_t = 1.0 / (SNAPSHOT_SIGMA_M**2 + 2.0 * age * self.noise.trans_sigma_m**2)
        w_r = 1.0 / (SNAPSHOT_SIGMA_RAD**2 + 2.0 * age * self.noise.rot_sigma_rad**2)
        xy = (w_t[:, None] * T[:, :2, 3]).sum(axis=0) / w_t.sum()
        yaw = float(np.angle((w_r * np.exp(1j * yaw_of(T))).sum()))
        scatter_xy = float((w_t * np.sum((T[:, :2, 3] - xy) ** 2, axis=1)).sum() / w_t.sum()) / 2
        scatter_yaw = float((w_r * wrap(yaw_of(T) - yaw) ** 2).sum() / w_r.sum())
        var_xy = max(1.0 / float(w_t.sum()), scatter_xy, MIN_VAR_M2)
        var_yaw = max(1.0 / float(w_r.sum()), scatter_yaw, MIN_VAR_RAD2)
        z, var_z = _height(T[known, 2, 3])
        var = COV_INFLATION * np.array([var_yaw, var_xy, var_xy, max(var_z, MIN_HEIGHT_VAR_M2)])
        cov = np.diag([TILT_VAR_RAD2, TILT_VAR_RAD2, *var])
        return level_pose(np.array(yaw), np.array([xy[0], xy[1], z])), cov


def _height(z: np.ndarray) -> tuple[float, float]:
    """A robust height from the candidates' heights (K,) [m] (an explained detection may
    be the wrong drone's, at the right azimuth but another elevation): the median, with
    the variance of a median of a MAD-scaled spread; 0 and UNKNOWN_HEIGHT_SIGMA_M without
    any, SINGLE_HEIGHT_SIGMA_M from one."""
    if z.size == 0:
        return 0.0, UNKNOWN_HEIGHT_SIGMA_M**2
    if z.size == 1:
        return float(z[0]), SINGLE_HEIGHT_SIGMA_M**2
    mid = float(np.median(z))
    sigma = 1.4826 * float(np.median(np.abs(z - mid)))
    return mid, 1.57 * sigma**2 / z.size


def _clique(agree: np.ndarray, members: np.ndarray) -> np.ndarray:
    """The members (C,) bool, without those that disagree with others (the one with the
    most disagreements first) until every pair of them agrees: a chain of candidates
    drifting away (a wrong heading carried by the odometry) agrees only link by link."""
    members = members.copy()
    while True:
        idx = np.flatnonzero(members)
        bad = (~agree[np.ix_(idx, idx)]).sum(axis=1)
        if bad.max(initial=0) == 0:
            return members
        members[idx[int(np.argmax(bad))]] = False
