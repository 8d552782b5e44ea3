"""A short recorded demo run, shared by the view tests that read a recording."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_runtime.run.offline import run_offline
from swarm_runtime.run.recording import RECORDING_NAME
from swarm_runtime.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]
FRAMES = 15


@pytest.fixture(scope="session")
def demo_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """recording.mcap of an offline demo run of FRAMES frames."""
    sc = load_scenario(ROOT / "scenarios/demo.yaml", [f"duration_s={FRAMES / 10}"])
    run_dir = tmp_path_factory.mktemp("view-rec") / "run"
    run_offline(sc, run_dir, pgo=True, record=True)
    return run_dir / RECORDING_NAME
