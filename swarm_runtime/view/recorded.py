"""``swarm view RECORDING.mcap``: a finished (or cut-off) run in the 3D view, with a time
slider over its frames.

The recording is read with :func:`~swarm_runtime.run.recording.read_recording` (which
checks it and gives the scenario, hence the trees, and the truth and sensors of every
complete frame), and once more for the agents' telemetry. Every frame is logged at its
``frame`` and ``sim_time``, so Rerun's time panel scrubs through the run.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import rerun as rr
from mcap.records import Channel, Message, Schema

from swarm_runtime.errors import MessageError
from swarm_runtime.run.recording import Recording, _records, read_recording
from swarm_runtime.view.assemble import FrameAssembler, FrameParts
from swarm_runtime.view.live import ViewOptions
from swarm_runtime.view.rerun_sink import RerunSink
from swarm_runtime.view.scene import scene_frame
from swarm_runtime.view.server import ViewServer, new_stream, serve
from swarm_runtime.wire import TelemetryMsg, decode
from swarm_runtime.world import World

log = logging.getLogger(__name__)

TELEMETRY_SCHEMA = f"swarm.{TelemetryMsg.__name__}"


def recorded_telemetry(path: Path) -> Iterator[TelemetryMsg]:
    """Every telemetry message of a recording, in file order (a cut-off tail ends it)."""
    schemas: dict[int, str] = {}
    telemetry_channels: set[int] = set()
    with path.open("rb") as f:
        for rec in _records(f, path):  # the reader's own record loop, tolerant of a cut tail
            if isinstance(rec, Schema):
                schemas[rec.id] = rec.name
            elif isinstance(rec, Channel) and schemas.get(rec.schema_id) == TELEMETRY_SCHEMA:
                telemetry_channels.add(rec.id)
            elif isinstance(rec, Message) and rec.channel_id in telemetry_channels:
                try:
                    msg = decode(rec.data)
                except MessageError as err:
                    log.warning("%s: a telemetry message does not decode (%s)", path, err)
                    continue
                if isinstance(msg, TelemetryMsg):
                    yield msg


def recorded_frames(recording: Recording) -> Iterator[FrameParts]:
    """The recording's complete frames with their telemetry, in frame order."""
    assembler = FrameAssembler(max_pending=None)
    for ff in recording.frames:
        assembler.add(ff.truth)
        for s in ff.sensors:
            assembler.add(s)
    last = len(recording.frames) - 1
    for tel in recorded_telemetry(recording.path):
        if tel.frame <= last:
            assembler.add(tel)
    yield from assembler.ready(flush=True)


def log_recording(recording: Recording, rec: rr.RecordingStream, options: ViewOptions) -> int:
    """Log the world and every frame of ``recording`` into ``rec``; returns the frames."""
    sc = recording.scenario
    sink = RerunSink(rec)
    sink.world(World(sc).obstacles)
    frames = 0
    for parts in recorded_frames(recording):
        assert parts.truth is not None
        sink.frame(
            scene_frame(parts.truth, parts.sensors, parts.telemetry, sc.rate_hz, options.observers)
        )
        frames += 1
    rec.flush()
    return frames


@dataclass(frozen=True)
class RecordedView:
    """A recording logged into ``stream``: served while ``stream`` lives (Rerun shuts its
    server down with the stream), unless it was saved to a file (``server`` None)."""

    stream: rr.RecordingStream
    server: ViewServer | None
    frames: int


def view_recording(path: Path, options: ViewOptions, save: Path | None = None) -> RecordedView:
    """Serve the view of a recording (or, with ``save``, write it to that ``.rrd`` file for
    ``rerun FILE.rrd``). Raises :class:`~swarm_runtime.run.recording.RecordingError` for a
    bad file."""
    recording = read_recording(path)
    rec = new_stream(f"{recording.scenario.name}-{recording.metadata.get('run_id', 'run')}")
    server = None
    if save is not None:
        rec.save(save)
    else:
        server = serve(rec, options.web_port, options.grpc_port, options.host, options.memory_limit)
    frames = log_recording(recording, rec, options)
    log.info("%s: %d frames in the view", path, frames)
    return RecordedView(rec, server, frames)
