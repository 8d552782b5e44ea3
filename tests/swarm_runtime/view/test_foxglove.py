"""The Foxglove channels of a recording decode with Foxglove's own protobuf classes
(foxglove-schemas-protobuf), and with the schema each channel carries; the recording's
wire channels and reader are unchanged."""

from __future__ import annotations

import importlib
from collections import defaultdict
from pathlib import Path

import numpy as np
from google.protobuf import descriptor_pool, message_factory
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from mcap.reader import make_reader

from swarm_runtime.run.recording import MESSAGE_ENCODING, read_recording
from swarm_runtime.world import World
from tests.swarm_runtime.view.conftest import FRAMES


def _foxglove_class(schema_name: str) -> type:
    """foxglove.SceneUpdate -> foxglove_schemas_protobuf.SceneUpdate_pb2.SceneUpdate."""
    name = schema_name.removeprefix("foxglove.")
    return getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)


def _decoded(path: Path) -> dict[str, list[object]]:
    """topic -> messages of every protobuf channel, decoded with Foxglove's classes; also
    checks that the schema's own FileDescriptorSet decodes each one to the same fields."""
    out: dict[str, list[object]] = defaultdict(list)
    with path.open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != "protobuf":
                assert channel.message_encoding == MESSAGE_ENCODING
                continue
            assert schema is not None and schema.encoding == "protobuf"
            msg = _foxglove_class(schema.name).FromString(message.data)
            pool = descriptor_pool.DescriptorPool()
            for fd in FileDescriptorSet.FromString(schema.data).file:
                pool.Add(fd)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            assert cls.FromString(message.data).SerializeToString() == msg.SerializeToString()
            out[channel.topic].append(msg)
    return out


def test_every_foxglove_channel_decodes_with_its_own_library(demo_recording: Path) -> None:
    rec = read_recording(demo_recording)
    n, sc = rec.scenario.n_drones, rec.scenario
    got = _decoded(demo_recording)
    (world,) = got["/foxglove/world"]
    assert len(world.entities[0].cylinders) == World(sc).obstacles.shape[0] > 0
    assert len(got["/foxglove/tf"]) == FRAMES
    for k, (tf, truth) in enumerate(zip(got["/foxglove/tf"], rec.frames, strict=True)):
        assert [t.child_frame_id for t in tf.transforms] == [f"drone_{i}" for i in range(n)]
        assert {t.parent_frame_id for t in tf.transforms} == {"world"}
        p = [[t.translation.x, t.translation.y, t.translation.z] for t in tf.transforms]
        np.testing.assert_allclose(p, truth.truth.poses_w[:, 3:])
        assert tf.transforms[0].timestamp.ToNanoseconds() == round(k * 1e8)
    assert all(len(d.entities[0].spheres) == n for d in got["/foxglove/drones"])
    for i in range(n):
        poses = got[f"/foxglove/drone_{i}/estimates"]
        assert len(poses) == FRAMES and {p.frame_id for p in poses} == {f"drone_{i}"}
        assert all(len(p.poses) == n - 1 for p in poses)
        scenes = got[f"/foxglove/drone_{i}/scene"]
        assert len(scenes) == FRAMES
        assert all(len(s.entities[0].spheres) == n - 1 for s in scenes)
    logs = got["/foxglove/log"]
    assert "demo" in logs[0].message and f"{n} drones" in logs[0].message


def test_rays_in_foxglove_are_coloured_by_match_correctness(demo_recording: Path) -> None:
    green = red = 0
    for scene in _decoded(demo_recording)["/foxglove/drone_0/scene"]:
        for line in scene.entities[0].lines:
            assert len(line.points) % 2 == 0  # a LINE_LIST: two points per ray or range
            c = line.color
            green += len(line.points) // 2 if c.g > 0.7 and c.r < 0.3 else 0
            red += len(line.points) // 2 if c.r > 0.9 and c.g < 0.3 else 0
    assert green > 0  # matched detections of the right drone
    assert red <= green


def test_the_reader_skips_foxglove_channels(demo_recording: Path) -> None:
    rec = read_recording(demo_recording)
    assert rec.closed and len(rec.frames) == FRAMES
    assert rec.counts["/foxglove/tf"] == FRAMES  # counted, not decoded as wire messages
