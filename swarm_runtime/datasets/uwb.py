"""The real UWB ranges' errors beside the simulator's model (``swarm uwb-errors``).

An error is the measured range minus the true one: the dataset's own ground-truth range
where it has one (MILUV's ``gt_range``, between the tags), else the motion capture's
distance between the robots at the range's time (TIERS). Line of sight: blocked where the
segment between the robots passes through an obstacle the dataset tracks (TIERS's
chairs); where it tracks none, the received first path's power stands in for it (MILUV:
a weak first path is a blocked or attenuated direct path).

The simulator's model (:func:`swarm_runtime.world.sensors.uwb_ranges`): N(0, noise_m),
plus, on a blocked line, nlos_bias_m * (1 + NLOS_SPREAD * |N(0, 1)|).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swarm_runtime.datasets.flight import RealFlight
from swarm_runtime.datasets.tables import read_csv
from swarm_runtime.errors import DatasetError
from swarm_runtime.scenario import UwbConfig
from swarm_runtime.world.sensors import NLOS_SPREAD
from swarm_runtime.world.visibility import segment_blocked

TAIL_SIGMAS = 3.0  # an error this many robust sigmas from the median is in the tail
MODEL_SAMPLES = 100_000


@dataclass(frozen=True)
class ErrorStats:
    """Range errors [m]: count, mean, std, median, robust sigma (1.4826 MAD), quantiles
    p1 / p5 / p95 / p99, the largest magnitude, and the tail: the share beyond
    TAIL_SIGMAS robust sigmas from the median (a Gaussian has 0.27%)."""

    n: int
    mean_m: float
    std_m: float
    median_m: float
    robust_sigma_m: float
    p1_m: float
    p5_m: float
    p95_m: float
    p99_m: float
    max_abs_m: float
    tail_share: float


def error_stats(errors: np.ndarray) -> ErrorStats | None:
    """The statistics of (R,) errors [m] (None without any)."""
    e = np.asarray(errors, dtype=float)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return None
    med = float(np.median(e))
    sigma = 1.4826 * float(np.median(np.abs(e - med)))
    p1, p5, p95, p99 = (float(x) for x in np.percentile(e, [1, 5, 95, 99]))
    tail = float(np.mean(np.abs(e - med) > TAIL_SIGMAS * sigma)) if sigma > 0 else 0.0
    return ErrorStats(
        int(e.size),
        float(e.mean()),
        float(e.std()),
        med,
        sigma,
        p1,
        p5,
        p95,
        p99,
        float(np.abs(e).max()),
        tail,
    )


@dataclass(frozen=True)
class UwbReport:
    """One dataset's range errors: in all, by line of sight (or its stand-in), by
    distance; and the simulator's model (default UwbConfig) in line of sight and blocked."""

    dataset: str
    overall: ErrorStats
    by_sight: dict[str, ErrorStats]
    by_distance: dict[str, ErrorStats]
    model: dict[str, ErrorStats]

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def flight_errors(flight: RealFlight) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Each range's error (R,) [m], true distance (R,) [m] and line-of-sight groups
    (name -> (R,) bool) of a flight; a range logged by both robots counts once."""
    g = flight.ranges
    pair = np.stack([g.times_s, np.minimum(g.observer, g.target), np.maximum(g.observer, g.target)])
    _, first = np.unique(pair.T, axis=0, return_index=True)
    keep = np.sort(first)
    t, a, b = g.times_s[keep], g.observer[keep], g.target[keep]
    pa, pb = _positions(flight, t, a), _positions(flight, t, b)
    dist = np.linalg.norm(pa - pb, axis=1)
    truth = np.where(np.isfinite(g.truth_m[keep]), g.truth_m[keep], dist)
    errors = g.range_m[keep] - truth
    return errors, truth, _sight_groups(flight, pa, pb, g.first_path_dbm[keep])


def _positions(flight: RealFlight, t: np.ndarray, robot: np.ndarray) -> np.ndarray:
    out = np.full((t.size, 3), np.nan)
    for i, track in enumerate(flight.mocap):
        sel = (robot == i) & (t >= track.span_s[0]) & (t <= track.span_s[1])
        if sel.any():
            out[sel] = track.poses_at(t[sel])[:, :3, 3]
    return out


def _sight_groups(
    flight: RealFlight, pa: np.ndarray, pb: np.ndarray, power: np.ndarray
) -> dict[str, np.ndarray]:
    if len(flight.obstacles):
        blocked = segment_blocked(pa, pb, flight.obstacles)
        return {"line of sight": ~blocked, "blocked by a tracked obstacle": blocked}
    if np.isfinite(power).any():
        lo, hi = np.nanpercentile(power, [100 / 3, 200 / 3])
        return {
            f"strong first path (> {hi:.1f} dBm)": power > hi,
            "middle first path": (power >= lo) & (power <= hi),
            f"weak first path (< {lo:.1f} dBm, NLOS-like)": power < lo,
        }
    return {}


def csv_errors(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Errors (R,) [m] and true distances (R,) [m] of a TIERS processed CSV (timestamp,
    node1, node2, uwb_range, mocap_range, ...), sampled by a timer: a range repeated
    unchanged for a pair is one measurement."""
    c = read_csv(path, ("node1", "node2", "uwb_range", "mocap_range"))
    pair = c["node1"] * 1000 + c["node2"]
    new = np.ones(pair.size, dtype=bool)
    for p in np.unique(pair):
        idx = np.flatnonzero(pair == p)
        new[idx[1:]] = np.diff(c["uwb_range"][idx]) != 0.0
    return (c["uwb_range"] - c["mocap_range"])[new], c["mocap_range"][new]


def report(
    name: str, errors: np.ndarray, truth: np.ndarray, sight: dict[str, np.ndarray]
) -> UwbReport:
    """The report of one dataset's errors (R,) [m] at true distances (R,) [m]."""
    overall = error_stats(errors)
    if overall is None:
        raise DatasetError(f"{name}: no range with a true distance to compare")
    edges = [0.0, 2.0, 4.0, 8.0, np.inf]
    by_distance = {}
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        s = error_stats(errors[(truth >= lo) & (truth < hi)])
        if s is not None:
            by_distance[f"{lo:g}-{hi:g} m"] = s
    by_sight = {k: s for k, m in sight.items() if (s := error_stats(errors[m])) is not None}
    return UwbReport(name, overall, by_sight, by_distance, model_stats(UwbConfig()))


def model_stats(uwb: UwbConfig, seed: int = 0) -> dict[str, ErrorStats]:
    """The simulator's range errors in line of sight and on a blocked line."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(0.0, uwb.noise_m, MODEL_SAMPLES)
    bias = uwb.nlos_bias_m * (1.0 + NLOS_SPREAD * np.abs(rng.normal(0.0, 1.0, MODEL_SAMPLES)))
    los, nlos = error_stats(noise), error_stats(noise + bias)
    assert los is not None and nlos is not None
    return {"simulator, line of sight": los, "simulator, blocked": nlos}


def table(rep: UwbReport) -> list[str]:
    """The report as markdown table rows (for docs/results.md and the terminal)."""
    head = (
        "| ranges | n | mean | std | median | robust sigma | p5 | p95 | p99 | max abs "
        "| tail > 3 sigma |"
    )
    rows = [head, "|---|---|---|---|---|---|---|---|---|---|---|"]
    groups = {"all": rep.overall, **rep.by_sight, **rep.by_distance, **rep.model}
    for name, s in groups.items():
        rows.append(
            f"| {name} | {s.n} | {s.mean_m:.3f} | {s.std_m:.3f} | {s.median_m:.3f} | "
            f"{s.robust_sigma_m:.3f} | {s.p5_m:.3f} | {s.p95_m:.3f} | {s.p99_m:.3f} | "
            f"{s.max_abs_m:.3f} | {100 * s.tail_share:.1f}% |"
        )
    return rows


__all__ = [
    "ErrorStats",
    "UwbReport",
    "csv_errors",
    "error_stats",
    "flight_errors",
    "report",
    "table",
]
