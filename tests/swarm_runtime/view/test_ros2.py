"""The ROS 2 bridge: PoseWithCovarianceStamped payloads decode with rosbags' own CDR
deserializer, on the keys zenoh-bridge-ros2dds maps to /swarm/drone_i/neighbour_j/pose."""

from __future__ import annotations

import threading
import time

import numpy as np
from rosbags.typesys import Stores, get_typestore

from swarm_runtime.net.transport import Bus, SessionConfig, free_tcp_port, open_session
from swarm_runtime.view.ros2 import (
    POSE_TYPE,
    UNKNOWN_ROTATION_VAR,
    ros2_key,
    run_ros2_bridge,
    telemetry_poses,
)
from swarm_runtime.wire import TelemetryMsg, encode, keys
from swarm_runtime.wire.keys import Topic

STORE = get_typestore(Stores.ROS2_JAZZY)  # another distro than the bridge's: same type


def _telemetry(drone: int = 1) -> TelemetryMsg:
    t_est = np.array([[1.5, -2.0, 0.25], [0.0, 0.0, 0.0], [3.0, 4.0, -1.0]])
    var = np.array([0.01, 0.0, 0.25], np.float32)
    return TelemetryMsg(23, drone, t_est, var, np.array([-1, -1, 0], np.int16), 2.0)


def test_each_neighbour_estimate_decodes_as_pose_with_covariance_stamped() -> None:
    out = telemetry_poses(_telemetry(), rate_hz=10.0, namespace="swarm")
    assert [k for k, _ in out] == [
        "swarm/drone_1/neighbour_0/pose",
        "swarm/drone_1/neighbour_2/pose",
    ]
    for (_, payload), j in zip(out, (0, 2), strict=True):
        assert payload[:4] == b"\x00\x01\x00\x00"  # CDR little endian encapsulation header
        msg = STORE.deserialize_cdr(payload, POSE_TYPE)
        assert msg.header.frame_id == "drone_1"
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (2, 300_000_000)
        p = msg.pose.pose.position
        np.testing.assert_allclose([p.x, p.y, p.z], _telemetry().t_est[j])
        q = msg.pose.pose.orientation
        assert (q.x, q.y, q.z, q.w) == (0.0, 0.0, 0.0, 1.0)
        cov = np.asarray(msg.pose.covariance).reshape(6, 6)
        var = float(_telemetry().var[j])
        np.testing.assert_allclose(np.diag(cov), [var] * 3 + [UNKNOWN_ROTATION_VAR] * 3)
        assert np.count_nonzero(cov - np.diag(np.diag(cov))) == 0


def test_key_layout_is_the_ros2_topic_without_its_leading_slash() -> None:
    assert ros2_key("/swarm/", 3, 12) == "swarm/drone_3/neighbour_12/pose"
    assert ros2_key("fleet/a", 0, 1) == "fleet/a/drone_0/neighbour_1/pose"


def test_bridge_republishes_telemetry_from_the_network() -> None:
    """A router, a telemetry publisher and the bridge in this process (loopback)."""
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    client = SessionConfig(mode="client", connect=(ep,))
    stop = threading.Event()
    bridge = threading.Thread(target=run_ros2_bridge, args=(client, "r1", 10.0, stop))
    with open_session(SessionConfig(mode="router", listen=(ep,))), open_session(client) as zs:
        bus = Bus(zs)
        try:
            bus.subscribe("swarm/*/*/pose", "ros2")
            bridge.start()
            time.sleep(1.0)  # the bridge's subscription reaches the router
            bus.put(keys.telemetry("r1", 1), encode(_telemetry(1)), Topic.TELEMETRY)
            bus.put(keys.telemetry("r1", 2), encode(_telemetry(1)), Topic.TELEMETRY)  # not 2's
            got = {}
            deadline = time.monotonic() + 10.0
            while len(got) < 2 and time.monotonic() < deadline:
                item = bus.get(0.2)
                if item is not None:
                    got[item.key] = STORE.deserialize_cdr(item.payload, POSE_TYPE)
            time.sleep(0.5)
            assert bus.get(0.2) is None  # the impostor's telemetry was not bridged
        finally:
            stop.set()
            bridge.join(timeout=10.0)
            bus.close()
    assert not bridge.is_alive()
    assert set(got) == {"swarm/drone_1/neighbour_0/pose", "swarm/drone_1/neighbour_2/pose"}
    assert got["swarm/drone_1/neighbour_2/pose"].pose.pose.position.y == 4.0
