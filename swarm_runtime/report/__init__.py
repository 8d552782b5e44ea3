"""Run report: metrics.json and plots from a run directory written by the recorder.

:func:`write_report` reads the run directory (:mod:`.tables`), computes its
:class:`~swarm_runtime.report.metrics.RunMetrics` (:mod:`.metrics`) and draws its plots
(:mod:`.plots`); :func:`format_summary` is what the CLI prints. ``swarm export-tum``
(:mod:`.tum`) writes per-pair trajectories for evo.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_runtime.report.metrics import RunMetrics, compute_metrics, estimate_errors
from swarm_runtime.report.plots import write_plots
from swarm_runtime.report.tables import RunData, load_run

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class RunReport:
    """Metrics of one run and where they were written.

    metrics_path is None and plots empty until :func:`write_report` has written them.
    """

    run_dir: Path
    metrics: RunMetrics
    metrics_path: Path | None = None
    plots: tuple[Path, ...] = field(default_factory=tuple)

    @property
    def document(self) -> dict[str, Any]:
        """The metrics as the metrics.json document (plain JSON values)."""
        out: dict[str, Any] = self.metrics.model_dump(mode="json")
        return out


def build_report(run_dir: Path) -> RunReport:
    """Compute the metrics of a run directory without writing anything."""
    data = load_run(Path(run_dir))
    return RunReport(run_dir=data.run_dir, metrics=compute_metrics(data))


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
    metrics = compute_metrics(data)
    path = data.run_dir / "metrics.json"
    _write_atomic(
        path, json.dumps(metrics.model_dump(mode="json"), indent=2, allow_nan=False) + "\n"
    )
    plots = write_plots(data, estimate_errors(data.estimates), data.run_dir)
    logger.info("report written: %s, %d plots", path, len(plots))
    return RunReport(run_dir=data.run_dir, metrics=metrics, metrics_path=path, plots=plots)


def _fmt(value: Any, spec: str, unit: str = "") -> str:
    return "n/a" if value is None else f"{value:{spec}}{unit}"


def format_summary(report: RunReport) -> str:
    """A short multi-line human summary of a report (what the CLI prints)."""
    m = report.document
    planned = m.get("frames_planned")
    per = list(m["rpe_rmse_m_per_drone"].values())
    match, comm, lat = m["match"], m["comm"], m["latency_ms"]
    done = m["frames"] if m.get("frames_finished") is None else m["frames_finished"]
    reason = (m.get("outcome") or {}).get("reason", "")
    lines = [
        f"{m['scenario']}: {m['drones']} drones, matcher {m['matcher']}, "
        f"pgo {'on' if m['pgo'] else 'off'}, {m['mode']}, seed {m['seed']}, "
        f"{done}/{planned if planned is not None else '?'} frames finished"
        + ("" if m["finished"] else f" (NOT finished: {reason or 'see run.json'})"),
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


__all__ = [
    "RunData",
    "RunMetrics",
    "RunReport",
    "build_report",
    "compute_metrics",
    "format_summary",
    "load_run",
    "write_report",
]
