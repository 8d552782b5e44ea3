"""The neighbours' front ends an agent uses in a frame: the latest of each, at most
``MAX_SHARE_AGE`` frames old, each brought to the frame (:mod:`estimator.aging`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agents.neighbours import NeighbourTable
from estimator.aging import bring_forward
from estimator.frame import FrontEnd, Share
from estimator.propagation import ProcessNoise
from swarm_runtime.wire import PosesMsg

MAX_SHARE_AGE = 5  # a neighbour's front end at most this many frames old is still used


@dataclass(frozen=True)
class Aged:
    """A neighbour's front end brought to the current frame, ``age`` frames old."""

    share: Share
    age: int


def as_share(p: PosesMsg) -> Share:
    """A neighbour's front-end message as the estimator's :class:`Share`."""
    return Share(
        src=p.drone,
        ids=p.ids,
        t=p.t,
        var=p.var,
        observed=p.observed if p.observed.size else np.zeros(p.ids.size, dtype=bool),
        ranges_m=np.where(p.ranges_m >= 0, p.ranges_m, np.nan) if p.ranges_m.size else None,
    )


def usable_shares(
    table: NeighbourTable,
    frame: int,
    front: FrontEnd | None,
    noise: ProcessNoise,
    heard: Callable[[list[PosesMsg]], list[PosesMsg]] = list,
) -> list[Aged]:
    """The neighbours' latest front ends for ``frame``, each brought to it through the
    odometry in ``table``, with the rotations of this frame's ``front`` (the observer's
    propagated estimate); a late one is left out without a front end to bring it by.
    ``heard``: what of the messages the PGO may use (the cold start's filter,
    :mod:`agents.coldstart`)."""
    out = []
    for p in heard(table.shares(frame, MAX_SHARE_AGE)):
        age = frame - p.frame
        sh: Share | None = as_share(p)
        if age > 0 and sh is not None:
            sh = None if front is None else _forward(sh, p.frame, frame, table, front, noise)
        if sh is not None:
            out.append(Aged(sh, age))
    return out


def _forward(
    sh: Share, then: int, now: int, table: NeighbourTable, fe: FrontEnd, noise: ProcessNoise
) -> Share | None:
    slot = {int(j): k for k, j in enumerate(fe.ids)}
    eye = np.eye(3)

    def rotation(j: int) -> np.ndarray:
        k = slot.get(j)
        return eye if k is None else fe.T_prior[k, :3, :3]

    return bring_forward(sh, now - then, lambda j: table.chain(j, then, now), rotation, noise)
