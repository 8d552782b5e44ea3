"""Run report: metrics.json and plots from a run directory written by the recorder.

Inputs (in ``run_dir``): ``run.json`` and ``estimates.csv`` (required), ``comm.csv`` and
``frames.csv`` (optional: their metrics become null and a warning is logged). A partial
run (crashed, ``finished: false``) is normal: a last CSV line without its newline is taken
as cut off mid-write and dropped, and so is any row with the wrong number of fields or a
field that is not a number; each drop is logged.

Rates are totals divided by the simulated time the estimates cover, ``frames / rate_hz``
[s], where ``frames`` is the number of distinct frames in ``estimates.csv``. Comm load is
the swarm topics (``pvo``, ``poses``) only; the simulator feed (``sensors``) is reported
apart under ``comm.sim_feed``. Other topics are ignored.

Plots are drawn on ``matplotlib.figure.Figure`` objects, never through pyplot, so no GUI
backend and no global matplotlib state is touched (PNG output goes through Agg).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from estimator.metrics import grouped_rmse, match_scores, relative_position_errors, rmse
from swarm_runtime.errors import ReportError

logger = logging.getLogger(__name__)

SWARM_TOPICS = ("pvo", "poses", "state")
SIM_FEED_TOPIC = "sensors"
ESTIMATE_COLUMNS = (
    "frame", "time_s", "observer", "target", "est_x", "est_y", "est_z",
    "true_x", "true_y", "true_z", "matched", "correct", "visible",
)  # fmt: skip
COMM_COLUMNS = ("second", "agent", "tx_bytes", "tx_msgs", "rx_bytes", "rx_msgs")
FRAME_COLUMNS = ("frame", "agent", "latency_ms", "rejected", "stale")
RELIABILITY_COLUMNS = ("dropped", "late", "deadline_misses", "pgo_skipped")  # optional
_RATE_KEYS = ("tx_bytes", "rx_bytes", "tx_msgs", "rx_msgs")

Table = dict[str, np.ndarray]


class RunInfo(BaseModel):
    """The part of ``run.json`` the report reads; other keys are ignored."""

    model_config = ConfigDict(extra="ignore", frozen=True)

    scenario: str
    drones: int = Field(ge=0)
    matcher: str
    pgo: bool
    seed: int
    mode: str
    rate_hz: float = Field(gt=0.0)  # [Hz]
    frames: int | None = None  # planned
    restarts: dict[str, int] = Field(default_factory=dict)  # agent id -> restarts
    wall_s: float | None = None  # [s] wall-clock duration, null if unknown
    finished: bool = False
    overhead_model: dict[str, Any] | None = None


@dataclass(frozen=True)
class RunData:
    """A run directory, loaded. Tables map column name -> (rows,) array."""

    run_dir: Path
    info: RunInfo
    estimates: Table
    comm: Table | None
    frames: Table | None


@dataclass(frozen=True)
class RunReport:
    """Metrics of one run (the metrics.json document) and where they were written.

    metrics_path is None and plots empty until :func:`write_report` has written them.
    """

    run_dir: Path
    metrics: dict[str, Any]
    metrics_path: Path | None = None
    plots: tuple[Path, ...] = field(default_factory=tuple)


# --------------------------------------------------------------------------- loading


def _read_run_info(run_dir: Path) -> RunInfo:
    path = run_dir / "run.json"
    if not path.is_file():
        raise ReportError(
            f"{path}: run.json not found; is {run_dir} a run directory written by "
            "`swarm run`? Pass the run's --out folder, or re-run the scenario."
        )
    try:
        return RunInfo.model_validate(json.loads(path.read_text(encoding="utf-8")))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ReportError(f"{path}: run.json is unreadable ({exc}); re-run the scenario.") from exc
    except ValidationError as exc:
        raise ReportError(f"{path}: run.json has wrong or missing keys:\n{exc}") from exc


def _body_lines(path: Path, content: str, lines: list[str]) -> list[str]:
    body = [line for line in lines[1:] if line.strip()]
    if body and not content.endswith("\n"):
        logger.warning("%s: last line has no newline (cut off mid-write?); dropped", path)
        body = body[:-1]
    return body


def _fast_numeric(body: list[str], n_cols: int) -> np.ndarray | None:
    """(rows, n_cols) floats via numpy's C parser, or None if any row is malformed."""
    if not body:
        return np.zeros((0, n_cols))
    try:
        values = np.loadtxt(body, delimiter=",", ndmin=2, dtype=float)
    except ValueError:
        return None
    return values if values.shape[1] == n_cols else None


def _is_numeric(row: list[str]) -> bool:
    try:
        [float(c) for c in row]
    except ValueError:
        return False
    return True


def _slow_rows(path: Path, body: list[str], header: list[str], idx: list[int]) -> np.ndarray:
    """(rows, n_cols) str cells of the rows with the right field count and numeric fields."""
    rows = list(csv.reader(body))
    good = [r for r in rows if len(r) == len(header) and _is_numeric([r[i] for i in idx])]
    if len(good) != len(rows):
        logger.warning("%s: dropped %d malformed rows", path, len(rows) - len(good))
    return np.array(good, dtype=str).reshape(len(good), len(header))


def read_table(
    path: Path,
    numeric: tuple[str, ...],
    text: tuple[str, ...] = (),
    optional: tuple[str, ...] = (),
) -> Table:
    """Read a CSV with a header into column arrays, dropping malformed rows.

    numeric: columns returned as (rows,) float arrays; text: columns returned as str arrays;
    optional: numeric columns returned only where the header has them (older writers).
    Raises ReportError when the file is unreadable, empty or lacks a required column.
    """
    try:
        content = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ReportError(f"{path}: cannot read ({exc.strerror}); re-run the scenario.") from exc
    lines = content.splitlines()
    if not lines:
        raise ReportError(f"{path}: empty, not even a header; the recorder did not start.")
    header = [h.strip() for h in next(csv.reader(lines[:1]))]
    missing = [c for c in numeric + text if c not in header]
    if missing:
        raise ReportError(f"{path}: missing columns {missing} (header: {header}).")
    numeric = numeric + tuple(c for c in optional if c in header and c not in numeric)
    body = _body_lines(path, content, lines)
    idx = [header.index(c) for c in numeric]
    full = None if text else _fast_numeric(body, len(header))
    if full is not None:
        cells, values = np.zeros((0, len(header)), dtype=str), full[:, idx]
    else:
        cells = _slow_rows(path, body, header, idx)
        values = cells[:, idx].astype(float)
    table: Table = {c: values[:, k] for k, c in enumerate(numeric)}
    table.update({c: cells[:, header.index(c)] for c in text})
    return table


def _optional_table(
    path: Path, numeric: tuple[str, ...], text: tuple[str, ...] = (), optional: tuple[str, ...] = ()
) -> Table | None:
    if not path.is_file():
        logger.warning("%s: not found; its metrics are null", path)
        return None
    try:
        return read_table(path, numeric, text, optional)
    except ReportError as exc:
        logger.warning("%s; its metrics are null", exc)
        return None


def load_run(run_dir: Path) -> RunData:
    """Load a run directory. Raises ReportError when run.json or estimates.csv is bad."""
    run_dir = Path(run_dir)
    info = _read_run_info(run_dir)
    est_path = run_dir / "estimates.csv"
    if not est_path.is_file():
        raise ReportError(
            f"{est_path}: estimates.csv not found; the run recorded no frame. "
            "Check the run's logs and re-run the scenario."
        )
    estimates = read_table(est_path, ESTIMATE_COLUMNS)
    # rows arrive in telemetry order; sort them so sums (and metrics) are bit-reproducible
    order = np.lexsort((estimates["target"], estimates["observer"], estimates["frame"]))
    estimates = {k: v[order] for k, v in estimates.items()}
    return RunData(
        run_dir=run_dir,
        info=info,
        estimates=estimates,
        comm=_optional_table(run_dir / "comm.csv", COMM_COLUMNS, ("topic",)),
        frames=_frames_table(run_dir / "frames.csv"),
    )


def _frames_table(path: Path) -> Table | None:
    """frames.csv, with those of the reliability columns that the recorder wrote (older
    recorders wrote fewer or none)."""
    return _optional_table(path, FRAME_COLUMNS, optional=RELIABILITY_COLUMNS)


# --------------------------------------------------------------------------- metrics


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
    out: dict[str, Any] = {
        "per_agent": {},
        "mean_tx_bytes_per_s": None,
        "mean_rx_bytes_per_s": None,
    }
    out["overhead_model"] = info.overhead_model
    out["sim_feed"] = {"mean_rx_bytes_per_s": None}
    if comm is None:
        return out
    agent = comm["agent"].astype(np.int64)
    swarm = np.isin(comm["topic"], SWARM_TOPICS)
    feed = comm["topic"] == SIM_FEED_TOPIC
    agents = sorted(set(range(info.drones)) | {int(a) for a in agent})
    per_agent: dict[str, Any] = {}
    for a in agents:
        mine = agent == a
        rates: dict[str, Any] = _rates(comm, mine & swarm, covered_s)
        rates["by_topic"] = {
            t: _rates(comm, mine & (comm["topic"] == t), covered_s) for t in SWARM_TOPICS
        }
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
    if frames is None or frames["stale"].size == 0:
        return {"latency_ms": lat, "stale_mean": None, "rejected_total": None}
    agents = frames["agent"].astype(np.int64)
    rejected = sum(int(frames["rejected"][agents == a].max()) for a in np.unique(agents))
    return {
        "latency_ms": lat,
        "stale_mean": float(frames["stale"].mean()),
        "rejected_total": rejected,
    }


def _reliability(info: RunInfo, comm: Table | None, frames: Table | None) -> dict[str, Any]:
    """Per agent: swarm messages sent / delivered, dropped by injected faults, rejected as
    malformed, arrived late, restarts and frames with stale neighbours."""
    out: dict[str, Any] = {}
    for a in range(info.drones):
        row: dict[str, Any] = {"restarts": int(info.restarts.get(str(a), 0))}
        if comm is not None:
            sel = (comm["agent"].astype(np.int64) == a) & np.isin(comm["topic"], SWARM_TOPICS)
            row["sent"] = int(comm["tx_msgs"][sel].sum())
            row["delivered"] = int(comm["rx_msgs"][sel].sum())
        if frames is not None:
            mine = frames["agent"].astype(np.int64) == a
            for key, col in (
                ("rejected", "rejected"),
                ("dropped_injected", "dropped"),
                ("late", "late"),
                ("deadline_misses", "deadline_misses"),
                ("pgo_skipped", "pgo_skipped"),
            ):
                if col in frames:
                    row[key] = int(frames[col][mine].max()) if mine.any() else 0
            row["stale_frames"] = int(np.count_nonzero(frames["stale"][mine] > 0))
            row["frames"] = int(np.count_nonzero(mine))
        out[str(a)] = row
    return {"per_agent": out}


def compute_metrics(data: RunData) -> dict[str, Any]:
    """The metrics.json document of a loaded run (nan where undefined)."""
    info, est = data.info, data.estimates
    n_frames = int(np.unique(est["frame"]).size)
    covered_s = n_frames / info.rate_hz
    wall = info.wall_s
    metrics: dict[str, Any] = {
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
        "reliability": _reliability(info, data.comm, data.frames),
        "wall_s": wall,
        "realtime_factor": covered_s / wall if wall is not None and wall > 0 else None,
    }
    return metrics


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


# --------------------------------------------------------------------------- plots


def save_png(fig: Any, path: Path) -> Path:
    """Write a matplotlib Figure as PNG atomically (a killed run leaves no half image)."""
    tmp = path.with_name(f".{path.name}.tmp")
    fig.savefig(tmp, format="png", dpi=100)
    os.replace(tmp, path)
    return path


def drone_colour(i: int) -> Any:
    """The plot colour of drone (or agent) i, the same in every plot."""
    from matplotlib import colormaps

    return colormaps["tab20"](i % 20)


def _title(ax: Any, info: RunInfo, what: str) -> None:
    pgo = "on" if info.pgo else "off"
    ax.set_title(f"{what}\n{info.scenario} | matcher {info.matcher} | pgo {pgo}", fontsize=9)


def _frame_series(
    frame: np.ndarray, time_s: np.ndarray, errors: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per distinct frame: (F,) mean time [s] and (F,) RPE RMSE [m]."""
    ids, per = grouped_rmse(errors, frame.astype(np.int64))
    inv = np.searchsorted(ids, frame.astype(np.int64))
    t = np.bincount(inv, weights=time_s, minlength=ids.size) / np.bincount(inv, minlength=ids.size)
    return t, per


def _plot_trajectories(ax: Any, data: RunData) -> None:
    est = data.estimates
    observers = np.unique(est["observer"]).astype(np.int64)
    obs = 0 if 0 in observers else int(observers.min()) if observers.size else 0
    rows = est["observer"] == obs
    for j in np.unique(est["target"][rows]).astype(np.int64):
        sel = rows & (est["target"] == j)
        order = np.argsort(est["frame"][sel], kind="stable")
        c = drone_colour(int(j))
        ax.plot(
            est["true_x"][sel][order], est["true_y"][sel][order], "-", color=c, label=f"drone {j}"
        )
        ax.plot(est["est_x"][sel][order], est["est_y"][sel][order], "--", color=c, lw=0.8)
    ax.set_xlabel(f"x [m; drone {obs} body frame]")
    ax.set_ylabel(f"y [m; drone {obs} body frame]")
    ax.set_aspect("equal", adjustable="datalim")
    _title(
        ax, data.info, f"Relative positions seen from drone {obs} (solid true, dashed estimated)"
    )


def _plot_rpe(ax: Any, data: RunData, errors: np.ndarray) -> None:
    est = data.estimates
    for k, obs in enumerate(np.unique(est["observer"]).astype(np.int64)):
        sel = est["observer"] == obs
        t, per = _frame_series(est["frame"][sel], est["time_s"][sel], errors[sel])
        ax.plot(t, per, lw=0.7, color=drone_colour(k), label=f"observer {obs}")
    t, per = _frame_series(est["frame"], est["time_s"], errors)
    ax.plot(t, per, lw=2.0, color="black", label="swarm")
    ax.set_xlabel("simulated time [s]")
    ax.set_ylabel("RPE RMSE per frame [m]")
    _title(ax, data.info, "Relative position error over time")


def _plot_comm(ax: Any, data: RunData) -> None:
    comm = data.comm
    if comm is not None:
        swarm = np.isin(comm["topic"], SWARM_TOPICS)
        for a in np.unique(comm["agent"][swarm]).astype(np.int64):
            sel = swarm & (comm["agent"] == a)
            sec = comm["second"][sel].astype(np.int64)
            seconds = np.unique(sec)
            tx = np.bincount(np.searchsorted(seconds, sec), weights=comm["tx_bytes"][sel])
            ax.plot(seconds, tx, marker=".", color=drone_colour(int(a)), label=f"agent {a}")
    ax.set_xlabel("simulated time [s]")
    ax.set_ylabel("tx [B/s] (pvo + poses)")
    _title(ax, data.info, "Swarm transmit load per agent")


def _plot_pairs(fig: Any, ax: Any, data: RunData, errors: np.ndarray) -> None:
    est = data.estimates
    ids = np.concatenate([est["observer"], est["target"], [data.info.drones - 1]])
    n = max(int(ids.max()) + 1, 1)
    key = est["observer"].astype(np.int64) * n + est["target"].astype(np.int64)
    keys, per = grouped_rmse(errors, key)
    grid = np.full(n * n, np.nan)
    grid[keys] = per
    im = ax.imshow(grid.reshape(n, n), cmap="viridis", origin="upper")
    fig.colorbar(im, ax=ax, label="RPE RMSE [m]")
    ax.set_xlabel("target drone")
    ax.set_ylabel("observer drone")
    _title(ax, data.info, "RPE RMSE per observer-target pair")


MAIN_PLOTS = ("trajectories", "rpe", "comm")  # beside metrics.json; the rest in plots/


def write_plots(data: RunData, errors: np.ndarray, run_dir: Path) -> tuple[Path, ...]:
    """Draw the report PNGs: the three main ones into run_dir, the pair heat map into
    run_dir/plots. errors: (rows,) RPE of each estimate [m]."""
    from matplotlib.figure import Figure

    plot_dir = run_dir / "plots"
    plot_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in ("trajectories", "rpe", "comm", "rpe_pairs"):
        fig = Figure(figsize=(7.0, 5.5), layout="constrained")
        ax = fig.subplots()
        if name == "trajectories":
            _plot_trajectories(ax, data)
        elif name == "rpe":
            _plot_rpe(ax, data, errors)
        elif name == "comm":
            _plot_comm(ax, data)
        else:
            _plot_pairs(fig, ax, data, errors)
        if name != "rpe_pairs" and ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
        target = run_dir if name in MAIN_PLOTS else plot_dir
        paths.append(save_png(fig, target / f"{name}.png"))
    return tuple(paths)


# --------------------------------------------------------------------------- public API


def build_report(run_dir: Path) -> RunReport:
    """Compute the metrics of a run directory without writing anything."""
    data = load_run(Path(run_dir))
    return RunReport(run_dir=data.run_dir, metrics=to_json_safe(compute_metrics(data)))


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_report(run_dir: Path) -> RunReport:
    """Write ``metrics.json`` (atomically) and the plots (PNG) into run_dir."""
    data = load_run(Path(run_dir))
    metrics = to_json_safe(compute_metrics(data))
    path = data.run_dir / "metrics.json"
    _write_atomic(path, json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    plots = write_plots(data, estimate_errors(data.estimates), data.run_dir)
    logger.info("report written: %s, %d plots", path, len(plots))
    return RunReport(run_dir=data.run_dir, metrics=metrics, metrics_path=path, plots=plots)


def _fmt(value: Any, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def format_summary(report: RunReport) -> str:
    """A short multi-line human summary of a report (what the CLI prints)."""
    m = report.metrics
    planned = m.get("frames_planned")
    per = list(m["rpe_rmse_m_per_drone"].values())
    match, comm, lat = m["match"], m["comm"], m["latency_ms"]
    lines = [
        f"{m['scenario']}: {m['drones']} drones, matcher {m['matcher']}, "
        f"pgo {'on' if m['pgo'] else 'off'}, {m['mode']}, seed {m['seed']}, "
        f"{m['frames']}/{planned if planned is not None else '?'} frames"
        f"{'' if m['finished'] else ' (NOT finished)'}",
        f"  RPE RMSE  {_fmt(m['rpe_rmse_m'], '.3f', ' m')}"
        + (f" (per drone {min(per):.3f} .. {max(per):.3f} m)" if per else ""),
        "  match     n/a (matcher none)"
        if match is None
        else f"  match     F1 {_fmt(match['f1'], '.3f')} (P {_fmt(match['precision'], '.3f')}, "
        f"R {_fmt(match['recall'], '.3f')})",
        f"  comm      tx {_fmt(comm['mean_tx_bytes_per_s'], '.0f')} B/s, "
        f"rx {_fmt(comm['mean_rx_bytes_per_s'], '.0f')} B/s per agent (swarm topics); "
        f"sim feed rx {_fmt(comm['sim_feed']['mean_rx_bytes_per_s'], '.0f')} B/s",
        f"  latency   p50 {_fmt(lat['p50'], '.1f')} ms, p99 {_fmt(lat['p99'], '.1f')} ms, "
        f"max {_fmt(lat['max'], '.1f')} ms",
        f"  wall      {_fmt(m['wall_s'], '.1f', ' s')} "
        f"(realtime factor {_fmt(m['realtime_factor'], '.2f')})",
    ]
    return "\n".join(lines)
