"""The cold start of one observer: which neighbours are localized, and where.

Each frame (:meth:`ColdStart.step`) adds candidate poses of the neighbours still
initializing to the vote windows (:mod:`estimator.coldstart.votes`):

- a layout snapshot (:mod:`estimator.coldstart.layout`) from every pairwise range the
  observer knows (its own, and those its neighbours share, each kept until it is
  ``range_max_age_frames`` old: ranges come when they come) and the anonymous bearings of
  the observer and of the neighbours that shared theirs; one snapshot per mirror image
  until the odometry has told them apart;
- a registration of a neighbour's shared matched positions (ID-aware: target ids) onto the
  observer's own estimates of the same drones, once the observer has localized some of
  them (:func:`register_level`): this reaches the neighbours whose headings the layout
  cannot fix, and pairs that never see each other.

A neighbour is localized when ``min_votes`` frames of its window agree, and they are at
least ``vote_share`` of its frames with a candidate; it then gets the fused pose and an
honest covariance (:class:`~estimator.coldstart.votes.Vote`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from estimator.coldstart.layout import (
    complete_drones,
    layout_poses,
    layout_yaw,
    level_pose,
    planar_layout,
)
from estimator.coldstart.votes import PoseVotes
from estimator.propagation import ProcessNoise

MIN_SPREAD_M = 1.0  # [m] a registration needs its points this far apart (horizontally)
MAX_RESIDUAL_M = 0.5  # [m] and its points to fit within this (RMS)
ANCHOR_M = 1.0  # [m] a snapshot must place the localized neighbours this close (median)
MUTUAL_MAX_DRONES = 3  # swarms this small also vote on mutual detections (no ring to fool)
LEVEL_GATE = 0.15  # two level drones' bearings of each other: |a_z + b_z| below this
RANGE_SIGMA_M = 0.2  # [m] a real range's error (MILUV: 0.18 m std, docs/results.md)


@dataclass(frozen=True)
class ColdStartConfig:
    """window_frames: candidates are kept this long [frames]; min_votes: agreeing frames a
    neighbour needs; vote_share: ... and this fraction of its frames with a candidate;
    mirror_ratio: a mirror image is chosen when its votes outnumber the other's by this
    factor (plus min_votes); range_max_age_frames: a pair's last range is used this long;
    pair_window_frames: the window of the mutual-detection candidates (small swarms), whose
    agreeing candidates must span pair_travel_m of the neighbour's own horizontal motion."""

    n_drones: int
    self_id: int
    noise: ProcessNoise = field(default_factory=ProcessNoise)
    window_frames: int = 15
    min_votes: int = 4
    vote_share: float = 0.6
    mirror_ratio: float = 1.3
    range_max_age_frames: int = 15
    pair_window_frames: int = 100
    pair_travel_m: float = 2.0


@dataclass(frozen=True)
class Localized:
    """A neighbour just localized: its pose (4, 4) T_i_j [m; observer body frame] and (6, 6)
    covariance over [phi (rad), t (m)]."""

    drone: int
    T: np.ndarray
    cov: np.ndarray


@dataclass(frozen=True)
class SharedView:
    """What neighbour ``src`` shared this frame: its front-end positions t (K, 3) of
    targets ids (K,) [m; src's body frame] and which of them it matched (K,) bool."""

    src: int
    ids: np.ndarray
    t: np.ndarray
    observed: np.ndarray


class RangeBook:
    """The last UWB range of every ordered pair of N drones and the frame it came in."""

    def __init__(self, n: int) -> None:
        self.range_m = np.full((n, n), np.nan)
        self.frame = np.full((n, n), -(10**9))

    def record(self, frame: int, src: int, ids: np.ndarray, ranges_m: np.ndarray) -> None:
        """Drone ``src``'s ranges (K,) [m] to drones ``ids`` (K,) at ``frame`` (nan and
        negative: none)."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        r = np.asarray(ranges_m, dtype=float).reshape(-1)
        n = self.range_m.shape[0]
        ok = np.isfinite(r) & (r > 0) & (ids >= 0) & (ids < n) & (ids != src)
        self.range_m[src, ids[ok]] = r[ok]
        self.frame[src, ids[ok]] = frame

    def matrix(self, frame: int, max_age: int) -> np.ndarray:
        """(N, N) symmetric ranges at ``frame`` [m]: the mean of both directions' ranges
        not older than ``max_age`` frames, nan where neither is; 0 on the diagonal."""
        fresh = frame - self.frame < max_age
        r = np.where(fresh, self.range_m, np.nan)
        both = np.stack([r, r.T])
        count = np.isfinite(both).sum(axis=0)
        out = np.where(count > 0, np.nansum(both, axis=0) / np.maximum(count, 1), np.nan)
        np.fill_diagonal(out, 0.0)
        return out


def register_level(p_i: np.ndarray, p_j: np.ndarray) -> np.ndarray | None:
    """The level pose T_i_j with p_i ~ T_i_j p_j (4-DoF Procrustes: yaw from the
    horizontal parts, then the translation), or None when the points (K, 3) [m] spread
    less than MIN_SPREAD_M horizontally or fit worse than MAX_RESIDUAL_M (RMS)."""
    if len(p_i) < 2:
        return None
    a, b = p_i - p_i.mean(axis=0), p_j - p_j.mean(axis=0)
    if np.linalg.norm(b[:, :2], axis=1).max() < MIN_SPREAD_M / 2.0:
        return None
    cross = float((b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0]).sum())
    dot = float((b[:, 0] * a[:, 0] + b[:, 1] * a[:, 1]).sum())
    T = level_pose(np.array(np.arctan2(cross, dot)), np.zeros(3))
    T[:3, 3] = p_i.mean(axis=0) - T[:3, :3] @ p_j.mean(axis=0)
    fit = (T[:3, :3] @ p_j.T).T + T[:3, 3] - p_i
    if np.sqrt(np.mean(np.sum(fit**2, axis=1))) > MAX_RESIDUAL_M:
        return None
    return T


class ColdStart:
    """Observer ``config.self_id``'s cold start; ``localized``: (N,) bool, the drones it
    starts with (itself always; the plan's neighbours, with no cold start, all of them)."""

    def __init__(self, config: ColdStartConfig, localized: np.ndarray) -> None:
        self.config = config
        self.localized = np.array(localized, dtype=bool)
        self.localized[config.self_id] = True
        self.ranges = RangeBook(config.n_drones)
        n, w = config.n_drones, config.window_frames
        self.votes = {m: PoseVotes(n, w, config.noise) for m in (1, -1)}
        self.mirror: int | None = 1 if n <= 2 else None  # two drones have no mirror image
        self._layout = np.full((n, 2), np.nan)
        self._since = 2**62  # the frame of the first snapshot
        small = n <= MUTUAL_MAX_DRONES
        self.pairs = PoseVotes(n, config.pair_window_frames, config.noise) if small else None

    @property
    def initializing(self) -> np.ndarray:
        """(K,) ids of the neighbours not localized yet."""
        return np.flatnonzero(~self.localized)

    def step(
        self,
        frame: int,
        dT_self: np.ndarray,
        dT_others: np.ndarray,
        bearings: dict[int, np.ndarray],
        estimates: np.ndarray,
        shares: list[SharedView],
    ) -> list[Localized]:
        """One frame: propagate, add this frame's candidates, vote.

        dT_self: (4, 4) and dT_others: (N, 4, 4) the frame's increments; bearings: drone ->
        (D, 3) anonymous bearings of this frame [its body frame] (the observer's own and
        the neighbours' that shared them); estimates: (N, 4, 4) the observer's current
        T_i_j (used for the localized drones); shares: the neighbours' matched positions.
        Ranges come through :attr:`ranges` (:meth:`RangeBook.record`) before the call.
        """
        if not self.initializing.size:
            return []
        for v in self._live():
            v.propagate(frame, dT_self, dT_others)
        self._add_layout(frame, bearings, estimates)
        if self.pairs is not None:
            self.pairs.propagate(frame, dT_self, dT_others)
            self._add_mutual(frame, bearings)
        if self.mirror is not None:
            self._add_registrations(frame, estimates, shares)
        else:
            self._choose_mirror(frame)
        found = [] if self.mirror is None else self._localize(frame, self.votes[self.mirror])
        if self.pairs is not None:
            found += self._localize(frame, self.pairs, self.config.pair_travel_m)
        return found

    def _live(self) -> list[PoseVotes]:
        return list(self.votes.values()) if self.mirror is None else [self.votes[self.mirror]]

    def _add_layout(
        self, frame: int, bearings: dict[int, np.ndarray], estimates: np.ndarray
    ) -> None:
        """One layout snapshot per live mirror image (none without the observer's own
        bearings or without three drones' ranges), unless it places the neighbours
        already localized away from their estimates (a heading fooled by a ring's
        symmetry: a regular ring looks alike turned by the angle between two
        neighbours)."""
        c, i = self.config, self.config.self_id
        dist = self.ranges.matrix(frame, c.range_max_age_frames)
        idx = complete_drones(dist, i)
        if idx.size < 2 or i not in bearings:
            return
        sub = dist[np.ix_(idx, idx)]
        layout = planar_layout(sub, self._layout[idx])
        self._layout = np.full_like(self._layout, np.nan)
        self._layout[idx] = layout
        b = [bearings.get(int(d), np.zeros((0, 3))) for d in idx]
        o = int(np.flatnonzero(idx == i)[0])
        for mirror in (1, -1) if self.mirror is None else (self.mirror,):
            lay = layout * np.array([1.0, float(mirror)])
            fixes = [layout_yaw(np.delete(lay - lay[m], m, axis=0), b[m]) for m in range(idx.size)]
            T_sub, valid_sub, height_sub = layout_poses(lay, o, fixes, sub, b)
            T, valid, height = (
                np.tile(np.eye(4), (c.n_drones, 1, 1)),
                *np.zeros((2, c.n_drones), bool),
            )
            T[idx], valid[idx], height[idx] = T_sub, valid_sub, height_sub
            if _agrees(T, valid & self.localized, estimates):
                self.votes[mirror].add(frame, T, valid & ~self.localized, height)

    def _add_registrations(
        self, frame: int, estimates: np.ndarray, shares: list[SharedView]
    ) -> None:
        """Candidates from the shares of neighbours still initializing: their matched
        positions of drones this observer has localized (itself included)."""
        n, i = self.config.n_drones, self.config.self_id
        T, valid = np.tile(np.eye(4), (n, 1, 1)), np.zeros(n, bool)
        for sh in shares:
            j = int(sh.src)
            if not 0 <= j < n or self.localized[j]:
                continue
            ids = np.asarray(sh.ids, dtype=np.int64)
            ok = np.asarray(sh.observed, dtype=bool) & (ids >= 0) & (ids < n) & (ids != j)
            ok &= self.localized[np.clip(ids, 0, n - 1)] & np.isfinite(sh.t).all(axis=1)
            if ok.sum() < 2:
                continue
            p_i = np.where((ids[ok] == i)[:, None], 0.0, estimates[ids[ok], :3, 3])
            pose = register_level(p_i, np.asarray(sh.t, dtype=float)[ok])
            if pose is not None:
                T[j], valid[j] = pose, True
        self.votes[self.mirror or 1].add(frame, T, valid, valid)

    def _choose_mirror(self, frame: int) -> None:
        """Keep the mirror image whose neighbours' votes outnumber the other's, once the
        window has filled since the first snapshot (measured on the shipped rings over 14
        flights: decisions on a shorter history were wrong in 5 of 91 observers, none
        after a full window)."""
        c = self.config
        first = min((v.frames[0] for v in self.votes.values() if v.frames), default=frame)
        self._since = min(self._since, first)
        if frame - self._since < c.window_frames - 1:
            return
        total = {}
        for m, v in self.votes.items():
            votes = [v.vote(int(j), frame) for j in self.initializing]
            total[m] = sum(x.count for x in votes if x is not None)
        for m in (1, -1):
            if total[m] >= c.min_votes and total[m] >= c.mirror_ratio * total[-m] + c.min_votes:
                self.mirror = m
                del self.votes[-m]

    def _add_mutual(self, frame: int, bearings: dict[int, np.ndarray]) -> None:
        """Small swarms (:data:`MUTUAL_MAX_DRONES`): a candidate from every pair of the
        observer's detection a and the neighbour's b whose elevations agree (level
        drones: a_z = -b_z), with the pair's last range d: t = d a, yaw = az(-a) - az(b)
        (R b points along -a). A ring's parallel chords make such pairs agree wrongly
        for seconds, so larger swarms leave them to the layout."""
        c, i = self.config, self.config.self_id
        assert self.pairs is not None
        dist, fresh = (
            self.ranges.matrix(frame, c.range_max_age_frames),
            self.ranges.matrix(frame, 1),
        )
        a = bearings.get(i, np.zeros((0, 3)))
        for j in self.initializing:
            if np.isfinite(fresh[i, j]):
                self.pairs.check_range(int(j), frame, float(fresh[i, j]), RANGE_SIGMA_M)
            b = bearings.get(int(j), np.zeros((0, 3)))
            if not np.isfinite(dist[i, j]) or not len(a) or not len(b):
                continue
            ia, ib = np.nonzero(np.abs(a[:, None, 2] + b[None, :, 2]) < LEVEL_GATE)
            yaw = np.arctan2(-a[ia, 1], -a[ia, 0]) - np.arctan2(b[ib, 1], b[ib, 0])
            for y, t in zip(yaw, dist[i, j] * a[ia], strict=True):
                T, valid = np.tile(np.eye(4), (c.n_drones, 1, 1)), np.zeros(c.n_drones, bool)
                T[j], valid[j] = level_pose(np.array(y), t), True
                self.pairs.add(frame, T, valid, valid)

    def _localize(self, frame: int, votes: PoseVotes, travel_m: float = 0.0) -> list[Localized]:
        """The neighbours whose votes in ``votes`` agree enough, over ``travel_m`` of their
        own horizontal motion at least (mutual candidates: two drones that both see the
        third make a heading turned by 180 degrees that holds until they move: a take-off
        only climbs)."""
        c = self.config
        out = []
        for j in self.initializing:
            vote = votes.vote(int(j), frame)
            if vote is None or vote.count < c.min_votes or vote.count < c.vote_share * vote.frames:
                continue
            if vote.travel_m < travel_m:
                continue
            self.localized[j] = True
            out.append(Localized(int(j), vote.T, vote.cov))
        return out


def _agrees(T: np.ndarray, check: np.ndarray, estimates: np.ndarray) -> bool:
    """Whether the snapshot's poses T (N, 4, 4) of the drones ``check`` (N,) bool lie
    within ANCHOR_M (horizontally, median) of the ``estimates`` (N, 4, 4); True when
    there is nothing to check."""
    if not check.any():
        return True
    d = np.linalg.norm(T[check, :2, 3] - estimates[check, :2, 3], axis=1)
    return bool(np.median(d) < ANCHOR_M)
