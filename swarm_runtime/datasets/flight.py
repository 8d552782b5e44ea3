"""A recorded multi-robot flight, as the importers read it: motion capture, UWB ranges
between the robots, and the robots' own odometry where the dataset has it. Times are
seconds on the dataset's one clock; poses are in the motion capture's world frame W
(z up), bodies x forward, z up.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from estimator.geometry import make_pose


@dataclass(frozen=True)
class Trajectory:
    """One robot's poses over time: times_s (M,) [s], increasing; positions (M, 3)
    [m; W]; quaternions (M, 4) x, y, z, w [body in W]."""

    times_s: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray

    def poses_at(self, times_s: np.ndarray) -> np.ndarray:
        """(F, 4, 4) poses T_W_body at ``times_s`` (F,) [s] inside the trajectory's span:
        positions interpolated linearly, rotations by slerp."""
        t = np.asarray(times_s, dtype=float)
        pos = np.stack([np.interp(t, self.times_s, self.positions[:, k]) for k in range(3)], 1)
        rot = Slerp(self.times_s, Rotation.from_quat(self.quaternions))(t)
        return make_pose(rot.as_matrix(), pos)

    @property
    def span_s(self) -> tuple[float, float]:
        return float(self.times_s[0]), float(self.times_s[-1])

    def without(self, drop: np.ndarray) -> Trajectory:
        """The trajectory less the samples where ``drop`` (M,) is true."""
        keep = ~np.asarray(drop, dtype=bool)
        return Trajectory(self.times_s[keep], self.positions[keep], self.quaternions[keep])


MAX_TURN_RATE_DEG_S = 360.0  # [deg/s] faster than any robot here turns (MILUV: 103 at most)
TURN_TOLERANCE_DEG = 15.0  # [deg] a step between two samples taken as real at any rate
# (MILUV's rigid-body fits step by up to 11.5 deg from one sample to the next and keep the
# new orientation; its glitch is 173 deg)


def _turn_deg(qa: np.ndarray, qb: np.ndarray) -> float:
    return float(np.rad2deg(2.0 * np.arccos(min(abs(float(np.dot(qa, qb))), 1.0))))


def orientation_glitches(
    times_s: np.ndarray,
    quaternions: np.ndarray,
    max_rate_deg_s: float = MAX_TURN_RATE_DEG_S,
    tolerance_deg: float = TURN_TOLERANCE_DEG,
) -> np.ndarray:
    """(M,) bool: the samples whose orientation is a motion capture glitch, a rigid body
    fitted the wrong way round for a moment (MILUV cirObstacles_3_random_0, ifo002, 43.2
    to 43.6 s: 173 degrees off and back).

    The samples split into runs at every step that turns more than ``tolerance_deg`` +
    ``max_rate_deg_s`` x the time between two samples. The longest run is good; going
    out from it, a run is good if it starts (ends) turned from the good sample before
    (after) it by no more than the same bound over the time between them, and a glitch
    otherwise. times_s (M,) [s], increasing; quaternions (M, 4) x, y, z, w, unit."""
    q = np.asarray(quaternions, dtype=float)
    t = np.asarray(times_s, dtype=float)
    out = np.zeros(len(t), dtype=bool)

    def fits(a: int, b: int) -> bool:
        return _turn_deg(q[a], q[b]) <= tolerance_deg + max_rate_deg_s * abs(t[b] - t[a])

    cuts = [k for k in range(1, len(t)) if not fits(k - 1, k)]
    if not cuts:
        return out
    starts, ends = [0, *cuts], [*cuts, len(t)]
    best = int(np.argmax(np.subtract(ends, starts)))
    last = ends[best] - 1
    for s, e in zip(starts[best + 1 :], ends[best + 1 :], strict=True):
        if fits(last, s):
            last = e - 1
        else:
            out[s:e] = True
    first = starts[best]
    for s, e in zip(starts[:best][::-1], ends[:best][::-1], strict=True):
        if fits(e - 1, first):
            first = s
        else:
            out[s:e] = True
    return out


@dataclass(frozen=True)
class RangeLog:
    """UWB ranges between robots (R rows): times_s (R,) [s]; observer (R,) the robot
    whose log holds the row (the one whose sensors the range joins); target (R,) the
    other robot; range_m (R,) [m] as measured; truth_m (R,) [m] the dataset's ground-truth
    range, nan where it has none; first_path_dbm (R,) [dBm] the received first path's
    power (a line-of-sight indicator: a blocked direct path arrives weaker), nan where the
    dataset has none."""

    times_s: np.ndarray
    observer: np.ndarray
    target: np.ndarray
    range_m: np.ndarray
    truth_m: np.ndarray
    first_path_dbm: np.ndarray

    @staticmethod
    def concat(logs: list[RangeLog]) -> RangeLog:
        return RangeLog(*(np.concatenate([getattr(g, f) for g in logs]) for f in _RANGE_FIELDS))


_RANGE_FIELDS = ("times_s", "observer", "target", "range_m", "truth_m", "first_path_dbm")


@dataclass(frozen=True)
class RealFlight:
    """name: the experiment; source: where it came from (dataset, folder or bag); robots:
    (N,) their names; mocap: (N,) ground truth; ranges: the inter-robot ranges; odometry:
    (N,) the robots' own odometry (poses in each robot's odometry frame), or None;
    obstacles: (K, 4) cylinders [x, y, radius, height] [m; W] the dataset tracks (for
    line of sight), maybe none; notes: what the reader changed in the data (one line
    each: the import's report and the recording's ``kept`` list say it)."""

    name: str
    source: str
    robots: tuple[str, ...]
    mocap: tuple[Trajectory, ...]
    ranges: RangeLog
    odometry: tuple[Trajectory, ...] | None = None
    obstacles: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    notes: tuple[str, ...] = ()

    @property
    def span_s(self) -> tuple[float, float]:
        """The time every robot's motion capture (and odometry) covers [s]."""
        tracks = list(self.mocap) + list(self.odometry or ())
        return max(t.span_s[0] for t in tracks), min(t.span_s[1] for t in tracks)
