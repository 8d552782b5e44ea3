"""From a flight to frames and a recording that swarm replay runs, scored against the
motion capture, with what was synthesized said everywhere."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from swarm_runtime.datasets import (
    DatasetFormat,
    ImportSettings,
    OdometrySource,
    import_dataset,
    read_flight,
)
from swarm_runtime.datasets.synthesize import synthesize
from swarm_runtime.errors import DatasetError
from swarm_runtime.report import write_report
from swarm_runtime.run.recording import read_recording
from swarm_runtime.run.replay import replay, replay_scenario
from tests.swarm_runtime.datasets.files import write_miluv, write_tiers


def test_ranges_come_when_they_come_and_frames_without_one_carry_none(tmp_path: Path) -> None:
    flight = read_flight(DatasetFormat.MILUV, write_miluv(tmp_path / "exp"))
    imp = synthesize(flight, ImportSettings(rate_hz=10.0))
    counts = [len(s.range_ids) for ff in imp.frames for s in ff.sensors]
    assert 0 in counts and max(counts) >= 1  # four ranges a second among three robots
    total = sum(counts)
    assert total == pytest.approx(flight.ranges.range_m.size, abs=4)  # each robot its own
    assert imp.scenario.n_drones == 3 and imp.scenario.n_frames == len(imp.frames)
    assert any("odometry: the motion capture" in s for s in imp.synthesized)
    takeoff = imp.scenario.takeoff[0].position_m
    assert np.allclose(takeoff, imp.frames[0].truth.poses_w[0, 3:], atol=1e-6)
    with pytest.raises(DatasetError, match="no odometry of its own"):
        synthesize(flight, ImportSettings(odometry=OdometrySource.OWN))


def test_own_odometry_is_kept_with_its_measured_noise(tmp_path: Path) -> None:
    flight = read_flight(DatasetFormat.TIERS, write_tiers(tmp_path / "bag"))
    imp = synthesize(flight, ImportSettings())
    assert any("the robots' own" in k for k in imp.kept)
    assert imp.scenario.sensors.pvo.trans_noise_m < 0.05
    mocap = synthesize(flight, ImportSettings(odometry=OdometrySource.MOCAP))
    assert mocap.scenario.sensors.pvo.trans_noise_m == 0.1


def test_an_import_replays_offline_and_the_metrics_name_the_dataset(tmp_path: Path) -> None:
    src = write_miluv(tmp_path / "exp")
    out = tmp_path / "rec" / "recording.mcap"
    import_dataset(DatasetFormat.MILUV, src, out, ImportSettings(seed=3))
    rec = read_recording(out)
    assert rec.metadata["dataset"] == "miluv-exp" and "camera" in rec.metadata["synthesized"]
    assert len(rec.frames) > 60  # 7.5 s of motion capture at 10 Hz
    sc = replay_scenario(rec, ["matcher=learned"])
    res = replay(rec, sc, tmp_path / "run", offline=True)
    assert res.finished
    write_report(tmp_path / "run")
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert m["dataset"]["name"] == "miluv-exp" and m["dataset"]["kept"]
    assert m["rpe_rmse_m"] is not None and np.isfinite(m["rpe_rmse_m"])
    run = json.loads((tmp_path / "run" / "run.json").read_text())
    assert run["dataset"]["synthesized"] == m["dataset"]["synthesized"]


@pytest.mark.slow
@pytest.mark.multiprocess
def test_an_import_replays_over_zenoh_as_offline(tmp_path: Path) -> None:
    """Networked lockstep replay of an imported flight gives the offline replay's RPE."""
    import subprocess
    import sys

    out = tmp_path / "recording.mcap"
    import_dataset(DatasetFormat.TIERS, write_tiers(tmp_path / "bag"), out, ImportSettings())
    swarm = [sys.executable, "-m", "swarm_runtime.cli"]
    rpe = {}
    for name, extra in (("offline", ["--offline"]), ("net", [])):
        run = tmp_path / name
        res = subprocess.run(
            [*swarm, "replay", str(out), "--matcher", "learned", *extra, "--out", str(run)],
            capture_output=True,
            text=True,
            timeout=240,
        )
        assert res.returncode == 0, res.stderr + res.stdout
        rpe[name] = json.loads((run / "metrics.json").read_text())["rpe_rmse_m"]
    assert rpe["offline"] == rpe["net"]
