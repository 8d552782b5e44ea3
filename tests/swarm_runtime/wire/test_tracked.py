"""Telemetry's tracked flags (estimator.max_neighbours): round trip, and absent = all."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_runtime.errors import MessageError
from swarm_runtime.wire import TelemetryMsg, WireEncoding, decode, encode


def _tel(tracked: np.ndarray) -> TelemetryMsg:
    return TelemetryMsg(
        frame=3, drone=1, t_est=np.zeros((4, 3)), var=np.zeros(4), assignment=np.full(4, -1),
        latency_ms=1.0, tracked=tracked,
    )  # fmt: skip


@pytest.mark.parametrize("encoding", list(WireEncoding))
def test_tracked_flags_round_trip_and_their_absence_means_every_drone(
    encoding: WireEncoding,
) -> None:
    flags = np.array([False, False, True, True])
    got = decode(encode(_tel(flags), encoding))
    assert isinstance(got, TelemetryMsg)
    assert got.tracked.tolist() == flags.tolist()
    none = decode(encode(_tel(np.zeros(0, dtype=bool)), encoding))
    assert isinstance(none, TelemetryMsg) and none.tracked.size == 0
    with pytest.raises(MessageError):  # flags for 3 of 4 drones
        decode(encode(_tel(np.array([True, False, True])), encoding))


def test_estimated_is_every_other_drone_or_the_neighbourhood() -> None:
    from swarm_runtime.wire.messages import estimated

    assert estimated(_tel(np.zeros(0, dtype=bool))).tolist() == [True, False, True, True]
    flags = np.array([True, True, False, True])  # the observer's own flag does not count
    assert estimated(_tel(flags)).tolist() == [True, False, False, True]


def test_the_ros2_bridge_publishes_only_the_drones_estimated() -> None:
    from swarm_runtime.view.ros2 import telemetry_poses

    keys = [
        k for k, _ in telemetry_poses(_tel(np.array([False, False, True, True])), 10.0, "swarm")
    ]
    assert len(keys) == 2 and all("neighbour_2" in k or "neighbour_3" in k for k in keys)
    assert len(telemetry_poses(_tel(np.zeros(0, dtype=bool)), 10.0, "swarm")) == 3
