"""``swarm bridge ros2``: every agent's estimates as ROS 2 messages on Zenoh.

For each agent's telemetry of a frame, one ``geometry_msgs/msg/PoseWithCovarianceStamped``
per neighbour, CDR-serialized with ``rosbags`` (the 4-byte encapsulation header first, as
DDS carries it), on the Zenoh key ``<namespace>/drone_<i>/neighbour_<j>/pose``.

That is the key layout of zenoh-bridge-ros2dds: it maps the ROS 2 topic ``/a/b`` to the
Zenoh key ``a/b`` (its own ``namespace`` setting, when not ``/``, goes in front), and it
forwards the CDR bytes as they are. So a ROS 2 system with that bridge on the same Zenoh
network (bridge namespace ``/``) sees ``/swarm/drone_<i>/neighbour_<j>/pose``:

- ``header.stamp``: the simulated time of the frame (frame / rate_hz);
- ``header.frame_id``: ``drone_<i>``, the observer's body frame (FLU: x forward, z up);
- ``pose.pose.position``: t_i_j [m; drone i's body frame]; orientation: identity (the
  method estimates positions);
- ``pose.covariance`` (6 x 6, row-major, x y z rx ry rz): var on the position diagonal
  [m^2] (the agents' isotropic variance), :data:`UNKNOWN_ROTATION_VAR` on the rotation
  diagonal (not estimated).

The bridge is a Zenoh client like ``swarm monitor``: it only reads telemetry, and it
publishes on keys outside the swarm's ``sim/``, ``swarm/<run>/drone/`` and ``tele/`` layout.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np
from rosbags.typesys import Stores, get_typestore

from swarm_runtime.errors import MessageError
from swarm_runtime.net.transport import Bus, SessionConfig, open_session
from swarm_runtime.wire import TelemetryMsg, decode, keys
from swarm_runtime.wire.keys import Topic
from swarm_runtime.wire.messages import estimated

log = logging.getLogger(__name__)

POSE_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
DEFAULT_NAMESPACE = "swarm"
UNKNOWN_ROTATION_VAR = 1e6  # [rad^2] on the rotation diagonal: orientation not estimated
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)  # geometry_msgs is the same in every distro


def ros2_key(namespace: str, observer: int, target: int) -> str:
    """The Zenoh key of observer's estimate of target: ``<ns>/drone_<i>/neighbour_<j>/pose``."""
    return f"{namespace.strip('/')}/drone_{observer}/neighbour_{target}/pose"


def covariance(var_m2: float) -> np.ndarray:
    """(36,) row-major 6 x 6 covariance [x y z m^2; rx ry rz rad^2] of an isotropic
    position variance ``var_m2`` and an unknown rotation."""
    diag = [var_m2] * 3 + [UNKNOWN_ROTATION_VAR] * 3
    return np.diag(np.array(diag, dtype=np.float64)).reshape(36)


def pose_cdr(stamp_s: float, frame_id: str, t_m: np.ndarray, var_m2: float) -> bytes:
    """One PoseWithCovarianceStamped, CDR-serialized (little endian, with its header).

    t_m: (3,) position [m; frame_id]. var_m2: isotropic position variance [m^2].
    """
    T = TYPESTORE.types
    sec = int(np.floor(stamp_s))
    nanosec = min(int(round((stamp_s - sec) * 1e9)), 999_999_999)
    msg = T[POSE_TYPE](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
        ),
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](
                    x=float(t_m[0]), y=float(t_m[1]), z=float(t_m[2])
                ),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
            covariance=covariance(float(var_m2)),
        ),
    )
    return bytes(TYPESTORE.serialize_cdr(msg, POSE_TYPE))


def telemetry_poses(tel: TelemetryMsg, rate_hz: float, namespace: str) -> list[tuple[str, bytes]]:
    """(key, CDR payload) for each neighbour j != i of one agent's telemetry (those it
    estimates, with a neighbourhood)."""
    stamp = tel.frame / rate_hz
    frame_id = f"drone_{tel.drone}"
    return [
        (ros2_key(namespace, tel.drone, j), pose_cdr(stamp, frame_id, tel.t_est[j], tel.var[j]))
        for j in map(int, np.flatnonzero(estimated(tel)))
    ]


@dataclass
class BridgeStats:
    messages: int = 0  # telemetry messages bridged
    published: int = 0  # ROS 2 payloads put
    rejected: int = 0  # samples that did not decode


def run_ros2_bridge(
    session: SessionConfig,
    run_id: str,
    rate_hz: float,
    stop: threading.Event,
    namespace: str = DEFAULT_NAMESPACE,
    duration_s: float | None = None,
) -> BridgeStats:
    """Republish run ``run_id``'s estimates until ``stop`` or ``duration_s`` [s]."""
    stats = BridgeStats()
    end = time.monotonic() + duration_s if duration_s else float("inf")
    with open_session(session) as zs:
        bus = Bus(zs)
        try:
            bus.subscribe(keys.telemetry_all(run_id), Topic.TELEMETRY)
            while not stop.is_set() and time.monotonic() < end:
                item = bus.get(0.1)
                if item is None:
                    continue
                try:
                    msg = decode(item.payload)
                except MessageError:
                    stats.rejected += 1
                    continue
                if not isinstance(msg, TelemetryMsg) or keys.drone_of(item.key) != msg.drone:
                    stats.rejected += 1  # identity comes from the key, as for the recorder
                    continue
                for key, payload in telemetry_poses(msg, rate_hz, namespace):
                    bus.put(key, payload, "ros2", metered=False)
                    stats.published += 1
                stats.messages += 1
        finally:
            bus.close()
    log.info("ROS 2 bridge: %s", stats)
    return stats
