"""Per-neighbour bookkeeping: recent odometry increments, freshness, last shared estimate."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from estimator.geometry import pose_from_rotvec
from swarm_runtime.wire import PosesMsg, PvoMsg


def pvo_to_pose(pvo: np.ndarray) -> np.ndarray:
    """(..., 6) [rotvec rad, t m] increments -> (..., 4, 4) poses of the body at t in its
    frame at t-1."""
    p = np.asarray(pvo, dtype=float)
    return pose_from_rotvec(p[..., :3], p[..., 3:])


HOLD_WINDOW = 10  # increments averaged into the motion held while a neighbour is silent


@dataclass
class Neighbour:
    """What drone i knows about neighbour j from the network.

    The motion that propagation uses (:meth:`NeighbourTable.increments`) is the frame's
    increment when it arrived, otherwise the mean of the last HOLD_WINDOW increments (one
    noisy increment held for seconds would integrate its noise over and over). Increments
    are kept as they arrived, (6,) [rotvec rad, t m]; their poses are made once per frame,
    for every neighbour at once, not per message.
    """

    drone: int
    recent: list[np.ndarray] = field(default_factory=list)  # the last HOLD_WINDOW, oldest first
    last_pvo_frame: int = -1
    share: PosesMsg | None = None

    def stale_frames(self, frame: int) -> int:
        """Frames since the last increment arrived (0 = fresh this frame)."""
        return frame - self.last_pvo_frame if self.last_pvo_frame >= 0 else frame + 1


class NeighbourTable:
    """Neighbours of drone ``self_id`` among ``n`` drones."""

    def __init__(self, n: int, self_id: int) -> None:
        self.n = n
        self.self_id = self_id
        self.table = {j: Neighbour(j) for j in range(n) if j != self_id}

    def on_pvo(self, msg: PvoMsg) -> None:
        nb = self.table.get(msg.drone)
        if nb is not None and msg.frame > nb.last_pvo_frame:
            nb.last_pvo_frame = msg.frame
            nb.recent = [*nb.recent[-(HOLD_WINDOW - 1) :], np.asarray(msg.pvo, dtype=float)]

    def on_poses(self, msg: PosesMsg) -> None:
        nb = self.table.get(msg.drone)
        if nb is not None and (nb.share is None or msg.frame >= nb.share.frame):
            nb.share = msg

    def forget(self, drone: int) -> None:
        """Drop what ``drone`` said (its odometry history and its share): from now on it is
        held still until it is heard again."""
        nb = self.table.get(drone)
        if nb is not None:
            nb.recent, nb.share = [], None

    def increments(self, frame: int) -> tuple[np.ndarray, np.ndarray]:
        """(N, 4, 4) increments for ``frame`` (held where lost) and (N,) bool fresh."""
        fresh = np.ones(self.n, dtype=bool)
        pvo = np.zeros((self.n, 6))  # the identity for us and for neighbours never heard
        for j, nb in self.table.items():
            fresh[j] = nb.last_pvo_frame == frame
            if nb.recent:
                pvo[j] = nb.recent[-1] if fresh[j] else np.mean(nb.recent, axis=0)
        return pvo_to_pose(pvo), fresh

    def shares(self, frame: int) -> list[PosesMsg]:
        """Neighbours' front-end outputs of ``frame`` (older ones are not used)."""
        out = [nb.share for nb in self.table.values() if nb.share is not None]
        return [s for s in out if s.frame == frame]

    def stale_count(self, frame: int, after: int) -> int:
        return sum(nb.stale_frames(frame) > after for nb in self.table.values())
