"""Reading a dataset's files, checked: every problem is a :class:`DatasetError` that names
the file and what is wrong (``swarm import`` turns it into one line and exit status 2).

Checked: the file exists and is not empty, has the columns asked for, holds numbers in
them, and its clock (a time column) runs forward without a gap longer than allowed.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from swarm_runtime.errors import DatasetError

Columns = dict[str, np.ndarray]


def require_file(path: Path) -> Path:
    """``path`` if it is a file, else DatasetError."""
    if not path.is_file():
        raise DatasetError(f"{path}: missing (the dataset needs this file)")
    return path


def read_csv(path: Path, columns: tuple[str, ...]) -> Columns:
    """The numeric ``columns`` of a CSV file with a header line, as float arrays (rows,).

    Empty cells and other columns are allowed; a missing column, a file without rows, or
    a cell of an asked column that is not a number is a DatasetError.
    """
    with require_file(path).open(newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise DatasetError(f"{path}: empty (no header line)")
        header = [h.strip() for h in header]
        missing = [c for c in columns if c not in header]
        if missing:
            raise DatasetError(
                f"{path}: no column {', '.join(missing)} (it has {', '.join(header[:12])}"
                f"{', ...' if len(header) > 12 else ''})"
            )
        where = [header.index(c) for c in columns]
        rows = [[row[k] if k < len(row) else "" for k in where] for row in reader if row]
    if not rows:
        raise DatasetError(f"{path}: empty (a header line and no rows)")
    return {c: _numbers(path, c, [r[k] for r in rows]) for k, c in enumerate(columns)}


def _numbers(path: Path, column: str, cells: list[str]) -> np.ndarray:
    out = np.empty(len(cells))
    for k, cell in enumerate(cells):
        try:
            out[k] = float(cell)
        except ValueError:
            raise DatasetError(
                f"{path}: row {k + 2}, column {column}: {cell!r} is not a number"
            ) from None
    return out


def check_clock(path: Path, times_s: np.ndarray, max_gap_s: float, what: str = "time") -> None:
    """DatasetError unless ``times_s`` (M,) [s] are finite, never decrease, and no two
    consecutive ones are more than ``max_gap_s`` apart."""
    t = np.asarray(times_s, dtype=float)
    if not np.isfinite(t).all():
        raise DatasetError(f"{path}: a {what} that is not finite")
    step = np.diff(t)
    if step.size and step.min() < 0.0:
        k = int(np.argmin(step))
        raise DatasetError(
            f"{path}: the clock runs backwards at row {k + 3} ({t[k]:.3f} s to {t[k + 1]:.3f} s)"
        )
    if step.size and step.max() > max_gap_s:
        k = int(np.argmax(step))
        raise DatasetError(
            f"{path}: a clock gap of {step[k]:.2f} s after {t[k]:.3f} s (more than {max_gap_s:g} s "
            "without a sample)"
        )


def finite_or_fail(path: Path, what: str, values: np.ndarray) -> np.ndarray:
    """``values`` if every one is finite, else DatasetError."""
    if not np.isfinite(values).all():
        k = int(np.flatnonzero(~np.isfinite(values).reshape(len(values), -1).all(axis=1))[0])
        raise DatasetError(f"{path}: {what} is not finite in row {k + 2}")
    return values
