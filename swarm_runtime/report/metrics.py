"""The metrics of a run (:class:`RunMetrics`, the metrics.json document) from its tables.

Rates are totals divided by the simulated time the estimates cover, ``frames / rate_hz``
[s], where ``frames`` is the number of distinct frames in ``estimates.csv``. Comm load is
the inter-agent topics (``pvo``, ``poses``, ``state``) only; the simulator feed
(``sensors``) is reported apart under ``comm.sim_feed``. Other topics are ignored.
Undefined values (no rows, no wall time) are null.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from estimator.metrics import grouped_rmse, match_scores, relative_position_errors, rmse
from swarm_runtime.report.tables import RunData, RunInfo, Table
from swarm_runtime.wire import TelemetryMsg
from swarm_runtime.wire.fields import counters
from swarm_runtime.wire.keys import LOAD_TOPICS, Topic

_RATE_KEYS = ("tx_bytes", "rx_bytes", "tx_msgs", "rx_msgs")
LOAD = tuple(str(t) for t in LOAD_TOPICS)


class _Doc(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Rates(_Doc):
    """Per-second rates over the covered time [B/s, messages/s]."""

    tx_bytes_per_s: float | None
    rx_bytes_per_s: float | None
    tx_msgs_per_s: float | None
    rx_msgs_per_s: float | None


class AgentComm(Rates):
    """One agent's load on the inter-agent topics, in all and per topic."""

    by_topic: dict[str, Rates]


class SimFeed(_Doc):
    mean_rx_bytes_per_s: float | None  # [B/s] the simulator feed, per agent


class CommMetrics(_Doc):
    """The communication load: per agent, its means over agents, the byte model used."""

    per_agent: dict[str, AgentComm]
    mean_tx_bytes_per_s: float | None
    mean_rx_bytes_per_s: float | None
    overhead_model: dict[str, Any] | None
    sim_feed: SimFeed


class MatchMetrics(_Doc):
    """Detection-to-neighbour matches against the truth (precision, recall, F1 in [0, 1])."""

    precision: float | None
    recall: float | None
    f1: float | None
    tp: int
    fp: int
    fn: int


class Latency(_Doc):
    """Compute time of an agent-frame [ms]."""

    p50: float | None
    p99: float | None
    max: float | None


class CpuTime(_Doc):
    """CPU time of an agent-frame [ms], over the agent-frames that measured it: the
    agent process's (networked) or its core's thread's (offline) since its previous
    telemetry."""

    p50: float
    p99: float


class Reliability(_Doc):
    """Per agent: restarts, swarm messages sent and delivered, and each telemetry counter
    under its metrics key (cumulative: the last value; levels: frames above 0), frames,
    and the age at use of the neighbours' messages [ms]: ``age_p50_ms``, ``age_p99_ms``
    (odometry increments and front ends together), ``pvo_age_*`` and ``share_age_*``."""

    per_agent: dict[str, dict[str, int]]


class Outcome(_Doc):
    """How the run ended: the exit status of swarm run and its reason."""

    code: int
    reason: str


class RunMetrics(_Doc):
    """The metrics.json document of one run.

    frames: distinct frames with an estimate; frames_finished: frames every agent that
    should have (all but the crashed and the not yet joined) reported (null for older
    runs).
    """

    scenario: str
    drones: int
    frames: int
    frames_planned: int | None
    matcher: str
    pgo: bool
    seed: int
    mode: str
    finished: bool
    rpe_rmse_m: float | None  # [m]
    rpe_rmse_m_per_drone: dict[str, float | None]  # observer -> [m]
    match: MatchMetrics | None
    comm: CommMetrics
    latency_ms: Latency
    cpu_ms_per_agent_frame: CpuTime | None = None  # null: not measured (older runs)
    stale_mean: float | None  # mean stale neighbours per agent-frame
    rejected_total: int | None
    reliability: Reliability
    wall_s: float | None  # [s]
    realtime_factor: float | None  # simulated over wall time
    frames_finished: int | None = None
    outcome: Outcome | None = None
    dataset: dict[str, Any] | None = None  # a replayed import: its source, kept, synthesized


def estimate_errors(est: Table) -> np.ndarray:
    """(rows,) RPE of each estimates.csv row [m]."""
    xyz = ("_x", "_y", "_z")
    e = np.stack([est["est" + s] for s in xyz], axis=1)
    t = np.stack([est["true" + s] for s in xyz], axis=1)
    return relative_position_errors(e, t)


def _rpe_metrics(est: Table) -> dict[str, Any]:
    errors = estimate_errors(est)
    ids, per = grouped_rmse(errors, est["observer"].astype(np.int64))
    return {
        "rpe_rmse_m": rmse(errors),
        "rpe_rmse_m_per_drone": {str(int(i)): float(v) for i, v in zip(ids, per, strict=True)},
    }


def _match_metrics(info: RunInfo, est: Table) -> dict[str, Any] | None:
    if info.matcher == "none":
        return None
    s = match_scores(est["matched"] != 0, est["correct"] != 0, est["visible"] != 0)
    return {
        "precision": s.precision,
        "recall": s.recall,
        "f1": s.f1,
        "tp": s.tp,
        "fp": s.fp,
        "fn": s.fn,
    }


def _rates(comm: Table, mask: np.ndarray, covered_s: float) -> dict[str, float]:
    """Per-second rates of the comm rows selected by mask, over covered_s [s]."""
    return {
        f"{k}_per_s": float(comm[k][mask].sum()) / covered_s if covered_s > 0 else math.nan
        for k in _RATE_KEYS
    }


def _comm_metrics(info: RunInfo, comm: Table | None, covered_s: float) -> dict[str, Any]:
    out: dict[str, Any] = {"per_agent": {}, "mean_tx_bytes_per_s": None}
    out |= {"mean_rx_bytes_per_s": None, "overhead_model": info.overhead_model}
    out["sim_feed"] = {"mean_rx_bytes_per_s": None}
    if comm is None:
        return out
    agent = comm["agent"].astype(np.int64)
    swarm = np.isin(comm["topic"], LOAD)
    feed = comm["topic"] == Topic.SENSORS
    agents = sorted(set(range(info.drones)) | {int(a) for a in agent})
    per_agent: dict[str, Any] = {}
    for a in agents:
        mine = agent == a
        rates: dict[str, Any] = _rates(comm, mine & swarm, covered_s)
        rates["by_topic"] = {t: _rates(comm, mine & (comm["topic"] == t), covered_s) for t in LOAD}
        per_agent[str(a)] = rates
    feed_rx = [_rates(comm, (agent == a) & feed, covered_s)["rx_bytes_per_s"] for a in agents]
    out["per_agent"] = per_agent
    out["mean_tx_bytes_per_s"] = _mean([r["tx_bytes_per_s"] for r in per_agent.values()])
    out["mean_rx_bytes_per_s"] = _mean([r["rx_bytes_per_s"] for r in per_agent.values()])
    out["sim_feed"] = {"mean_rx_bytes_per_s": _mean(feed_rx)}
    return out


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else math.nan


def _frame_metrics(frames: Table | None) -> dict[str, Any]:
    latency = np.zeros(0) if frames is None else frames["latency_ms"]
    latency = latency[np.isfinite(latency)]
    lat: dict[str, float | None] = {"p50": None, "p99": None, "max": None}
    if latency.size:
        p50, p99 = np.percentile(latency, [50.0, 99.0])
        lat = {"p50": float(p50), "p99": float(p99), "max": float(latency.max())}
    out: dict[str, Any] = {
        "latency_ms": lat,
        "cpu_ms_per_agent_frame": _cpu_metrics(frames),
        "stale_mean": None,
        "rejected_total": None,
    }
    if frames is None or frames["frame"].size == 0:
        return out
    agents = frames["agent"].astype(np.int64)
    if "stale" in frames:
        out["stale_mean"] = float(frames["stale"].mean())
    if "rejected" in frames:
        rejected = frames["rejected"]
        out["rejected_total"] = sum(int(rejected[agents == a].max()) for a in np.unique(agents))
    return out


def _cpu_metrics(frames: Table | None) -> dict[str, float] | None:
    """p50 and p99 of frames.csv ``cpu_ms`` over the agent-frames that measured it (0: not
    measured); None without any (no column: older recorders)."""
    cpu = np.zeros(0) if frames is None else frames.get("cpu_ms", np.zeros(0))
    cpu = cpu[np.isfinite(cpu) & (cpu > 0.0)]
    if not cpu.size:
        return None
    p50, p99 = np.percentile(cpu, [50.0, 99.0])
    return {"p50": float(p50), "p99": float(p99)}


def _reliability(
    info: RunInfo, comm: Table | None, frames: Table | None, ages: Table | None = None
) -> dict[str, Any]:
    """Per agent: swarm messages sent / delivered, each telemetry counter (dropped by
    injected faults, rejected as malformed, arrived late, ...), restarts, frames, ages
    at use."""
    out: dict[str, Any] = {}
    for a in range(info.drones):
        row: dict[str, Any] = {"restarts": int(info.restarts.get(str(a), 0))}
        if comm is not None:
            sel = (comm["agent"].astype(np.int64) == a) & np.isin(comm["topic"], LOAD)
            row["sent"] = int(comm["tx_msgs"][sel].sum())
            row["delivered"] = int(comm["rx_msgs"][sel].sum())
        if frames is not None:
            mine = frames["agent"].astype(np.int64) == a
            row |= _counters(frames, mine)
            row["frames"] = int(np.count_nonzero(mine))
        if ages is not None:
            row |= _ages(ages, a)
        out[str(a)] = row
    return {"per_agent": out}


def _ages(ages: Table, agent: int) -> dict[str, int]:
    """Agent ``agent``'s p50 and p99 age at use [ms] of its neighbours' messages (rows of
    ages.csv: messages by topic and age), all of them and by topic."""
    mine = ages["agent"].astype(np.int64) == agent
    out: dict[str, int] = {}
    for prefix, topics in (
        ("age", ("pvo", "poses")),
        ("pvo_age", ("pvo",)),
        ("share_age", ("poses",)),
    ):
        sel = mine & np.isin(ages["topic"], topics)
        if not sel.any():
            continue
        order = np.argsort(ages["age_ms"][sel], kind="stable")
        age, count = ages["age_ms"][sel][order], ages["count"][sel][order]
        cum = np.cumsum(count) / count.sum()
        for q in (50, 99):
            out[f"{prefix}_p{q}_ms"] = int(age[np.searchsorted(cum, q / 100 - 1e-12)])
    return out


def _counters(frames: Table, mine: np.ndarray) -> dict[str, int]:
    """One agent's telemetry counters (rows ``mine`` of frames.csv) by metrics key, from
    their declarations: the cumulative ones first (their largest value), then the levels
    (frames above 0)."""
    specs = sorted(counters(TelemetryMsg).values(), key=lambda s: s.level)
    out: dict[str, int] = {}
    for spec in specs:
        col = frames.get(str(spec.column))
        if col is None or spec.metric is None:
            continue
        if spec.level:
            out[spec.metric] = int(np.count_nonzero(col[mine] > 0))
        else:
            out[spec.metric] = int(col[mine].max()) if mine.any() else 0
    return out


def compute_metrics(data: RunData) -> RunMetrics:
    """The metrics of a loaded run (null where undefined)."""
    info, est = data.info, data.estimates
    n_frames = int(np.unique(est["frame"]).size)
    covered_s = n_frames / info.rate_hz
    wall = info.wall_s
    doc: dict[str, Any] = {
        "scenario": info.scenario,
        "drones": info.drones,
        "frames": n_frames,
        "frames_planned": info.frames,
        "matcher": info.matcher,
        "pgo": info.pgo,
        "seed": info.seed,
        "mode": info.mode,
        "finished": info.finished,
        **_rpe_metrics(est),
        "match": _match_metrics(info, est),
        "comm": _comm_metrics(info, data.comm, covered_s),
        **_frame_metrics(data.frames),
        "reliability": _reliability(info, data.comm, data.frames, data.ages),
        "wall_s": wall,
        "realtime_factor": covered_s / wall if wall is not None and wall > 0 else None,
        "frames_finished": info.frames_finished,
        "outcome": info.outcome,
        "dataset": info.dataset,
    }
    return RunMetrics.model_validate(to_json_safe(doc))


def to_json_safe(obj: Any) -> Any:
    """Copy of obj with non-finite floats as None and numpy scalars as Python numbers."""
    if isinstance(obj, dict):
        return {str(k): to_json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_json_safe(v) for v in obj]
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
