"""Reading a run directory: run.json and the CSV files the recorder writes.

Inputs (in ``run_dir``): ``run.json`` and ``estimates.csv`` (required), ``comm.csv`` and
``frames.csv`` (optional: their metrics become null and a warning is logged). A partial
run (crashed, ``finished: false``) is normal: a last CSV line without its newline is taken
as cut off mid-write and dropped, and so is any row with the wrong number of fields or a
field that is not a number; each drop is logged. frames.csv's counter columns are the
telemetry counters' (``TelemetryMsg``'s declarations); older recorders wrote fewer, and
the missing ones are left out of the metrics.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from swarm_runtime.errors import ReportError
from swarm_runtime.wire import TelemetryMsg
from swarm_runtime.wire.fields import counters

logger = logging.getLogger(__name__)

ESTIMATE_COLUMNS = (
    "frame", "time_s", "observer", "target", "est_x", "est_y", "est_z",
    "true_x", "true_y", "true_z", "matched", "correct", "visible",
)  # fmt: skip
COMM_COLUMNS = ("second", "agent", "tx_bytes", "tx_msgs", "rx_bytes", "rx_msgs")
FRAME_COLUMNS = ("frame", "agent", "latency_ms")
AGE_COLUMNS = ("agent", "age_ms", "count")
COUNTER_COLUMNS = tuple(str(spec.column) for spec in counters(TelemetryMsg).values())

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
    frames_finished: int | None = None  # by every agent that should (older runs: unknown)
    outcome: dict[str, Any] | None = None  # {code, reason}: how the run ended
    dataset: dict[str, Any] | None = None  # an imported recording's source (swarm import)


@dataclass(frozen=True)
class RunData:
    """A run directory, loaded. Tables map column name -> (rows,) array."""

    run_dir: Path
    info: RunInfo
    estimates: Table
    comm: Table | None
    frames: Table | None
    ages: Table | None = None  # ages.csv: messages by age at use (older runs: none)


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
        ages=_optional_table(run_dir / "ages.csv", AGE_COLUMNS, ("topic",))
        if (run_dir / "ages.csv").is_file()
        else None,
    )


def _frames_table(path: Path) -> Table | None:
    """frames.csv, with those of the counter columns that the recorder wrote (older
    recorders wrote fewer)."""
    return _optional_table(path, FRAME_COLUMNS, optional=COUNTER_COLUMNS)
