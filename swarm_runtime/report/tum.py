"""Per observer-target pair trajectories in TUM format, from a run's estimates.csv.

For every ordered pair (i, j) two files: ``est_i_j.txt`` (the estimated t_i_j) and
``gt_i_j.txt`` (the true t_i_j), one line per frame, ``t x y z qx qy qz qw``: t the
simulated time [s], x y z the position of drone j [m; drone i's body frame], and the
identity quaternion (``0 0 0 1``: the method estimates positions). The numbers are the
ones estimates.csv holds, so the RMSE of ``est - gt`` over one pair's lines is that pair's
RPE, and over every pair's lines the run's ``rpe_rmse_m``. With evo this is
``evo_ape tum gt_i_j.txt est_i_j.txt`` without alignment (its APE of the translation
part; evo's own "RPE" compares consecutive-pose increments, a different metric).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from swarm_runtime.errors import ReportError
from swarm_runtime.report import load_run

log = logging.getLogger(__name__)

TUM_DIR = "tum"
IDENTITY_QUATERNION = "0 0 0 1"  # qx qy qz qw


@dataclass(frozen=True)
class TumExport:
    """What :func:`export_tum` wrote: the folder and the (observer, target) pairs."""

    out_dir: Path
    pairs: tuple[tuple[int, int], ...]


def _lines(what: str, time_s: np.ndarray, xyz: np.ndarray) -> str:
    """A commented header and the TUM lines of (M,) times [s] and (M, 3) positions [m]."""
    rows = (
        f"{float(t)!r} {float(x)!r} {float(y)!r} {float(z)!r} {IDENTITY_QUATERNION}\n"
        for t, (x, y, z) in zip(time_s, xyz, strict=True)
    )
    return f"# {what}\n# t x y z qx qy qz qw\n" + "".join(rows)


def export_tum(run_dir: Path, out_dir: Path | None = None) -> TumExport:
    """Write est_i_j.txt and gt_i_j.txt for every pair of the run into ``out_dir``.

    out_dir: default ``run_dir / "tum"``. Raises ReportError when the run has no estimates.
    """
    data = load_run(run_dir)  # rows sorted by frame, observer, target
    est = data.estimates
    if est["frame"].size == 0:
        raise ReportError(f"{run_dir}: estimates.csv has no rows; nothing to export")
    out = out_dir if out_dir is not None else run_dir / TUM_DIR
    out.mkdir(parents=True, exist_ok=True)
    obs, tgt = est["observer"].astype(np.int64), est["target"].astype(np.int64)
    pairs = sorted({(int(i), int(j)) for i, j in zip(obs, tgt, strict=True)})
    for i, j in pairs:
        rows = (obs == i) & (tgt == j)
        t = est["time_s"][rows]
        for prefix, kind in (("est", "est"), ("gt", "true")):
            xyz = np.stack([est[f"{kind}_{a}"][rows] for a in "xyz"], axis=1)
            what = f"{kind} position of drone {j} in drone {i}'s body frame [m]"
            (out / f"{prefix}_{i}_{j}.txt").write_text(_lines(what, t, xyz), encoding="utf-8")
    log.info("wrote %d TUM trajectory pairs to %s", len(pairs), out)
    return TumExport(out, tuple(pairs))
