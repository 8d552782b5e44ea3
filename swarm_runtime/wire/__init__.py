"""The wire: every message's declaration (:mod:`.messages`, :mod:`.fields`), its
encodings (:mod:`.codec`, :mod:`.compact`), the compact number formats
(:mod:`.quantization`) and the key expressions and topics (:mod:`.keys`). Pure (msgpack
and numpy): no Zenoh."""

from swarm_runtime.wire.codec import MAX_PAYLOAD_BYTES, SCHEMA_VERSION, decode, encode, kind_code
from swarm_runtime.wire.fields import MAX_DETECTIONS, MAX_DRONES
from swarm_runtime.wire.keys import Topic
from swarm_runtime.wire.messages import (
    AgentMessage,
    ControlMsg,
    Kind,
    Message,
    PosesMsg,
    PvoMsg,
    SensorsMsg,
    StateMsg,
    TelemetryMsg,
    TruthMsg,
    WireEncoding,
)

__all__ = [
    "MAX_DETECTIONS",
    "MAX_DRONES",
    "MAX_PAYLOAD_BYTES",
    "SCHEMA_VERSION",
    "AgentMessage",
    "ControlMsg",
    "Kind",
    "Message",
    "PosesMsg",
    "PvoMsg",
    "SensorsMsg",
    "StateMsg",
    "TelemetryMsg",
    "Topic",
    "TruthMsg",
    "WireEncoding",
    "decode",
    "encode",
    "kind_code",
]
