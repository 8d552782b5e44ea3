"""MCAP recordings of a run: sensor frames, inter-agent messages, ground truth, telemetry.

One channel per Zenoh key (``sim/<run>/drone/<i>/sensors``, ``sim/<run>/truth``,
``swarm/<run>/drone/<i>/{pvo,poses,state}``, ``tele/<run>/drone/<i>/frame``), message
encoding ``msgpack``: every message is the exact wire payload that
:func:`swarm_runtime.wire.encode` produced. One schema per message kind, schema
encoding ``swarm-fields+json``: a short JSON description of the decoded fields (shape,
unit, frame). The resolved scenario is the attachment ``scenario.yaml``; run facts are the
metadata record ``swarm.run``. docs/recording.md has the whole layout. Beside the wire
channels, the Foxglove channels (``/foxglove/...``, protobuf, Foxglove's well-known schemas:
:mod:`swarm_runtime.view.foxglove`) show the scene in Foxglove; :func:`read_recording` skips them.

Times: ``log_time`` is the simulated time of the message's frame, frame / rate_hz [ns];
``publish_time`` is the wall clock when the recorder got it [ns since the Unix epoch].

Crash safety: messages collect in one zstd chunk per frame; the chunk is written and
flushed to the operating system as soon as a message of a later frame arrives (and at
close), so a recorder killed mid-run leaves a file whose complete chunks
:func:`read_recording` reads back. Such a file lacks its summary and footer
(:attr:`Recording.closed` is False); ``mcap recover`` from the mcap CLI rebuilds them.
"""

from __future__ import annotations

import datetime as dt
import json
import logging
import struct
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import yaml
import zstandard
from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Attachment, Channel, Footer, Header, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, IndexType, Writer

from swarm_runtime import wire
from swarm_runtime.errors import MessageError, SwarmError
from swarm_runtime.scenario import Scenario, dump_scenario, scenario_from_dict
from swarm_runtime.wire import keys
from swarm_runtime.wire.fields import field_docs
from swarm_runtime.wire.keys import Topic
from swarm_runtime.world.feed import FeedFrame

log = logging.getLogger(__name__)

RECORDING_NAME = "recording.mcap"
PROFILE = "swarm"
MESSAGE_ENCODING = "msgpack"
SCHEMA_ENCODING = "swarm-fields+json"
SCENARIO_ATTACHMENT = "scenario.yaml"
METADATA_NAME = "swarm.run"
# Chunk, attachment and metadata indexes only: a chunk is one frame, so per-message
# indexes inside it would only add bytes (a quarter of a forest-8 recording).
INDEXES = IndexType.CHUNK | IndexType.ATTACHMENT | IndexType.METADATA
# what a truncated tail raises while it is parsed: short reads, a cut zstd frame, a CRC
_TRUNCATION_ERRORS = (McapError, ValueError, struct.error, zstandard.ZstdError)

# The recorded kinds (control messages are not recorded); each one's schema is written
# from its declaration (swarm_runtime.wire.messages).
RECORDED = (
    wire.SensorsMsg,
    wire.TruthMsg,
    wire.PvoMsg,
    wire.PosesMsg,
    wire.StateMsg,
    wire.TelemetryMsg,
)


class RecordingError(SwarmError):
    """A recording is missing, not an MCAP file, or not one written by ``--record``."""


def recorded_key_exprs(run_id: str) -> tuple[tuple[str, Topic], ...]:
    """(key expression, topic) a networked recorder subscribes to besides truth and
    telemetry: every drone's sensors and every inter-agent topic."""
    swarm = tuple((keys.swarm_all(run_id, t), t) for t in keys.LOAD_TOPICS)
    return ((keys.sensors_all(run_id), Topic.SENSORS), *swarm)


def schema_json(kind: type) -> bytes:
    """The JSON description stored as the MCAP schema of one message kind."""
    doc = {
        "kind": kind.__name__,
        "wire": "msgpack array from swarm_runtime.wire.encode; decode with "
        "swarm_runtime.wire.decode",
        "wire_schema_version": wire.SCHEMA_VERSION,
        "fields": field_docs(kind),
    }
    return json.dumps(doc, separators=(",", ":")).encode()


def _foxglove_channels(writer: Writer, scenario: Scenario, run_id: str) -> Any:
    """The Foxglove channels beside the wire ones (swarm_runtime/view/foxglove.py), or
    None without the ``view`` extra (foxglove-schemas-protobuf)."""
    try:
        from swarm_runtime.view.foxglove import FoxgloveChannels
    except ImportError as err:
        log.warning("recording without Foxglove channels (%s); pip install -e '.[view]'", err)
        return None
    return FoxgloveChannels(writer, scenario, run_id)


class McapRecorder:
    """Writes one ``recording.mcap``; feed it wire payloads in arrival order."""

    def __init__(
        self,
        path: Path,
        scenario: Scenario,
        run_id: str,
        network: str,
        extra: dict[str, str] | None = None,
    ) -> None:
        """extra: more entries of the ``swarm.run`` metadata record (``swarm import``: the
        dataset, what it kept and what was synthesized)."""
        self.path = path
        self._ns_per_frame = 1e9 / scenario.rate_hz
        self._file: IO[bytes] = path.open("wb")
        self._writer = Writer(self._file, compression=CompressionType.ZSTD, index_types=INDEXES)
        self._writer.start(profile=PROFILE, library="swarm-runtime")
        now = time.time_ns()
        scenario_yaml = dump_scenario(scenario).encode()
        self._writer.add_attachment(now, 0, SCENARIO_ATTACHMENT, "application/yaml", scenario_yaml)
        info = {
            "run_id": run_id,
            "network": network,
            "wire_schema_version": str(wire.SCHEMA_VERSION),
            "scenario": scenario.name,
            "drones": str(scenario.n_drones),
            "rate_hz": repr(scenario.rate_hz),
            "seed": str(scenario.seed),
            "matcher": str(scenario.matcher),
            "pgo": str(scenario.pgo.enabled).lower(),
            "started_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        self._writer.add_metadata(METADATA_NAME, info | (extra or {}))
        self._file.flush()
        self._schemas: dict[type, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: Counter[int] = Counter()
        self._frame = -1
        self._foxglove = _foxglove_channels(self._writer, scenario, run_id)

    def write(self, key: str, payload: bytes, msg: wire.Message) -> None:
        """Record ``payload`` (the wire bytes of ``msg``) on channel ``key``.

        Flushes the previous frame's chunk when ``msg`` belongs to a later frame. Kinds
        without a schema (control messages) are not recorded.
        """
        if type(msg) not in RECORDED:
            return
        if msg.frame > self._frame:
            if self._frame >= 0:
                self._writer.flush()
            self._frame = msg.frame
        channel = self._channel(key, type(msg))
        self._sequence[channel] += 1
        log_time, publish_time = round(msg.frame * self._ns_per_frame), time.time_ns()
        self._writer.add_message(
            channel_id=channel,
            log_time=log_time,
            data=payload,
            publish_time=publish_time,
            sequence=self._sequence[channel],
        )
        if self._foxglove is not None:
            self._foxglove.write(msg, log_time, publish_time)

    def _channel(self, key: str, kind: type) -> int:
        channel = self._channels.get(key)
        if channel is None:
            schema = self._schemas.get(kind)
            if schema is None:
                name = f"swarm.{kind.__name__}"
                schema = self._writer.register_schema(name, SCHEMA_ENCODING, schema_json(kind))
                self._schemas[kind] = schema
            channel = self._writer.register_channel(key, MESSAGE_ENCODING, schema)
            self._channels[key] = channel
        return channel

    def close(self) -> None:
        """Write the last chunk, the summary and the footer; close the file."""
        self._writer.finish()
        self._file.close()


@dataclass(frozen=True)
class Recording:
    """A recording, read back.

    scenario: the resolved scenario of the recorded run.
    metadata: the ``swarm.run`` record (run id, network, wire schema version, ...).
    counts: topic -> messages read, for every channel.
    frames: the complete frames (truth and every drone's sensors) 0, 1, ... up to the
        first incomplete one.
    closed: the file ends with its footer; False for a recorder that was killed.
    """

    path: Path
    scenario: Scenario
    metadata: dict[str, str]
    counts: dict[str, int]
    frames: tuple[FeedFrame, ...]
    closed: bool


def _records(f: IO[bytes], path: Path) -> Iterator[McapRecord]:
    """Every record that is complete; stops quietly at a cut-off tail."""
    started = False
    try:
        for record in StreamReader(f, validate_crcs=True).records:
            started = True
            yield record
    except InvalidMagic:
        if not started:
            raise RecordingError(
                f"{path}: not an MCAP file; give the recording.mcap of a run made with "
                "`swarm run --record`"
            ) from None
    except _TRUNCATION_ERRORS as err:
        if not started:
            raise RecordingError(
                f"{path}: not an MCAP file (empty or cut off before its header: {err!r})"
            ) from None
        log.warning("%s: cut off after the last complete record (%r)", path, err)


def read_recording(path: Path) -> Recording:
    """Read a recording, tolerating a cut-off tail. Raises :class:`RecordingError`."""
    if not path.is_file():
        raise RecordingError(
            f"{path}: no such recording; give the recording.mcap of a run made with "
            "`swarm run --record`"
        )
    schemas: dict[int, str] = {}
    topics: dict[int, tuple[str, str]] = {}
    scenario_yaml: bytes | None = None
    metadata: dict[str, str] = {}
    counts: Counter[str] = Counter()
    decoded: dict[str, list[wire.Message]] = {"swarm.TruthMsg": [], "swarm.SensorsMsg": []}
    closed = False
    with path.open("rb") as f:
        for rec in _records(f, path):
            if isinstance(rec, Header) and rec.profile != PROFILE:
                raise RecordingError(f"{path}: MCAP profile {rec.profile!r}, not a swarm one")
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel):
                topics[rec.id] = (rec.topic, schemas.get(rec.schema_id, ""))
            elif isinstance(rec, Attachment) and rec.name == SCENARIO_ATTACHMENT:
                scenario_yaml = rec.data
            elif isinstance(rec, Metadata) and rec.name == METADATA_NAME:
                metadata = dict(rec.metadata)
            elif isinstance(rec, Message) and rec.channel_id in topics:
                topic, schema = topics[rec.channel_id]
                counts[topic] += 1
                if schema in decoded:
                    decoded[schema].append(_decode(rec.data, path, topic, metadata))
            elif isinstance(rec, Footer):
                closed = True
    scenario = _scenario(scenario_yaml, path)
    frames = _complete_frames(decoded, scenario.n_drones, path)
    return Recording(path, scenario, metadata, dict(counts), frames, closed)


def _decode(data: bytes, path: Path, topic: str, metadata: dict[str, str]) -> wire.Message:
    try:
        return wire.decode(data)
    except MessageError as err:
        version = metadata.get("wire_schema_version", "?")
        raise RecordingError(
            f"{path}: a message on {topic} does not decode ({err}); it was recorded with "
            f"wire schema version {version}, this build reads {wire.SCHEMA_VERSION}"
        ) from None


def _scenario(data: bytes | None, path: Path) -> Scenario:
    if data is None:
        raise RecordingError(
            f"{path}: no {SCENARIO_ATTACHMENT} attachment; not a recording written by "
            "`swarm run --record` (or cut off before its first frame)"
        )
    try:
        raw: Any = yaml.safe_load(data.decode("utf-8"))
    except (UnicodeDecodeError, yaml.YAMLError) as err:
        raise RecordingError(f"{path}: the recorded scenario is unreadable ({err})") from None
    return scenario_from_dict(raw, origin=f"{path} ({SCENARIO_ATTACHMENT})")


def _complete_frames(
    decoded: dict[str, list[wire.Message]], n: int, path: Path
) -> tuple[FeedFrame, ...]:
    """Frames 0, 1, ... that have their truth and all n sensors, up to the first gap."""
    truth = {m.frame: m for m in decoded["swarm.TruthMsg"] if isinstance(m, wire.TruthMsg)}
    sensors: dict[int, dict[int, wire.SensorsMsg]] = {}
    for m in decoded["swarm.SensorsMsg"]:
        if isinstance(m, wire.SensorsMsg):
            sensors.setdefault(m.frame, {})[m.drone] = m
    frames: list[FeedFrame] = []
    for k in range(len(truth)):
        per_drone = sensors.get(k, {})
        if k not in truth or any(i not in per_drone for i in range(n)):
            log.warning("%s: frame %d is incomplete; replaying frames 0..%d", path, k, k - 1)
            break
        frames.append(FeedFrame(truth[k], tuple(per_drone[i] for i in range(n))))
    return tuple(frames)
