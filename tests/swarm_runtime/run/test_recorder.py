"""The recorder's frames.csv: one column per declared telemetry column, as the report reads
them back."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from swarm_runtime.report.metrics import compute_metrics
from swarm_runtime.report.tables import load_run
from swarm_runtime.run.recorder import FRAME_COLUMNS, Recorder
from swarm_runtime.scenario import scenario_from_dict
from swarm_runtime.wire import TelemetryMsg, TruthMsg


def _telemetry(frame: int, drone: int, cpu_ms: float) -> TelemetryMsg:
    return TelemetryMsg(
        frame=frame,
        drone=drone,
        t_est=np.zeros((2, 3)),
        var=np.zeros(2),
        assignment=np.full(2, -1),
        latency_ms=1.0,
        rejected=frame,
        cpu_ms=cpu_ms,
    )


def test_frames_csv_carries_each_frames_cpu_time(tmp_path: Path) -> None:
    sc = scenario_from_dict({"name": "t", "duration_s": 0.2, "formation": {"drones": 2}})
    rec = Recorder(tmp_path, sc, pgo=True, network="offline")
    cpu = {(0, 0): 0.0, (0, 1): 1.25, (1, 0): 2.5, (1, 1): 3.0004}
    for frame in (0, 1):
        labels = (np.zeros(0, dtype=np.int64),) * 2
        rec.on_truth(TruthMsg(frame, 0.1 * frame, np.zeros((2, 6)), labels))
        for drone in (0, 1):
            rec.on_telemetry(_telemetry(frame, drone, cpu[frame, drone]))
    rec.close(0.5, finished=True)
    with (tmp_path / "frames.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == FRAME_COLUMNS and "cpu_ms" in FRAME_COLUMNS
    assert {(int(r["frame"]), int(r["agent"])): r["cpu_ms"] for r in rows} == {
        (0, 0): "0.000", (0, 1): "1.250", (1, 0): "2.500", (1, 1): "3.000",
    }  # fmt: skip
    assert [r["rejected"] for r in rows] == ["0", "0", "1", "1"]  # counters as they are
    m = compute_metrics(load_run(tmp_path))
    assert m.cpu_ms_per_agent_frame is not None
    assert m.cpu_ms_per_agent_frame.p50 == 2.5  # of 1.25, 2.5, 3.0; frame 0 of 0 unmeasured
    assert m.cpu_ms_per_agent_frame.p99 == float(np.percentile([1.25, 2.5, 3.0], 99))


def test_only_the_pairs_an_agent_tracks_are_written_and_scored(tmp_path: Path) -> None:
    """With a neighbourhood, telemetry's tracked flags say which t_est rows are estimates:
    the others (zeros) are neither written to estimates.csv nor in the RPE."""
    sc = scenario_from_dict({"name": "t", "duration_s": 0.1, "formation": {"drones": 3}})
    rec = Recorder(tmp_path, sc, pgo=True, network="offline")
    poses = np.zeros((3, 6))
    poses[1, 3], poses[2, 3] = 2.0, 50.0  # drone 2 far away; an untracked zero is 50 m off
    rec.on_truth(TruthMsg(0, 0.0, poses, (np.zeros(0, dtype=np.int64),) * 3))
    t_est = np.zeros((3, 3))
    t_est[1, 0] = 2.5  # drone 0's estimate of drone 1: 0.5 m off
    tracked = np.array([False, True, False])
    rec.on_telemetry(
        TelemetryMsg(
            frame=0, drone=0, t_est=t_est, var=np.zeros(3), assignment=np.full(3, -1),
            latency_ms=1.0, tracked=tracked,
        )
    )  # fmt: skip
    rec.close(0.1, finished=False)
    with (tmp_path / "estimates.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(r["observer"], r["target"]) for r in rows] == [("0", "1")]
    assert rec.rpe_so_far == 0.5
    assert tracked.tolist() == [False, True, False]  # the message is left as it came
