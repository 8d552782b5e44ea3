"""Tests of swarm_runtime.report on synthetic run directories written in tmp_path."""

from __future__ import annotations

import csv
import json
import math
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm_runtime.errors import ReportError
from swarm_runtime.report import build_report, format_summary, write_report
from swarm_runtime.report.tables import ESTIMATE_COLUMNS, read_table

EST_HEADER = [
    "frame", "time_s", "observer", "target", "est_x", "est_y", "est_z",
    "true_x", "true_y", "true_z", "var_m2", "matched", "correct", "visible",
]  # fmt: skip
COMM_HEADER = ["second", "agent", "topic", "tx_bytes", "tx_msgs", "rx_bytes", "rx_msgs"]
FRAMES_HEADER = ["frame", "agent", "latency_ms", "rejected", "stale"]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

# (observer, target) -> per frame: (error along x [m], matched, correct, visible)
HAND_ESTIMATES = {
    (0, 1): [(2.0, 1, 1, 1), (2.0, 1, 0, 1), (-2.0, 0, 0, 1)],
    (1, 0): [(1.0, 1, 1, 1), (0.0, 0, 0, 0), (-1.0, 1, 1, 1)],
}
# agent -> topic -> (tx_bytes, tx_msgs, rx_bytes, rx_msgs) in every one of 3 seconds
HAND_COMM = {
    0: {"pvo": (100, 1, 50, 1), "poses": (200, 1, 100, 1), "sensors": (0, 0, 1000, 1)},
    1: {"pvo": (50, 1, 100, 1), "poses": (100, 1, 200, 1), "sensors": (0, 0, 1000, 1)},
}


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def hand_estimate_rows() -> list[list[Any]]:
    rows = []
    for (obs, tgt), per_frame in HAND_ESTIMATES.items():
        for frame, (dx, m, c, v) in enumerate(per_frame):
            true = [1.0 + frame, 2.0 * obs - 1.0, 0.5]
            rows.append(
                [frame, frame * 1.0, obs, tgt, true[0] + dx, *true[1:], *true, 0.1, m, c, v]
            )
    return rows


def hand_comm_rows() -> list[list[Any]]:
    return [
        [sec, agent, topic, *vals]
        for sec in range(3)
        for agent, topics in HAND_COMM.items()
        for topic, vals in topics.items()
    ]


def hand_frame_rows() -> list[list[Any]]:
    # latency 1..6 ms; rejected cumulative (agent 0 ends at 1, agent 1 at 2); stale mean 0.5
    rejected = {0: [0, 1, 1], 1: [0, 0, 2]}
    stale = {0: [0, 1, 0], 1: [0, 0, 2]}
    return [[f, a, 1.0 + 3 * a + f, rejected[a][f], stale[a][f]] for a in (0, 1) for f in range(3)]


def write_run(
    run_dir: Path,
    *,
    matcher: str = "simple@0.9",
    wall_s: float | None = 1.5,
    finished: bool = True,
    estimates: list[list[Any]] | None = None,
    comm: list[list[Any]] | None = None,
    frames: list[list[Any]] | None = None,
    drones: int = 2,
) -> Path:
    """Write a synthetic run directory (1 Hz, by default the hand-made 2-drone, 3 s case)."""
    run_dir.mkdir(parents=True, exist_ok=True)
    run = {
        "scenario": "hand-2", "drones": drones, "frames": 3, "matcher": matcher, "pgo": True,
        "seed": 7, "mode": "lockstep", "rate_hz": 1.0, "duration_s": 3.0, "wall_s": wall_s,
        "finished": finished,
        "overhead_model": {"per_message_bytes": 8, "description": "zenoh header estimate"},
        "network": "loopback", "started_at": "2025-01-01T00:00:00+00:00",
    }  # fmt: skip
    (run_dir / "run.json").write_text(json.dumps(run), encoding="utf-8")
    _write_csv(run_dir / "estimates.csv", EST_HEADER, estimates or hand_estimate_rows())
    _write_csv(run_dir / "comm.csv", COMM_HEADER, hand_comm_rows() if comm is None else comm)
    _write_csv(
        run_dir / "frames.csv", FRAMES_HEADER, hand_frame_rows() if frames is None else frames
    )
    (run_dir / "scenario.yaml").write_text("name: hand-2\n", encoding="utf-8")
    return run_dir


@pytest.fixture
def run_dir(tmp_path: Path) -> Path:
    return write_run(tmp_path / "run")


def test_rpe_exact_overall_and_per_drone(run_dir: Path) -> None:
    m = build_report(run_dir).document
    assert m["frames"] == 3
    assert m["rpe_rmse_m"] == pytest.approx(math.sqrt((3 * 4.0 + 2 * 1.0) / 6))
    assert m["rpe_rmse_m_per_drone"] == pytest.approx({"0": 2.0, "1": math.sqrt(2.0 / 3.0)})


def test_match_scores_hand_made(run_dir: Path) -> None:
    match = build_report(run_dir).document["match"]
    # tp: (0,1)f0, (1,0)f0, (1,0)f2; fp: (0,1)f1; fn: (0,1)f1, (0,1)f2
    assert (match["tp"], match["fp"], match["fn"]) == (3, 1, 2)
    assert match["precision"] == pytest.approx(0.75)
    assert match["recall"] == pytest.approx(0.6)
    assert match["f1"] == pytest.approx(2 * 0.75 * 0.6 / 1.35)


def test_match_is_null_for_matcher_none(tmp_path: Path) -> None:
    assert build_report(write_run(tmp_path / "r", matcher="none")).document["match"] is None


def test_comm_rates_hand_made(run_dir: Path) -> None:
    comm = build_report(run_dir).document["comm"]
    a0, a1 = comm["per_agent"]["0"], comm["per_agent"]["1"]
    assert a0["tx_bytes_per_s"] == pytest.approx(300.0)  # (3*100 + 3*200) / 3 s
    assert a0["rx_bytes_per_s"] == pytest.approx(150.0)
    assert a0["tx_msgs_per_s"] == pytest.approx(2.0)
    assert a1["tx_bytes_per_s"] == pytest.approx(150.0)
    assert a1["rx_bytes_per_s"] == pytest.approx(300.0)
    assert a0["by_topic"]["pvo"]["tx_bytes_per_s"] == pytest.approx(100.0)
    assert a1["by_topic"]["poses"]["rx_bytes_per_s"] == pytest.approx(200.0)
    assert set(a0["by_topic"]) == {"pvo", "poses", "state"}  # the sim feed is not swarm load
    assert comm["mean_tx_bytes_per_s"] == pytest.approx(225.0)
    assert comm["mean_rx_bytes_per_s"] == pytest.approx(225.0)
    assert comm["sim_feed"]["mean_rx_bytes_per_s"] == pytest.approx(1000.0)
    assert comm["overhead_model"]["per_message_bytes"] == 8


def test_latency_stale_wall(run_dir: Path) -> None:
    m = build_report(run_dir).document
    lat = np.arange(1.0, 7.0)
    assert m["latency_ms"]["p50"] == pytest.approx(3.5)
    assert m["latency_ms"]["p99"] == pytest.approx(float(np.percentile(lat, 99)))
    assert m["latency_ms"]["max"] == pytest.approx(6.0)
    assert m["stale_mean"] == pytest.approx(0.5)
    assert m["rejected_total"] == 3
    assert m["wall_s"] == pytest.approx(1.5)
    assert m["realtime_factor"] == pytest.approx(2.0)  # 3 s simulated in 1.5 s
    assert m["finished"] is True


def test_realtime_factor_null_without_wall(tmp_path: Path) -> None:
    m = build_report(write_run(tmp_path / "r", wall_s=None, finished=False)).document
    assert m["wall_s"] is None and m["realtime_factor"] is None and m["finished"] is False


def test_write_report_is_atomic_valid_json(run_dir: Path) -> None:
    report = write_report(run_dir)
    assert report.metrics_path == run_dir / "metrics.json"

    def no_nan(token: str) -> None:
        raise AssertionError(f"metrics.json holds {token}")

    on_disk = json.loads(report.metrics_path.read_text(), parse_constant=no_nan)
    assert on_disk == report.document
    assert not [p for p in run_dir.rglob("*") if p.name.endswith(".tmp")]
    for key in ("scenario", "drones", "frames", "matcher", "pgo", "seed", "mode", "rpe_rmse_m",
                "rpe_rmse_m_per_drone", "match", "comm", "latency_ms", "wall_s",
                "realtime_factor", "finished", "stale_mean"):  # fmt: skip
        assert key in on_disk


def test_plots_are_non_empty_pngs(run_dir: Path) -> None:
    report = write_report(run_dir)
    names = {p.name for p in report.plots}
    assert names == {"trajectories.png", "rpe.png", "comm.png", "rpe_pairs.png"}
    for p in report.plots:
        assert p.parent == (run_dir if p.stem != "rpe_pairs" else run_dir / "plots")
        data = p.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 1000


def test_missing_run_json_names_the_file(run_dir: Path) -> None:
    (run_dir / "run.json").unlink()
    with pytest.raises(ReportError, match=r"run\.json"):
        write_report(run_dir)


def test_unreadable_run_json_and_missing_key(run_dir: Path) -> None:
    (run_dir / "run.json").write_text("{not json", encoding="utf-8")
    with pytest.raises(ReportError, match=r"run\.json is unreadable"):
        build_report(run_dir)
    (run_dir / "run.json").write_text(json.dumps({"scenario": "x"}), encoding="utf-8")
    with pytest.raises(ReportError, match="drones"):
        build_report(run_dir)


def test_missing_estimates_names_the_file(run_dir: Path) -> None:
    (run_dir / "estimates.csv").unlink()
    with pytest.raises(ReportError, match=r"estimates\.csv"):
        build_report(run_dir)


def test_estimates_missing_column_is_an_error(run_dir: Path) -> None:
    _write_csv(run_dir / "estimates.csv", ["frame", "observer"], [[0, 0]])
    with pytest.raises(ReportError, match="missing columns"):
        build_report(run_dir)


def test_truncated_last_lines_are_dropped(run_dir: Path) -> None:
    before = build_report(run_dir).document
    with (run_dir / "estimates.csv").open("a", encoding="utf-8") as f:
        f.write("3,3.0,0,1,9.0,9.0")  # crashed mid-row: no newline, fields missing
    with (run_dir / "frames.csv").open("a", encoding="utf-8") as f:
        f.write("3,0,12")
    with (run_dir / "comm.csv").open("a", encoding="utf-8") as f:
        f.write("3,0,pvo,10")
    assert build_report(run_dir).document == before


def test_cut_number_in_last_line_is_dropped(run_dir: Path) -> None:
    before = build_report(run_dir).document
    with (run_dir / "estimates.csv").open("a", encoding="utf-8") as f:
        f.write("3,3.0,0,1,1.0,1.0,1.0,1.0,1.0,1.0,0.1,1,1,")  # all fields, last one empty
    assert build_report(run_dir).document == before


def test_malformed_middle_row_is_dropped(run_dir: Path) -> None:
    rows = hand_estimate_rows()
    bad = [*rows[:2], ["x"] * len(EST_HEADER), rows[0][:5], *rows[2:]]
    m = build_report(write_run(run_dir, estimates=bad)).document
    assert m["rpe_rmse_m"] == pytest.approx(math.sqrt(14.0 / 6))


def test_partial_run_without_comm_and_frames(run_dir: Path) -> None:
    (run_dir / "comm.csv").unlink()
    (run_dir / "frames.csv").unlink()
    report = write_report(run_dir)
    m = report.document
    assert m["comm"]["per_agent"] == {} and m["comm"]["mean_tx_bytes_per_s"] is None
    assert m["latency_ms"] == {"p50": None, "p99": None, "max": None}
    assert m["stale_mean"] is None
    assert len(report.plots) == 4


def test_header_only_estimates_is_a_well_formed_report(tmp_path: Path) -> None:
    run_dir = write_run(tmp_path / "r", comm=[], frames=[])
    _write_csv(run_dir / "estimates.csv", EST_HEADER, [])
    report = write_report(run_dir)
    m = report.document
    assert m["frames"] == 0 and m["rpe_rmse_m"] is None and m["rpe_rmse_m_per_drone"] == {}
    assert m["match"] == {"precision": None, "recall": None, "f1": None, "tp": 0, "fp": 0, "fn": 0}
    assert m["comm"]["mean_tx_bytes_per_s"] is None
    assert all(p.stat().st_size > 0 for p in report.plots)


def test_format_summary_mentions_the_key_figures(run_dir: Path) -> None:
    text = format_summary(build_report(run_dir))
    assert "hand-2" in text and "simple@0.9" in text
    assert "1.528 m" in text  # RPE RMSE
    assert "F1 0.667" in text
    assert "tx 225 B/s" in text
    assert "p50 3.5 ms" in text
    assert "1.5 s" in text
    none_text = format_summary(build_report(write_run(run_dir, matcher="none", wall_s=None)))
    assert "matcher none" in none_text and "n/a" in none_text


def test_large_estimates_load_fast(tmp_path: Path) -> None:
    """16 drones x 260 frames x 15 targets = 62,400 rows load in well under a second."""
    rng = np.random.default_rng(0)
    n = 16 * 260 * 15
    cols = np.column_stack(
        [np.repeat(np.arange(260), 240), np.repeat(np.arange(260), 240) * 0.1,
         np.tile(np.repeat(np.arange(16), 15), 260), rng.integers(0, 16, n),
         rng.normal(size=(n, 7)), rng.integers(0, 2, (n, 3))]
    )  # fmt: skip
    path = tmp_path / "estimates.csv"
    np.savetxt(path, cols, delimiter=",", header=",".join(EST_HEADER), comments="", fmt="%.6g")
    start = time.perf_counter()
    table = read_table(path, ESTIMATE_COLUMNS)
    elapsed = time.perf_counter() - start
    assert table["frame"].shape == (n,)
    assert elapsed < 1.0, f"loading {n} rows took {elapsed:.2f} s"


@pytest.mark.parametrize("with_skipped", [True, False], ids=["now", "older-recorder"])
def test_reliability_reads_the_columns_the_recorder_wrote(
    tmp_path: Path, with_skipped: bool
) -> None:
    """frames.csv of an older recorder has no pgo_skipped column: the other reliability
    columns are still read."""
    extra = ["dropped", "late", "deadline_misses"] + (["pgo_skipped"] if with_skipped else [])
    rows = [[*r, 0, 1, 2 * r[1]] + ([r[0]] if with_skipped else []) for r in hand_frame_rows()]
    run_dir = write_run(tmp_path / "r")
    _write_csv(run_dir / "frames.csv", FRAMES_HEADER + extra, rows)
    per_agent = build_report(run_dir).document["reliability"]["per_agent"]
    assert per_agent["1"]["deadline_misses"] == 2 and per_agent["0"]["late"] == 1
    assert ("pgo_skipped" in per_agent["1"]) == with_skipped
    if with_skipped:
        assert per_agent["1"]["pgo_skipped"] == 2


def test_cpu_per_agent_frame_percentiles_over_the_measured_frames(tmp_path: Path) -> None:
    """frames.csv ``cpu_ms``: p50 and p99 over the agent-frames that measured it (0, an
    agent's first frame over the network, is left out)."""
    cpu = {0: [0.0, 2.0, 4.0], 1: [0.0, 6.0, 100.0]}
    rows = [[*r, cpu[r[1]][r[0]]] for r in hand_frame_rows()]
    run_dir = write_run(tmp_path / "r")
    _write_csv(run_dir / "frames.csv", [*FRAMES_HEADER, "cpu_ms"], rows)
    m = build_report(run_dir).document
    measured = [2.0, 4.0, 6.0, 100.0]
    assert m["cpu_ms_per_agent_frame"] == {
        "p50": pytest.approx(5.0),
        "p99": pytest.approx(float(np.percentile(measured, 99))),
    }
    assert m["latency_ms"]["p50"] == pytest.approx(3.5)  # the other frame metrics as before


@pytest.mark.parametrize("cpu", [None, 0.0], ids=["no-column", "all-zero"])
def test_cpu_per_agent_frame_is_null_for_runs_that_did_not_measure_it(
    tmp_path: Path, cpu: float | None
) -> None:
    """An older recorder wrote no ``cpu_ms``; older agents' telemetry decodes as 0."""
    run_dir = write_run(tmp_path / "r")
    if cpu is not None:
        rows = [[*r, cpu] for r in hand_frame_rows()]
        _write_csv(run_dir / "frames.csv", [*FRAMES_HEADER, "cpu_ms"], rows)
    m = write_report(run_dir).document
    assert "cpu_ms_per_agent_frame" in m and m["cpu_ms_per_agent_frame"] is None
