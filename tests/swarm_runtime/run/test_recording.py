"""recording.mcap: layout, schemas, crash safety (cut-off files) and bad input."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader
from mcap.writer import Writer

from swarm_runtime.cli import main
from swarm_runtime.run.offline import run_offline
from swarm_runtime.run.recording import (
    MESSAGE_ENCODING,
    RECORDED,
    RECORDING_NAME,
    SCHEMA_ENCODING,
    McapRecorder,
    RecordingError,
    read_recording,
    recorded_key_exprs,
    schema_json,
)
from swarm_runtime.scenario import Scenario, load_scenario
from swarm_runtime.wire import PosesMsg, decode, encode, keys
from swarm_runtime.wire.keys import Topic
from swarm_runtime.world.feed import world_feed

ROOT = Path(__file__).resolve().parents[3]
FRAMES = 12


def _scenario(duration_s: float) -> Scenario:
    return load_scenario(ROOT / "scenarios/demo.yaml", [f"duration_s={duration_s}"])


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An offline demo run of FRAMES frames with --record; returns its run directory."""
    run_dir = tmp_path_factory.mktemp("rec") / "run"
    run_offline(_scenario(FRAMES / 10), run_dir, pgo=True, record=True)
    return run_dir


def _expected_topics(n: int, run: str = "offline") -> set[str]:
    topics = {keys.truth(run)}
    for i in range(n):
        topics |= {keys.sensors(run, i), keys.telemetry(run, i)}
        topics |= {keys.swarm(run, i, t) for t in keys.LOAD_TOPICS}
    return topics


def test_mcap_reader_lists_channels_schemas_and_the_scenario(recorded: Path) -> None:
    with (recorded / RECORDING_NAME).open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        # the wire channels; the Foxglove ones (protobuf) are tests/swarm_runtime/view's
        wire = [c for c in summary.channels.values() if c.message_encoding == MESSAGE_ENCODING]
        assert {c.topic for c in wire} == _expected_topics(5)
        assert {c.message_encoding for c in summary.channels.values()} == {
            MESSAGE_ENCODING,
            "protobuf",
        }
        by_topic = {c.topic: c.id for c in summary.channels.values()}
        counts = summary.statistics.channel_message_counts
        assert counts[by_topic[keys.truth("offline")]] == FRAMES
        assert counts[by_topic[keys.sensors("offline", 3)]] == FRAMES
        assert counts[by_topic[keys.swarm("offline", 3, Topic.POSES)]] == FRAMES
        # states staggered, drone i's after frames i, i + 10, ...: drone 3's after frame 3
        assert counts[by_topic[keys.swarm("offline", 3, Topic.STATE)]] == 1
        assert len(summary.chunk_indexes) == FRAMES  # one chunk per frame
        for schema in (s for s in summary.schemas.values() if s.encoding != "protobuf"):
            assert schema.encoding == SCHEMA_ENCODING
            doc = json.loads(schema.data)
            assert schema.name == f"swarm.{doc['kind']}" and doc["fields"]
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        assert attachments["scenario.yaml"].decode() == (recorded / "scenario.yaml").read_text()
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        assert meta["swarm.run"]["run_id"] == "offline" and meta["swarm.run"]["drones"] == "5"


def test_every_payload_decodes_to_its_schema_kind(recorded: Path) -> None:
    seen = 0
    with (recorded / RECORDING_NAME).open("rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.message_encoding != MESSAGE_ENCODING:
                continue  # a Foxglove channel (tests/swarm_runtime/view/test_foxglove.py)
            msg = decode(message.data)
            assert schema is not None and schema.name == f"swarm.{type(msg).__name__}"
            assert message.log_time == round(msg.frame * 1e8)  # frame / 10 Hz [ns]
            assert keys.drone_of(channel.topic) in (None, getattr(msg, "drone", None))
            seen += 1
    states = sum(len(range(i, FRAMES, 10)) for i in range(5))  # 2 + 2 + 1 + 1 + 1
    assert seen == FRAMES * (1 + 4 * 5) + states


def test_schemas_describe_every_field_from_its_declaration() -> None:
    for kind in RECORDED:
        doc = json.loads(schema_json(kind))
        assert list(doc["fields"]) == [f.name for f in dataclasses.fields(kind)], kind.__name__
        assert all(text for text in doc["fields"].values()), kind.__name__
    assert "[m; sender body frame]" in json.loads(schema_json(PosesMsg))["fields"]["t"]


def test_recorded_key_exprs_cover_sensors_and_swarm_topics() -> None:
    exprs = [zenoh.KeyExpr(e) for e, _ in recorded_key_exprs("r1")]
    wanted = [keys.sensors("r1", 7)] + [keys.swarm("r1", 7, t) for t in keys.LOAD_TOPICS]
    for key in wanted:
        assert any(e.intersects(zenoh.KeyExpr(key)) for e in exprs), key
    assert not any(e.intersects(zenoh.KeyExpr(keys.truth("r1"))) for e in exprs)


def test_read_back_frames_equal_the_simulated_ones(recorded: Path) -> None:
    rec = read_recording(recorded / RECORDING_NAME)
    assert rec.closed and len(rec.frames) == FRAMES
    sim = list(world_feed(rec.scenario))
    for got, want in zip(rec.frames, sim, strict=True):
        np.testing.assert_array_equal(got.truth.poses_w, want.truth.poses_w)
        for a, b in zip(got.sensors, want.sensors, strict=True):
            assert a.drone == b.drone and a.frame == b.frame
            np.testing.assert_array_equal(a.pvo, b.pvo)
            np.testing.assert_allclose(a.bearings, b.bearings, atol=1e-6)  # float32 wire


def test_no_recording_without_record(tmp_path: Path) -> None:
    run_offline(_scenario(0.3), tmp_path / "run", pgo=True)
    assert not (tmp_path / "run" / RECORDING_NAME).exists()
    assert "recording" not in json.loads((tmp_path / "run" / "run.json").read_text())


def test_unclosed_recorder_leaves_every_finished_frame(tmp_path: Path) -> None:
    """A recorder that is never closed (its process died) loses only the frame in flight."""
    sc = _scenario(0.8)
    path = tmp_path / RECORDING_NAME
    tap = McapRecorder(path, sc, "r", "test")
    for ff in world_feed(sc):
        tap.write(keys.truth("r"), encode(ff.truth), ff.truth)
        for s in ff.sensors:
            tap.write(keys.sensors("r", s.drone), encode(s), s)
    snapshot = tmp_path / "crashed.mcap"
    snapshot.write_bytes(path.read_bytes())  # what a SIGKILL would leave on disk now
    tap.close()
    rec = read_recording(snapshot)
    assert not rec.closed and len(rec.frames) == sc.n_frames - 1
    assert [f.truth.frame for f in rec.frames] == list(range(sc.n_frames - 1))


def test_a_file_cut_anywhere_reads_a_prefix_of_its_frames(recorded: Path, tmp_path: Path) -> None:
    data = (recorded / RECORDING_NAME).read_bytes()
    full = read_recording(recorded / RECORDING_NAME).frames
    cut_file = tmp_path / "cut.mcap"
    counts = []
    footer = 1 + 8 + 20 + 8  # opcode, length, footer fields, closing magic [bytes]
    for cut in np.linspace(len(data) // 8, len(data) - footer, 40).astype(int):
        cut_file.write_bytes(data[:cut])
        rec = read_recording(cut_file)
        assert not rec.closed
        assert [f.truth.frame for f in rec.frames] == list(range(len(rec.frames)))
        for a, b in zip(rec.frames, full, strict=False):
            np.testing.assert_array_equal(a.truth.poses_w, b.truth.poses_w)
        counts.append(len(rec.frames))
    assert counts == sorted(counts) and counts[0] < counts[-1] == FRAMES
    cut_file.write_bytes(data[:20])  # inside the header
    with pytest.raises(RecordingError, match="not an MCAP file"):
        read_recording(cut_file)


@pytest.mark.slow
def test_killed_recording_run_is_readable(tmp_path: Path) -> None:
    """SIGKILL a real `swarm run --offline --record` mid-run; its frames so far replay."""
    out = tmp_path / "run"
    argv = [sys.executable, "-m", "swarm_runtime.cli", "run", "scenarios/demo.yaml"]
    argv += ["--offline", "--record", "--out", str(out)]
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        frames = 0
        while frames < 10 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.3)
            if (out / RECORDING_NAME).is_file():
                try:
                    frames = len(read_recording(out / RECORDING_NAME).frames)
                except RecordingError:
                    frames = 0  # not even the scenario attachment yet
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    rec = read_recording(out / RECORDING_NAME)
    assert not rec.closed and 10 <= len(rec.frames) < rec.scenario.n_frames


def _one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def test_bad_recordings_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["replay", str(tmp_path / "missing.mcap"), "--offline"]) == 2
    assert "no such recording" in _one_line_error(capsys)
    text = tmp_path / "notes.mcap"
    text.write_text("not an mcap file\n")
    assert main(["replay", str(text), "--offline"]) == 2
    assert "not an MCAP file" in _one_line_error(capsys)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert main(["replay", str(empty), "--offline"]) == 2
    assert "not an MCAP file" in _one_line_error(capsys)
    foreign = tmp_path / "foreign.mcap"
    with foreign.open("wb") as f:
        w = Writer(f)
        w.start(profile="swarm")
        w.finish()
    assert main(["replay", str(foreign), "--offline"]) == 2
    assert "no scenario.yaml attachment" in _one_line_error(capsys)
    other = tmp_path / "ros.mcap"
    with other.open("wb") as f:
        w = Writer(f)
        w.start(profile="ros2")
        w.finish()
    assert main(["replay", str(other), "--offline"]) == 2
    assert "profile 'ros2'" in _one_line_error(capsys)
