"""Foxglove channels of a recording: the scene in Foxglove's well-known schemas.

Beside the exact wire payloads (which replay needs), ``--record`` writes these channels,
protobuf-encoded with the classes of ``foxglove-schemas-protobuf`` (schema encoding
``protobuf``: the schema data is the FileDescriptorSet of the message), so that opening
``recording.mcap`` in Foxglove shows the scene with no plugin:

- ``/foxglove/world`` (foxglove.SceneUpdate, once at frame 0): the trees, as cylinders;
- ``/foxglove/tf`` (foxglove.FrameTransforms, per frame): ``world`` -> ``drone_<i>``, true;
- ``/foxglove/drones`` (foxglove.SceneUpdate, per frame): the true drones, orange, with ids;
- ``/foxglove/drone_<i>/estimates`` (foxglove.PosesInFrame, per agent-frame): its t_i_j in
  frame ``drone_<i>``;
- ``/foxglove/drone_<i>/scene`` (foxglove.SceneUpdate, per agent-frame): its 1-sigma
  spheres, detection rays and UWB ranges, in ``world``;
- ``/foxglove/log`` (foxglove.Log): the run's facts at the start, then fault counters that
  rose (malformed, dropped, late, deadline misses).

The rays are coloured by :mod:`swarm_runtime.view.scene` exactly as in the Rerun view.
Timestamps are the simulated time of the frame, as the recording's ``log_time``.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import numpy as np
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CylinderPrimitive_pb2 import CylinderPrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.TextPrimitive_pb2 import TextPrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.descriptor import FileDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.message import Message as ProtoMessage
from google.protobuf.timestamp_pb2 import Timestamp
from mcap.writer import Writer

from swarm_runtime.scenario import Scenario
from swarm_runtime.view import style
from swarm_runtime.view.scene import Match, ObserverView, observer_view, quat_xyzw
from swarm_runtime.wire import Message, SensorsMsg, TelemetryMsg, TruthMsg
from swarm_runtime.wire.messages import estimated
from swarm_runtime.world import World

log = logging.getLogger(__name__)

ENCODING = "protobuf"
WORLD_FRAME = "world"
TOPIC_WORLD = "/foxglove/world"
TOPIC_TF = "/foxglove/tf"
TOPIC_DRONES = "/foxglove/drones"
TOPIC_LOG = "/foxglove/log"
FAULT_COUNTERS = ("rejected", "dropped", "late", "deadline_misses")  # logged when they rise


def drone_frame(i: int) -> str:
    """The Foxglove frame id of drone i's body frame."""
    return f"drone_{i}"


def file_descriptor_set(cls: type[ProtoMessage]) -> bytes:
    """The serialized FileDescriptorSet of a message class and every file it imports."""
    fds = FileDescriptorSet()
    seen: set[str] = set()

    def add(fd: FileDescriptor) -> None:
        if fd.name in seen:
            return
        seen.add(fd.name)
        for dep in fd.dependencies:
            add(dep)
        fd.CopyToProto(fds.file.add())

    add(cls.DESCRIPTOR.file)
    return fds.SerializeToString()


def _colour(rgb: Iterable[int], alpha: float = 1.0) -> Color:
    c = [v / 255.0 for v in rgb]
    return Color(r=c[0], g=c[1], b=c[2], a=c[3] if len(c) > 3 else alpha)


def _point(p: np.ndarray) -> Point3:
    return Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _pose(p: Iterable[float]) -> Pose:
    """A pose at position p (3,) [m] with the identity orientation."""
    x, y, z = (float(v) for v in p)
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(w=1.0))


def _stamp(ns: int) -> Timestamp:
    ts = Timestamp()
    ts.FromNanoseconds(ns)
    return ts


def trees_update(obstacles: np.ndarray, stamp: Timestamp) -> SceneUpdate:
    """obstacles: (K, 4) [x_m, y_m, radius_m, height_m] [m; W] as one entity of cylinders."""
    entity = SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="trees")
    for x, y, r, h in obstacles:
        pose = _pose((x, y, h / 2.0))
        size = Vector3(x=2 * r, y=2 * r, z=h)
        entity.cylinders.append(
            CylinderPrimitive(
                pose=pose, size=size, bottom_scale=1, top_scale=1, color=_colour(style.TREE_RGB)
            )
        )
    return SceneUpdate(entities=[entity])


def transforms(truth: TruthMsg, stamp: Timestamp) -> FrameTransforms:
    """``world`` -> ``drone_<i>`` for every drone, from the truth."""
    q = quat_xyzw(truth.poses_w[:, :3])
    out = FrameTransforms()
    for i, (p, qi) in enumerate(zip(truth.poses_w[:, 3:], q, strict=True)):
        out.transforms.append(
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=WORLD_FRAME,
                child_frame_id=drone_frame(i),
                translation=Vector3(x=p[0], y=p[1], z=p[2]),
                rotation=Quaternion(x=qi[0], y=qi[1], z=qi[2], w=qi[3]),
            )
        )
    return out


def drones_update(truth: TruthMsg, stamp: Timestamp) -> SceneUpdate:
    """The true drones as orange spheres labelled with their ids [m; W]."""
    entity = SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="drones")
    d = 2 * style.DRONE_RADIUS_M
    size, colour = Vector3(x=d, y=d, z=d), _colour(style.TRUTH_RGB)
    for i, p in enumerate(truth.poses_w[:, 3:]):
        entity.spheres.append(SpherePrimitive(pose=_pose(p), size=size, color=colour))
        label = _pose(p + (0.0, 0.0, 0.6))
        entity.texts.append(
            TextPrimitive(pose=label, billboard=True, font_size=14, scale_invariant=True,
                          color=_colour((255, 255, 255)), text=str(i))
        )  # fmt: skip
    return SceneUpdate(entities=[entity])


def estimates(tel: TelemetryMsg, stamp: Timestamp) -> PosesInFrame:
    """Agent i's estimate t_i_j of every other drone it estimates (in id order: every
    other drone, or its neighbourhood), in frame ``drone_<i>``."""
    poses = [_pose(tel.t_est[j]) for j in np.flatnonzero(estimated(tel))]
    return PosesInFrame(timestamp=stamp, frame_id=drone_frame(tel.drone), poses=poses)


def _lines(segments: np.ndarray, colour: Color, thickness: float) -> LinePrimitive:
    """(S, 2, 3) segments [m; W] as one LINE_LIST of one colour."""
    line = LinePrimitive(
        type=LinePrimitive.LINE_LIST, thickness=thickness, scale_invariant=False, color=colour
    )
    line.pose.orientation.w = 1.0
    line.points.extend(_point(p) for p in segments.reshape(-1, 3))
    return line


def observer_update(view: ObserverView, stamp: Timestamp) -> SceneUpdate:
    """Observer i's 1-sigma spheres, detection rays and UWB ranges [m; W]."""
    entity = SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id=f"observer_{view.drone}")
    colour = _colour(style.observer_rgb(view.drone), 0.35)
    for centre, sigma in zip(view.estimates_w, view.sigma_m, strict=True):
        d = 2 * min(float(sigma), style.MAX_SIGMA_DRAWN_M)
        entity.spheres.append(
            SpherePrimitive(pose=_pose(centre), size=Vector3(x=d, y=d, z=d), color=colour)
        )
    for match in Match:  # one line list per kind of ray: unmatched, correct, wrong
        rays = view.rays_w[view.ray_match == match]
        if rays.shape[0]:
            entity.lines.append(_lines(rays, _colour(style.MATCH_RGB[match]), 0.03))
    if view.ranges_w.shape[0]:
        entity.lines.append(_lines(view.ranges_w, _colour(style.RANGE_RGBA), 0.015))
    return SceneUpdate(entities=[entity])


class FoxgloveChannels:
    """Writes the Foxglove channels of one recording beside its wire channels.

    Feed it every recorded message (:meth:`write`) with the ``log_time`` it was recorded
    at [ns]. The truth and sensors of the last frames are kept, so that each agent's
    telemetry can be drawn against them (the agent's telemetry always comes after the
    sensors of its frame, which came with the truth).
    """

    KEEP_FRAMES = 4  # truth and sensors kept for telemetry that comes late

    def __init__(self, writer: Writer, scenario: Scenario, run_id: str) -> None:
        self._writer = writer
        self._scenario = scenario
        self._run_id = run_id
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._started = False
        self._truth: dict[int, TruthMsg] = {}
        self._sensors: dict[tuple[int, int], SensorsMsg] = {}
        self._counters: dict[int, tuple[int, ...]] = {}
        self._failed = False

    def write(self, msg: Message, log_time: int, publish_time: int) -> None:
        """Add the Foxglove messages that ``msg`` (a recorded wire message) gives. A
        failure here is logged once and ends the Foxglove channels, never the recording."""
        if self._failed:
            return
        try:
            self._write(msg, log_time, publish_time)
        except Exception:
            log.exception("Foxglove channels stopped at frame %d; the recording goes on", msg.frame)
            self._failed = True

    def _write(self, msg: Message, log_time: int, publish_time: int) -> None:
        stamp = _stamp(log_time)
        if not self._started:
            self._start(stamp, log_time, publish_time)
        if isinstance(msg, TruthMsg):
            self._keep_truth(msg)
            self._put(TOPIC_TF, transforms(msg, stamp), log_time, publish_time)
            self._put(TOPIC_DRONES, drones_update(msg, stamp), log_time, publish_time)
        elif isinstance(msg, SensorsMsg):
            self._sensors[(msg.frame, msg.drone)] = msg
        elif isinstance(msg, TelemetryMsg):
            self._telemetry(msg, stamp, log_time, publish_time)

    def _start(self, stamp: Timestamp, log_time: int, publish_time: int) -> None:
        self._started = True
        sc = self._scenario
        obstacles = World(sc).obstacles
        self._put(TOPIC_WORLD, trees_update(obstacles, stamp), log_time, publish_time)
        text = (
            f"run {self._run_id}: scenario {sc.name}, {sc.n_drones} drones, "
            f"{sc.n_frames} frames at {sc.rate_hz:g} Hz, matcher {sc.matcher}, "
            f"{obstacles.shape[0]} trees"
        )
        self._log(Log.INFO, text, stamp, log_time, publish_time)

    def _keep_truth(self, truth: TruthMsg) -> None:
        self._truth[truth.frame] = truth
        old = truth.frame - self.KEEP_FRAMES
        for k in [k for k in self._truth if k < old]:
            del self._truth[k]
        for key in [key for key in self._sensors if key[0] < old]:
            del self._sensors[key]

    def _telemetry(self, tel: TelemetryMsg, stamp: Timestamp, log_time: int, pub: int) -> None:
        i = tel.drone
        self._put(f"/foxglove/{drone_frame(i)}/estimates", estimates(tel, stamp), log_time, pub)
        truth = self._truth.get(tel.frame)
        if truth is not None and tel.t_est.shape[0] == truth.poses_w.shape[0]:
            sensors = self._sensors.get((tel.frame, i))
            view = observer_view(truth, i, tel, sensors, self._scenario.rate_hz)
            self._put(
                f"/foxglove/{drone_frame(i)}/scene", observer_update(view, stamp), log_time, pub
            )
        counters = tuple(int(getattr(tel, name)) for name in FAULT_COUNTERS)
        before = self._counters.get(i, (0,) * len(counters))
        rose = [
            f"{n} {b} -> {a}"
            for n, b, a in zip(FAULT_COUNTERS, before, counters, strict=True)
            if a > b
        ]
        self._counters[i] = counters
        if rose:
            text = f"drone {i} frame {tel.frame}: " + ", ".join(rose)
            self._log(Log.WARNING, text, stamp, log_time, pub)

    def _log(self, level: int, text: str, stamp: Timestamp, log_time: int, pub: int) -> None:
        msg = Log(timestamp=stamp, level=level, message=text, name="swarm")  # type: ignore[arg-type]
        self._put(TOPIC_LOG, msg, log_time, pub)

    def _put(self, topic: str, msg: ProtoMessage, log_time: int, publish_time: int) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            name = msg.DESCRIPTOR.full_name
            schema = self._schemas.get(name)
            if schema is None:
                schema = self._writer.register_schema(
                    name, ENCODING, file_descriptor_set(type(msg))
                )
                self._schemas[name] = schema
            channel = self._writer.register_channel(topic, ENCODING, schema)
            self._channels[topic] = channel
        self._writer.add_message(
            channel_id=channel,
            log_time=log_time,
            data=msg.SerializeToString(),
            publish_time=publish_time,
        )
