"""Run directory writer: run.json, scenario.yaml and CSV files, written incrementally.

The recorder joins each agent's telemetry with the frame's ground truth (which only the
simulator and the recorder ever see) and appends rows as frames complete, so a crashed run
leaves readable files. ``run.json`` is rewritten atomically at start and at the end.
Columns are documented in docs/architecture.md; frames.csv has one column per telemetry
counter (the ``column`` of its declaration in :class:`~swarm_runtime.wire.TelemetryMsg`).
:mod:`swarm_runtime.report` reads them.
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import os
from collections import defaultdict
from pathlib import Path
from typing import IO, Any

import numpy as np

from estimator.geometry import so3_exp
from swarm_runtime.faults.membership import expected_agents
from swarm_runtime.net.metering import OVERHEAD_MODEL
from swarm_runtime.scenario import Scenario, dump_scenario
from swarm_runtime.wire import TelemetryMsg, TruthMsg
from swarm_runtime.wire.fields import counters
from swarm_runtime.wire.messages import estimated

ESTIMATE_COLUMNS = [
    "frame",
    "time_s",
    "observer",
    "target",
    "est_x",
    "est_y",
    "est_z",
    "true_x",
    "true_y",
    "true_z",
    "var_m2",
    "matched",
    "correct",
    "visible",
]
COMM_COLUMNS = ["second", "agent", "topic", "tx_bytes", "tx_msgs", "rx_bytes", "rx_msgs"]
COUNTERS = tuple(counters(TelemetryMsg).items())  # name -> declaration (with its column)
FRAME_COLUMNS = ["frame", "agent", "latency_ms", *(str(spec.column) for _, spec in COUNTERS)]
AGE_COLUMNS = ["agent", "topic", "age_ms", "count"]
AGE_FIELDS = (("pvo", "pvo_age_ms"), ("poses", "share_age_ms"))  # topic, telemetry field


def write_json_atomic(path: Path, data: Any) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _cell(value: Any) -> Any:
    """A frames.csv cell of a telemetry column: a counter as it is, a measurement (the
    frame's ``cpu_ms``) to 1 us."""
    return f"{value:.3f}" if isinstance(value, float) else value


def true_relative(poses_w: np.ndarray) -> np.ndarray:
    """(N, 6) [rotvec, p; W] -> (N, N, 3) t_i_j [m; i's body frame]."""
    R = so3_exp(poses_w[:, :3])
    p = poses_w[:, 3:]
    d = p[None, :, :] - p[:, None, :]
    return np.einsum("iab,ija->ijb", R, d)


class Recorder:
    """Writes one run directory; feed it truth and telemetry in any order."""

    def __init__(self, run_dir: Path, scenario: Scenario, pgo: bool, network: str) -> None:
        self.run_dir = run_dir
        self.scenario = scenario
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "scenario.yaml").write_text(dump_scenario(scenario), encoding="utf-8")
        self.info: dict[str, Any] = {
            "scenario": scenario.name,
            "drones": scenario.n_drones,
            "frames": scenario.n_frames,
            "matcher": str(scenario.matcher),
            "pgo": pgo,
            "seed": scenario.seed,
            "mode": scenario.mode,
            "rate_hz": scenario.rate_hz,
            "duration_s": scenario.duration_s,
            "wall_s": None,
            "finished": False,
            "overhead_model": OVERHEAD_MODEL,
            "network": network,
            "started_at": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        }
        write_json_atomic(run_dir / "run.json", self.info)
        self._files: list[IO[str]] = []
        self._est = self._open("estimates.csv", ESTIMATE_COLUMNS)
        self._comm = self._open("comm.csv", COMM_COLUMNS)
        self._frames = self._open("frames.csv", FRAME_COLUMNS)
        self._truth: dict[int, tuple[np.ndarray, tuple[np.ndarray, ...]]] = {}
        self._pending: dict[int, list[TelemetryMsg]] = defaultdict(list)
        self._comm_acc: dict[tuple[int, int, str], list[int]] = defaultdict(lambda: [0, 0, 0, 0])
        self._flushed_second = -1
        self.frames_done: dict[int, int] = defaultdict(int)  # frame -> agents recorded
        self._seen: set[tuple[int, int]] = set()  # (frame, drone) of every telemetry taken
        self._by_frame: dict[int, set[int]] = {}  # frame -> drones that reported it
        self._expected = expected_agents(scenario)  # frame -> drones that should
        self._finished: set[int] = set()  # frames every expected drone reported
        self.duplicates = 0  # telemetry of a (frame, drone) already recorded
        self._ages: dict[tuple[int, str, int], int] = defaultdict(int)  # -> messages
        self.last_frames: dict[int, int] = {}  # drone -> the newest frame it reported
        self.last_rpe: float = float("nan")
        self._sq_err = 0.0
        self._n_err = 0

    def _open(self, name: str, columns: list[str]) -> Any:
        f = (self.run_dir / name).open("w", newline="", encoding="utf-8")
        self._files.append(f)
        w = csv.writer(f)
        w.writerow(columns)
        return w

    @property
    def rpe_so_far(self) -> float:
        """RMSE of every relative position recorded so far [m]."""
        return float(np.sqrt(self._sq_err / self._n_err)) if self._n_err else float("nan")

    def on_truth(self, msg: TruthMsg) -> None:
        self._truth[msg.frame] = (true_relative(msg.poses_w), msg.labels)
        for tel in self._pending.pop(msg.frame, []):
            self._write(tel)

    def finished_frames(self) -> int:
        """How many frames every agent that should report them has reported (all drones
        but those crashed or not joined yet, :func:`expected_agents`)."""
        return len(self._finished)

    def unfinished(self, upto: int | None = None) -> dict[int, list[int]]:
        """drone -> the frames (before ``upto``, default all) it should have reported and
        did not."""
        out: dict[int, list[int]] = {}
        for f, due in enumerate(self._expected[:upto]):
            for d in due - self._by_frame.get(f, set()):
                out.setdefault(d, []).append(f)
        return out

    def on_telemetry(self, msg: TelemetryMsg) -> None:
        """Record one agent's frame (once: a repeated (frame, drone) is ignored)."""
        if (msg.frame, msg.drone) in self._seen:
            self.duplicates += 1
            return
        self._seen.add((msg.frame, msg.drone))
        done = self._by_frame.setdefault(msg.frame, set())
        done.add(msg.drone)
        if msg.frame < len(self._expected) and self._expected[msg.frame] <= done:
            self._finished.add(msg.frame)
        self.last_frames[msg.drone] = max(msg.frame, self.last_frames.get(msg.drone, -1))
        for topic, name in AGE_FIELDS:
            for age in getattr(msg, name):
                if age >= 0:
                    self._ages[(msg.drone, topic, int(age))] += 1
        if msg.frame in self._truth:
            self._write(msg)
        else:
            self._pending[msg.frame].append(msg)

    def _write(self, tel: TelemetryMsg) -> None:
        n = self.scenario.n_drones
        rel, labels = self._truth[tel.frame]
        i = tel.drone
        if tel.t_est.shape[0] != n or i >= n:
            return
        lab = labels[i] if i < len(labels) else np.zeros(0, dtype=np.int64)
        time_s = tel.frame * self.scenario.dt_s
        sq = 0.0
        tracked = estimated(tel)  # not the observer, nor drones outside its neighbourhood
        for j in map(int, np.flatnonzero(tracked)):
            a = int(tel.assignment[j])
            matched = a >= 0
            correct = matched and a < lab.size and int(lab[a]) == j
            visible = bool(np.any(lab == j))
            est, true = tel.t_est[j], rel[i, j]
            sq += float(np.sum((est - true) ** 2))
            self._est.writerow(
                [
                    tel.frame,
                    f"{time_s:.3f}",
                    i,
                    j,
                    *(f"{x:.4f}" for x in est),
                    *(f"{x:.4f}" for x in true),
                    f"{tel.var[j]:.5g}",
                    int(matched),
                    int(correct),
                    int(visible),
                ]
            )
        self._sq_err += sq
        self._n_err += int(tracked.sum())
        self._frames.writerow(
            [
                tel.frame,
                i,
                f"{tel.latency_ms:.3f}",
                *(_cell(getattr(tel, name)) for name, _ in COUNTERS),
            ]
        )
        second = int(tel.frame // self.scenario.rate_hz)
        for topic, counts in tel.comm.items():
            acc = self._comm_acc[(second, i, topic)]
            for k in range(4):
                acc[k] += int(counts[k])
        self.frames_done[tel.frame] += 1
        self._flush_comm(second - 2)

    def _flush_comm(self, upto_second: int) -> None:
        """Write comm rows of every second <= upto_second (late telemetry lands later)."""
        if upto_second <= self._flushed_second:
            return
        for key in sorted(k for k in self._comm_acc if k[0] <= upto_second):
            tx_b, tx_n, rx_b, rx_n = self._comm_acc.pop(key)
            self._comm.writerow([key[0], key[1], key[2], tx_b, tx_n, rx_b, rx_n])
        self._flushed_second = upto_second
        for f in self._files:
            f.flush()

    def close(self, wall_s: float, finished: bool, extra: dict[str, Any] | None = None) -> None:
        """Flush everything and finalize run.json."""
        self._flush_comm(10**9)
        ages = self._open("ages.csv", AGE_COLUMNS)
        for (agent, topic, age), count in sorted(self._ages.items()):
            ages.writerow([agent, topic, age, count])
        for f in self._files:
            f.close()
        self.info.update({"wall_s": round(wall_s, 3), "finished": finished})
        if extra:
            self.info.update(extra)
        write_json_atomic(self.run_dir / "run.json", self.info)
