"""Per-neighbour bookkeeping: odometry increments by frame, freshness, the latest share.

Messages come whenever the network delivers them, in any order (:mod:`agents.core`): a
neighbour's increment of frame k may come after this agent propagated frame k with the
motion it held for the neighbour. The table keeps, for the last ``AMEND_FRAMES`` frames,
what it used and what arrived, so a late increment becomes an *amendment* of the
neighbour's propagated pose (:meth:`NeighbourTable.on_pvo`, out-of-sequence fusion): the
held increment is swapped for the real one inside the chain of increments since.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from estimator.geometry import SMALL_ANGLE, pose_from_rotvec
from swarm_runtime.wire import PosesMsg, PvoMsg


def pvo_to_pose(pvo: np.ndarray) -> np.ndarray:
    """(..., 6) [rotvec rad, t m] increments -> (..., 4, 4) poses of the body at t in its
    frame at t-1."""
    p = np.asarray(pvo, dtype=float)
    return pose_from_rotvec(p[..., :3], p[..., 3:])


def _pose_of(pvo: np.ndarray) -> np.ndarray:
    """(6,) one increment -> (4, 4) its pose: :func:`pvo_to_pose` for a single one, in
    scalar arithmetic (the same Rodrigues formula, 4 x faster than the batched numpy path
    for one; a realtime agent amends most of its neighbours' increments, one by one)."""
    x, y, z, tx, ty, tz = (float(v) for v in pvo)
    t2 = x * x + y * y + z * z
    theta = math.sqrt(t2)
    if theta < SMALL_ANGLE:
        a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
    else:
        a, b = math.sin(theta) / theta, (1.0 - math.cos(theta)) / t2
    # I + a K + b K^2 with K = skew(x, y, z), K^2 = v v^T - |v|^2 I
    return np.array(
        [
            [1.0 + b * (x * x - t2), -a * z + b * x * y, a * y + b * x * z, tx],
            [a * z + b * x * y, 1.0 + b * (y * y - t2), -a * x + b * y * z, ty],
            [-a * y + b * x * z, a * x + b * y * z, 1.0 + b * (z * z - t2), tz],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def _rigid_inv(T: np.ndarray) -> np.ndarray:
    """(4, 4) the inverse of one rigid transform (:func:`pose_inv` for a single one)."""
    out = np.eye(4)
    Rt = T[:3, :3].T
    out[:3, :3] = Rt
    out[:3, 3] = -(Rt @ T[:3, 3])
    return out


HOLD_WINDOW = 10  # increments averaged into the motion held while a neighbour is silent
AMEND_FRAMES = 10  # a late increment at most this many frames old amends the estimate
CHAIN_DEPTH = 5  # spans made at once by :meth:`NeighbourTable.chain` (the shares' ages)
_EYE = np.eye(4)
_EYE.flags.writeable = False


@dataclass(frozen=True)
class _Chains:
    """Every drone's motion to frame ``upto``: ``motion[j, s - 1]`` (4, 4) from frame
    ``upto - s`` to ``upto`` for spans s = 1 .. ``depth``, ``known[j, s - 1]`` whether
    all of its increments are known."""

    upto: int
    depth: int
    motion: np.ndarray
    known: np.ndarray


@dataclass
class Neighbour:
    """What drone i knows about neighbour j from the network.

    The motion that propagation uses (:meth:`NeighbourTable.increments`) is the frame's
    increment when it arrived, otherwise the mean of the last HOLD_WINDOW increments (one
    noisy increment held for seconds would integrate its noise over and over). Increments
    are kept as they arrived, (6,) [rotvec rad, t m]; their poses are made once per frame,
    for every neighbour at once, not per message.

    real: frame -> the increment that arrived (the last AMEND_FRAMES + HOLD_WINDOW frames).
    used: frame -> the increment propagation used (the last AMEND_FRAMES frames).
    used_pose: frame -> its pose (4, 4), made with the frame's (amendments multiply them).
    """

    drone: int
    recent: list[np.ndarray] = field(default_factory=list)  # the last HOLD_WINDOW, by frame
    last_pvo_frame: int = -1
    share: PosesMsg | None = None
    real: dict[int, np.ndarray] = field(default_factory=dict)
    used: dict[int, np.ndarray] = field(default_factory=dict)
    used_pose: dict[int, np.ndarray] = field(default_factory=dict)

    def stale_frames(self, frame: int) -> int:
        """Frames since the last increment arrived (0 = fresh this frame)."""
        return frame - self.last_pvo_frame if self.last_pvo_frame >= 0 else frame + 1


@dataclass(frozen=True)
class Amendment:
    """Neighbour ``drone``'s increment of ``frame`` came after propagation used a held one:
    right-multiply its propagated pose by ``correction`` (4, 4), inv(U) inv(u) r U, with u
    the held increment, r the real one and U the chain of the increments used since."""

    drone: int
    frame: int
    correction: np.ndarray


class NeighbourTable:
    """Neighbours of drone ``self_id`` among ``n`` drones."""

    def __init__(self, n: int, self_id: int) -> None:
        self.n = n
        self.self_id = self_id
        self.table = {j: Neighbour(j) for j in range(n) if j != self_id}
        self.propagated = -1  # the last frame :meth:`increments` was asked for
        self.own: dict[int, np.ndarray] = {}  # frame -> this drone's own increment (6,)
        # every drone's chains up to one frame (:meth:`chain`); dropped whenever an
        # increment changes
        self._chains: _Chains | None = None

    def on_pvo(self, msg: PvoMsg) -> Amendment | None:
        """Take a neighbour's increment; an :class:`Amendment` if propagation already
        used a held one for its frame (at most ``AMEND_FRAMES`` old), else None."""
        nb = self.table.get(msg.drone)
        if nb is None or msg.frame in nb.real:
            return None
        self._chains = None
        pvo = np.asarray(msg.pvo, dtype=float)
        nb.real[msg.frame] = pvo
        nb.last_pvo_frame = max(nb.last_pvo_frame, msg.frame)
        frames = sorted(nb.real)
        for k in frames[: -(AMEND_FRAMES + HOLD_WINDOW)]:
            del nb.real[k]
        nb.recent = [nb.real[k] for k in frames[-HOLD_WINDOW:] if k in nb.real]
        held = nb.used_pose.get(msg.frame)
        if held is None or msg.frame > self.propagated:
            return None
        real = _pose_of(pvo)
        nb.used[msg.frame], nb.used_pose[msg.frame] = pvo, real
        chain = np.eye(4)  # the increments propagation used since (amended ones real)
        for k in range(msg.frame + 1, self.propagated + 1):
            P = nb.used_pose.get(k)
            if P is not None:
                chain = chain @ P
        fix = _rigid_inv(held) @ real
        return Amendment(msg.drone, msg.frame, _rigid_inv(chain) @ fix @ chain)

    def on_poses(self, msg: PosesMsg) -> None:
        nb = self.table.get(msg.drone)
        if nb is not None and (nb.share is None or msg.frame >= nb.share.frame):
            nb.share = msg

    def forget(self, drone: int) -> None:
        """Drop what ``drone`` said (its odometry history and its share): from now on it is
        held still until it is heard again."""
        nb = self.table.get(drone)
        if nb is not None:
            nb.recent, nb.share, nb.real, nb.used, nb.used_pose = [], None, {}, {}, {}
            self._chains = None

    def increments(
        self, frame: int, among: set[int] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4, 4) increments for ``frame`` (held where lost) and (N,) bool fresh; what
        was used is kept for the amendments of :meth:`on_pvo`. ``among``: the drones
        estimated (default all); the others get the identity, not fresh, and nothing is
        kept for them (an agent's cost then follows its neighbourhood, not the swarm)."""
        self._chains = None
        fresh = np.ones(self.n, dtype=bool)
        pvo = np.zeros((self.n, 6))  # the identity for us and for neighbours never heard
        table = self.table if among is None else {j: self.table[j] for j in among}
        if among is not None:
            fresh[:] = False
        for j, nb in table.items():
            got = nb.real.get(frame)
            fresh[j] = got is not None
            if got is not None:
                pvo[j] = got
            elif nb.recent:
                pvo[j] = np.mean(nb.recent, axis=0)
        poses = pvo_to_pose(pvo)
        gone = frame - AMEND_FRAMES
        for j, nb in table.items():
            nb.used[frame], nb.used_pose[frame] = pvo[j], poses[j]
            if gone in nb.used or len(nb.used) > AMEND_FRAMES:
                for k in [k for k in nb.used if k <= gone]:
                    del nb.used[k]
                    nb.used_pose.pop(k, None)
        self.propagated = frame
        return poses, fresh

    def on_own(self, frame: int, pvo: np.ndarray) -> None:
        """This drone's own increment of ``frame`` (6,), for bringing shares forward."""
        self.own[frame] = np.asarray(pvo, dtype=float)
        self._chains = None
        for k in [k for k in self.own if k <= frame - AMEND_FRAMES]:
            del self.own[k]

    def chain(self, drone: int, since: int, upto: int) -> np.ndarray | None:
        """(4, 4) ``drone``'s motion from frame ``since`` to ``upto`` (the product of its
        increments since+1 .. upto, in its body frame at ``since``); None where one of them
        is not known (older than the table keeps). Read-only: every drone's chains to
        ``upto`` are made at once, for all the spans a frame's shares ask for, and kept
        until an increment changes (bringing shares forward had asked for each (drone,
        age) on its own: 2.8 ms a frame for a realtime agent behind at 16 drones)."""
        span = upto - since
        if span <= 0:
            return _EYE
        tab = self._chains
        if tab is None or tab.upto != upto or tab.depth < span:
            tab = self._chains = self._make_chains(upto, max(span, CHAIN_DEPTH))
        if not 0 <= drone < self.n or not tab.known[drone, span - 1]:
            return None
        return tab.motion[drone, span - 1]

    def _increment(self, drone: int, frame: int) -> np.ndarray | None:
        """(6,) the increment of ``drone`` at ``frame`` that the chains use: this drone's
        own, else the one that arrived, else the one propagation held; None if unknown."""
        if drone == self.self_id:
            return self.own.get(frame)
        nb = self.table.get(drone)
        if nb is None:
            return None
        got = nb.real.get(frame)
        return got if got is not None else nb.used.get(frame)

    def _make_chains(self, upto: int, depth: int) -> _Chains:
        """Every drone's chains to ``upto`` over spans 1 .. ``depth``: the increments'
        poses in one call, then the running products from ``upto`` backwards."""
        inc = np.zeros((self.n, depth, 6))  # [:, s - 1]: the increment of frame upto - s + 1
        have = np.zeros((self.n, depth), dtype=bool)
        for j in range(self.n):
            for s in range(depth):
                got = self._increment(j, upto - s)
                if got is not None:
                    inc[j, s], have[j, s] = got, True
        poses = pvo_to_pose(inc)
        motion = np.empty_like(poses)  # [:, s - 1]: P(upto - s + 1) @ ... @ P(upto)
        motion[:, 0] = poses[:, 0]
        for s in range(1, depth):
            motion[:, s] = poses[:, s] @ motion[:, s - 1]
        motion.flags.writeable = False
        return _Chains(upto, depth, motion, np.logical_and.accumulate(have, axis=1))

    def shares(self, frame: int, max_age: int = 0) -> list[PosesMsg]:
        """Neighbours' latest front-end outputs of ``frame`` or up to ``max_age`` frames
        before it (older ones are not used)."""
        out = [nb.share for nb in self.table.values() if nb.share is not None]
        return [s for s in out if frame - max_age <= s.frame <= frame]

    def stale_count(self, frame: int, after: int, among: set[int] | None = None) -> int:
        """How many neighbours (of ``among``, default all) were not heard for more than
        ``after`` frames at ``frame``."""
        nbs = self.table.values() if among is None else (self.table[j] for j in among)
        return sum(nb.stale_frames(frame) > after for nb in nbs)
