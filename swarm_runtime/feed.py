"""Simulator frames as wire messages: what the world process publishes."""

from __future__ import annotations

import numpy as np

from estimator.geometry import rotvec_of
from swarm_runtime.messages import SensorsMsg, TruthMsg
from swarm_runtime.world import WorldFrame


def sensor_messages(wf: WorldFrame) -> list[SensorsMsg]:
    """One :class:`SensorsMsg` per drone (labels stay out: they are ground truth)."""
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
