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
