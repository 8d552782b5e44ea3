"""Which neighbours this agent still listens to: strikes and quarantine.

A neighbour gets a strike for a message out of its physical bounds, for odometry that
moves it far from this agent's own UWB range to it, or for shares far from this agent's
own estimates (more than ``GROSS_SIGMAS``, :mod:`estimator.consistency`). ``STRIKES``
strikes within ``WINDOW_FRAMES`` quarantine it for ``QUARANTINE_FRAMES``: its messages
are ignored (counted), its odometry history forgotten, so the agent treats it as a
silent neighbour (held still, its uncertainty growing) and localizes it from its own
ranges and detections alone. Then it is heard again, and quarantined again if it still
lies.

Tuned so that no honest neighbour of the shipped scenes is ever struck out: their
largest range innovations and share disagreements stay well below 10 sigmas.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from estimator.consistency import range_innovations, share_disagreements
from estimator.frame import FrontEnd, Share

GROSS_SIGMAS = 10.0  # a disagreement beyond this many standard deviations is a strike
STRIKES = 3  # this many strikes ...
WINDOW_FRAMES = 10  # ... within this many frames quarantine a neighbour
QUARANTINE_FRAMES = 50  # for this many frames (5 s at 10 Hz)


@dataclass
class Trust:
    """Strikes and quarantines of one agent's neighbours, by drone id and frame."""

    strikes: dict[int, deque[int]] = field(default_factory=dict)
    until: dict[int, int] = field(default_factory=dict)  # drone -> first frame heard again

    def strike(self, drone: int, frame: int) -> bool:
        """Count a strike against ``drone`` at ``frame``; True when it quarantines it."""
        if self.quarantined(drone, frame):
            return False
        recent = self.strikes.setdefault(drone, deque(maxlen=STRIKES))
        recent.append(frame)
        if len(recent) == STRIKES and recent[-1] - recent[0] < WINDOW_FRAMES:
            self.until[drone] = frame + QUARANTINE_FRAMES
            recent.clear()
            return True
        return False

    def quarantined(self, drone: int, frame: int) -> bool:
        """Whether ``drone``'s messages are ignored at ``frame``."""
        return frame < self.until.get(drone, -1)

    def count(self, frame: int) -> int:
        """How many neighbours are quarantined at ``frame``."""
        return sum(1 for d in self.until if self.quarantined(d, frame))


def gross_odometry(fe: FrontEnd, fresh: np.ndarray, sigma_m: float) -> list[int]:
    """The neighbours (drone ids) whose fresh odometry (``fresh``: (N,) bool by drone id)
    moved them more than GROSS_SIGMAS from this drone's own UWB range to them (``fe``:
    the frame's front end; sigma_m: the range's standard deviation [m])."""
    nu = range_innovations(fe.T_prior[:, :3, 3], fe.var_t, fe.ranges_m, sigma_m)
    gross = np.flatnonzero(nu > GROSS_SIGMAS)  # nan (no range) compares False
    return [int(fe.ids[p]) for p in gross if fresh[fe.ids[p]]]


def credible_shares(
    fe: FrontEnd, shares: list[Share], observer: int
) -> tuple[list[Share], list[int]]:
    """The shares (brought to ``fe``'s frame) whose observed targets agree with this
    drone's own front end ``fe`` (median within GROSS_SIGMAS), and the senders (drone
    ids) of the others. ``observer``: this drone's id (a target -1 in the factors); a
    share from a drone outside ``fe``'s neighbourhood is left out (neither kept nor a
    liar), and so are its targets outside it."""
    ids = np.asarray(fe.ids, dtype=np.int64)
    named = [observer, *ids.tolist(), *(int(p.src) for p in shares)]
    size = 1 + max(named + [int(p.ids.max()) for p in shares if p.ids.size])
    lookup = np.full(size, -2, dtype=np.int64)  # drone id -> index in fe, -1 us, -2 none
    lookup[ids] = np.arange(ids.size)
    lookup[observer] = -1
    tested = [p for p in shares if p.src >= 0 and lookup[int(p.src)] >= 0]
    src, dst, z, var_z, group = [], [], [], [], []  # one row per observed target known
    for g, p in enumerate(tested):
        at = lookup[np.asarray(p.ids, dtype=np.int64)]
        q = np.flatnonzero(np.asarray(p.observed, dtype=bool) & (at != -2))
        src.append(np.full(q.size, lookup[int(p.src)]))
        dst.append(at[q])
        z.append(p.t[q])
        var_z.append(p.var[q])
        group.append(np.full(q.size, g))
    rows = [np.concatenate(c) if c else np.zeros(0, dtype=np.int64) for c in (src, dst, group)]
    gross = share_disagreements(
        fe.T_prior,
        fe.var_t,
        np.trace(fe.cov[:, :3, :3], axis1=1, axis2=2) / 3.0,
        rows[0],
        rows[1],
        np.concatenate(z).reshape(-1, 3) if z else np.zeros((0, 3)),
        np.concatenate(var_z) if var_z else np.zeros(0),
        rows[2],
        len(tested),
    )
    keep = [p for p, g in zip(tested, gross, strict=True) if not g > GROSS_SIGMAS]
    liars = [p.src for p, g in zip(tested, gross, strict=True) if g > GROSS_SIGMAS]
    return keep, liars
