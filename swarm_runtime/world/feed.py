"""Simulator frames as wire messages: what the world process publishes."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from estimator.geometry import rotvec_of
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import SensorsMsg, TruthMsg
from swarm_runtime.world import World, WorldFrame


@dataclass(frozen=True)
class FeedFrame:
    """One frame of the simulator feed: what the world publishes, as decoded messages.

    truth: the frame's ground truth (recorder and scoring only, never given to agents).
    sensors: one :class:`~swarm_runtime.wire.messages.SensorsMsg` per drone, in drone order.
    """

    truth: TruthMsg
    sensors: tuple[SensorsMsg, ...]


def world_feed(scenario: Scenario) -> Iterator[FeedFrame]:
    """The simulator's frames of ``scenario`` as the world process publishes them."""
    for wf in World(scenario).frames():
        yield FeedFrame(truth_message(wf), tuple(sensor_messages(wf)))


_NONE = np.zeros(0, dtype=np.int64)  # no heard_ids: no radio range, every drone heard


def sensor_messages(wf: WorldFrame) -> list[SensorsMsg]:
    """One :class:`SensorsMsg` per drone (labels stay out: they are ground truth); with a
    radio range, the drones it hears this frame (itself included) in ``heard_ids``."""
    out = []
    for s in wf.sensors:
        ids = np.flatnonzero(np.isfinite(s.ranges_m))
        pvo = np.concatenate([rotvec_of(s.dT), s.dT[:3, 3]])
        out.append(
            SensorsMsg(
                frame=wf.frame,
                time_s=wf.time_s,
                drone=s.drone,
                pvo=pvo,
                range_ids=ids,
                ranges_m=s.ranges_m[ids],
                bearings=s.bearings,
                heard_ids=_NONE if s.heard is None else np.flatnonzero(s.heard),
            )
        )
    return out


def truth_message(wf: WorldFrame) -> TruthMsg:
    """Ground truth of the frame for the recorder."""
    poses = np.concatenate([rotvec_of(wf.poses_w), wf.poses_w[:, :3, 3]], axis=1)
    return TruthMsg(
        frame=wf.frame,
        time_s=wf.time_s,
        poses_w=poses,
        labels=tuple(np.asarray(s.labels, dtype=np.int64) for s in wf.sensors),
    )
