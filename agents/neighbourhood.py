"""Which neighbours an agent estimates: at most ``estimator.max_neighbours`` (K), those it
ranges by UWB, nearest first, with hysteresis so the set does not flap.

Per frame, from the frame's UWB ranges (:meth:`Neighbourhood.update`):

1. a member not ranged for ``LEAVE_AFTER_S`` leaves (it went out of UWB range, or stopped);
2. free places go to the nearest drones ranged in the last ``FRESH_FRAMES`` frames;
3. a drone ranged nearer than the farthest member by more than ``SWAP_MARGIN_M`` takes
   its place (one swap per frame, so a crowd moving in changes the set gradually).

A drone that leaves is dropped from the estimator's state and joint covariance; one that
enters is initialized by the agent (:meth:`agents.core.AgentCore`): from a member's full
state that holds it, else from its range alone with the variance caps. With K at least
N - 1 every other drone is a member for the whole flight: the behaviour of a swarm
without neighbourhoods.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

LEAVE_AFTER_S = 2.0  # [s] a member not ranged this long leaves the neighbourhood
FRESH_FRAMES = 5  # a drone ranged in the last this many frames may enter
SWAP_MARGIN_M = 3.0  # [m] a newcomer must be this much nearer than the farthest member


@dataclass(frozen=True)
class Change:
    """What a frame changed in the neighbourhood: drone ids that entered and that left."""

    entered: tuple[int, ...] = ()
    left: tuple[int, ...] = ()

    def __bool__(self) -> bool:
        return bool(self.entered or self.left)


@dataclass
class Neighbourhood:
    """Drone ``drone``'s neighbourhood among ``n`` drones, at most ``k`` members.

    members: the drones estimated now; since: the frame each entered on (-1: a first
    member), whose messages of that frame and before are not taken (a subscription made on
    entering may or may not catch them). last_range_m / last_frame: (N,) each drone's
    latest UWB range [m] and its frame (-1: never ranged).
    """

    drone: int
    n: int
    k: int
    rate_hz: float
    members: set[int] = field(default_factory=set)
    since: dict[int, int] = field(default_factory=dict)  # member -> frame it entered on
    last_range_m: np.ndarray = field(init=False)
    last_frame: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.last_range_m = np.full(self.n, np.inf)
        self.last_frame = np.full(self.n, -1, dtype=np.int64)

    @classmethod
    def start(
        cls, drone: int, n: int, k: int | None, rate_hz: float, distances_m: np.ndarray
    ) -> Neighbourhood:
        """The first neighbourhood: the ``k`` drones nearest in the take-off plan
        (``distances_m``: (N,) [m], taken as their ranges at frame 0); every other drone
        when ``k`` is None or at least N - 1."""
        size = n - 1 if k is None else min(k, n - 1)
        d = np.asarray(distances_m, dtype=float).copy()
        d[drone] = np.inf
        order = np.argsort(d, kind="stable")[:size]
        hood = cls(drone, n, size, rate_hz, {int(j) for j in order})
        hood.last_range_m[order] = d[order]  # the plan as if ranged at frame 0
        hood.last_frame[order] = 0
        return hood

    @property
    def everyone(self) -> bool:
        """Whether every other drone is a member for good (K >= N - 1)."""
        return self.k >= self.n - 1

    def ids(self) -> np.ndarray:
        """(K,) the members, sorted."""
        return np.array(sorted(self.members), dtype=np.int64)

    def update(self, frame: int, range_ids: np.ndarray, ranges_m: np.ndarray) -> Change:
        """The frame's UWB ranges ((R,) ids and (R,) [m]) in; what changed out."""
        if self.everyone:
            return Change()
        ids = np.asarray(range_ids, dtype=np.int64)
        r = np.asarray(ranges_m, dtype=float)
        ok = (ids >= 0) & (ids < self.n) & (ids != self.drone) & np.isfinite(r)
        self.last_range_m[ids[ok]] = r[ok]
        self.last_frame[ids[ok]] = frame
        leave_frames = max(1, round(LEAVE_AFTER_S * self.rate_hz))
        left = [j for j in sorted(self.members) if frame - self.last_frame[j] >= leave_frames]
        self.members.difference_update(left)
        fresh = (self.last_frame >= 0) & (frame - self.last_frame < FRESH_FRAMES)
        fresh[self.drone] = False
        fresh[list(self.members)] = False
        outside = np.flatnonzero(fresh)
        outside = outside[np.argsort(self.last_range_m[outside], kind="stable")]
        entered: list[int] = []
        for j in outside:
            if len(self.members) < self.k:
                self.members.add(int(j))
                entered.append(int(j))
        rest = [int(j) for j in outside if int(j) not in self.members]
        if rest and self.members:
            far = max(self.members, key=lambda m: (self.last_range_m[m], m))
            near = rest[0]
            if self.last_range_m[near] + SWAP_MARGIN_M < self.last_range_m[far]:
                self.members.discard(far)
                self.members.add(near)
                left.append(far)
                entered.append(near)
        for m in left:
            self.since.pop(m, None)
        for m in entered:
            self.since[m] = frame
        return Change(tuple(entered), tuple(left))

    def takes(self, drone: int, frame: int | None) -> bool:
        """Whether a message of ``drone`` about ``frame`` (None: a full state) is taken:
        from a member, of a frame after the one it entered on."""
        if self.everyone:
            return True
        if drone not in self.members:
            return False
        return frame is None or frame > self.since.get(drone, -1)

    def heard_since_before(self, frame: int) -> set[int]:
        """The members that entered before ``frame`` (those a frame waits for)."""
        if self.everyone:
            return self.members
        return {j for j in self.members if self.since.get(j, -1) < frame}
