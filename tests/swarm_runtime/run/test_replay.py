"""swarm replay: recorded frames to fresh agents give the original run's estimates."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from swarm_runtime.report import write_report
from swarm_runtime.run.offline import run_offline
from swarm_runtime.run.recording import RECORDING_NAME, read_recording
from swarm_runtime.run.replay import replay, replay_scenario
from swarm_runtime.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]
SWARM = [sys.executable, "-m", "swarm_runtime.cli"]
SHORT = ["--set", "duration_s=3"]


def _metrics(run_dir: Path) -> dict:
    return json.loads((run_dir / "metrics.json").read_text())


@pytest.fixture(scope="module")
def original(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An offline lockstep demo run (3 s) with --record, reported."""
    run_dir = tmp_path_factory.mktemp("orig") / "run"
    sc = load_scenario(ROOT / "scenarios/demo.yaml", ["duration_s=3"])
    run_offline(sc, run_dir, pgo=True, record=True)
    write_report(run_dir)
    return run_dir


def test_offline_replay_reproduces_the_offline_run(original: Path, tmp_path: Path) -> None:
    recording = read_recording(original / RECORDING_NAME)
    out = tmp_path / "replay"
    result = replay(recording, replay_scenario(recording, []), out, offline=True)
    assert result.finished and result.frames == 30
    a, b = _metrics(original), write_report(out).document
    assert a["rpe_rmse_m"] == b["rpe_rmse_m"]
    assert a["rpe_rmse_m_per_drone"] == b["rpe_rmse_m_per_drone"]
    assert a["match"] == b["match"]
    assert (original / "estimates.csv").read_bytes() == (out / "estimates.csv").read_bytes()


def test_replay_overrides_matcher_and_pgo(original: Path, tmp_path: Path) -> None:
    recording = read_recording(original / RECORDING_NAME)
    sc = replay_scenario(recording, ["matcher=none", "pgo.enabled=false"])
    assert sc.matcher.kind == "none" and not sc.pgo.enabled and sc.seed == recording.scenario.seed
    replay(recording, sc, tmp_path / "pvo", offline=True)
    m = write_report(tmp_path / "pvo").document
    assert m["matcher"] == "none" and m["pgo"] is False
    assert m["rpe_rmse_m"] > _metrics(original)["rpe_rmse_m"]  # PVO alone drifts


def test_replay_of_a_cut_recording_covers_its_complete_frames(
    original: Path, tmp_path: Path
) -> None:
    data = (original / RECORDING_NAME).read_bytes()
    cut = tmp_path / RECORDING_NAME
    cut.write_bytes(data[: len(data) // 2])
    recording = read_recording(cut)
    assert 0 < len(recording.frames) < 30
    replay(recording, recording.scenario, tmp_path / "run", offline=True)
    assert write_report(tmp_path / "run").document["frames"] == len(recording.frames)


def _run(args: list[str]) -> None:
    res = subprocess.run(SWARM + args, cwd=ROOT, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr + res.stdout


@pytest.mark.slow
@pytest.mark.multiprocess
def test_networked_recording_replays_offline_and_over_zenoh(tmp_path: Path) -> None:
    """The launcher's recorder sees every message; both replays give the same RPE."""
    net, off, rep = tmp_path / "net", tmp_path / "replay-offline", tmp_path / "replay-net"
    _run(["run", "scenarios/demo.yaml", "--record", "--out", str(net), *SHORT])
    recording = read_recording(net / RECORDING_NAME)
    run_id = recording.metadata["run_id"]
    assert recording.closed and len(recording.frames) == 30
    assert recording.counts[f"swarm/{run_id}/drone/4/poses"] == 30
    assert recording.counts[f"tele/{run_id}/drone/4/frame"] == 30
    _run(["replay", str(net / RECORDING_NAME), "--offline", "--out", str(off)])
    _run(["replay", str(net / RECORDING_NAME), "--out", str(rep)])
    rpe = {d.name: _metrics(d)["rpe_rmse_m"] for d in (net, off, rep)}
    assert len(set(rpe.values())) == 1, rpe
    assert _metrics(rep)["match"] == _metrics(net)["match"]
    run = json.loads((rep / "run.json").read_text())
    assert run["finished"] and all(code == 0 for code in run["exit_codes"].values())
