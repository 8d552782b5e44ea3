"""SensorsMsg.heard_ids: the drones within radio range, optional on the wire (an empty
set, no radio range, is left out of the payload, so older recordings decode alike)."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from swarm_runtime.errors import MessageError
from swarm_runtime.wire import SCHEMA_VERSION, Kind, SensorsMsg, decode, encode
from swarm_runtime.wire.fields import MAX_SWARM_DRONES


def _sensors(heard: list[int] | None = None) -> SensorsMsg:
    extra = {} if heard is None else {"heard_ids": np.array(heard, dtype=np.int64)}
    return SensorsMsg(
        frame=4, time_s=0.4, drone=2, pvo=np.zeros(6), range_ids=np.array([0, 1]),
        ranges_m=np.array([3.0, 4.0]), bearings=np.zeros((1, 3)) + [1.0, 0.0, 0.0], **extra,
    )  # fmt: skip


def _older_writer(msg: SensorsMsg) -> bytes:
    """The payload a writer from before heard_ids sent: nine elements, laid out by hand."""
    fields = [
        SCHEMA_VERSION, int(Kind.SENSORS), msg.frame, msg.time_s, msg.drone,
        np.asarray(msg.pvo, "<f8").tobytes(), [int(i) for i in msg.range_ids],
        np.asarray(msg.ranges_m, "<f4").tobytes(), np.asarray(msg.bearings, "<f4").tobytes(),
    ]  # fmt: skip
    return bytes(msgpack.packb(fields, use_bin_type=True))


def test_an_older_payload_without_heard_ids_decodes_as_no_radio_range() -> None:
    old = decode(_older_writer(_sensors()))
    assert isinstance(old, SensorsMsg) and old.heard_ids.size == 0
    assert old.range_ids.tolist() == [0, 1] and old.frame == 4


def test_no_radio_range_keeps_the_older_payload_byte_for_byte() -> None:
    assert encode(_sensors()) == _older_writer(_sensors())


@pytest.mark.parametrize("heard", [[2], [0, 1, 2], list(range(MAX_SWARM_DRONES))])
def test_heard_ids_round_trip(heard: list[int]) -> None:
    got = decode(encode(_sensors(heard)))
    assert isinstance(got, SensorsMsg) and got.heard_ids.tolist() == heard
    assert len(msgpack.unpackb(encode(_sensors(heard)), raw=False)) == 10


@pytest.mark.parametrize(
    "bad", [[MAX_SWARM_DRONES], [-1], "1,2", [0.5], list(range(MAX_SWARM_DRONES + 1))]
)
def test_bad_heard_ids_are_rejected(bad: object) -> None:
    fields = msgpack.unpackb(encode(_sensors([2])), raw=False)
    fields[-1] = bad
    with pytest.raises(MessageError, match="heard_ids"):
        decode(msgpack.packb(fields, use_bin_type=True))
