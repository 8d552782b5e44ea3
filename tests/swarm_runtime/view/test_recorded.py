"""swarm view RECORDING: every complete frame with its telemetry, logged at its time;
the CLI's bad input; the agents never import the view's libraries."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from swarm_runtime.cli import main
from swarm_runtime.run.recording import read_recording
from swarm_runtime.view.live import ViewOptions
from swarm_runtime.view.recorded import recorded_frames, view_recording
from tests.swarm_runtime.view.conftest import FRAMES, ROOT


def test_recorded_frames_carry_every_agent_telemetry(demo_recording: Path) -> None:
    rec = read_recording(demo_recording)
    frames = list(recorded_frames(rec))
    assert [p.frame for p in frames] == list(range(FRAMES))
    assert all(p.complete and set(p.sensors) == set(range(5)) for p in frames)


def test_a_recording_saves_to_an_rrd_file(demo_recording: Path, tmp_path: Path) -> None:
    view = view_recording(demo_recording, ViewOptions(), save=tmp_path / "demo.rrd")
    view.stream.flush()
    assert view.server is None and view.frames == FRAMES
    data = (tmp_path / "demo.rrd").read_bytes()
    assert data[:4] == b"RRF2" and len(data) > 10_000  # Rerun's file magic


def test_view_refuses_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["view", str(tmp_path / "none.mcap"), "--save", str(tmp_path / "x.rrd")]) == 2
    assert main(["view"]) == 3  # neither a recording nor --connect/--run-id
    out = tmp_path / "run"
    assert (
        main(["run", str(ROOT / "scenarios/demo.yaml"), "--offline", "--view", "--out", str(out)])
        == 2
    )
    assert "--view needs the networked run" in capsys.readouterr().err


def test_agents_never_import_the_view_libraries() -> None:
    code = (
        "import sys, agents.__main__, agents.agent, swarm_runtime.run.launch; "
        "bad = [m for m in ('rerun', 'foxglove_schemas_protobuf', 'rosbags') if m in sys.modules]; "
        "print(bad); sys.exit(1 if bad else 0)"
    )
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
