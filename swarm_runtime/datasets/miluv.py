"""MILUV (University of Toronto): quadrotors with two UWB tags each, inter-robot two-way
ranges with their ground-truth range, 100 Hz motion capture. One folder per experiment:

    EXPERIMENT/timeshift.yaml               the clock's origin (timeshift_s, timeshift_ns)
    EXPERIMENT/ifo001/mocap.csv             timestamp, pose.position.{x,y,z},
                                            pose.orientation.{x,y,z,w}
    EXPERIMENT/ifo001/uwb_range.csv         timestamp, range, from_id, to_id, gt_range,
                                            fpp1, fpp2 (first-path powers), ...
    EXPERIMENT/ifo002/...

Tag ids are 10 x robot + k (10 and 11 on ifo001); ids below 10 are anchors, not used. A
range between two robots is in both robots' files; each robot's own file gives its
sensors. Other files (imu_px4.csv, height.csv, ...) are not read. docs/datasets.md says
where the data are.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from swarm_runtime.datasets.flight import (
    MAX_TURN_RATE_DEG_S,
    RangeLog,
    RealFlight,
    Trajectory,
    orientation_glitches,
)
from swarm_runtime.datasets.tables import check_clock, read_csv, require_file
from swarm_runtime.errors import DatasetError

MOCAP_COLUMNS = (
    ("timestamp",)
    + tuple(f"pose.position.{a}" for a in "xyz")
    + tuple(f"pose.orientation.{a}" for a in "xyzw")
)
RANGE_COLUMNS = ("timestamp", "range", "from_id", "to_id", "gt_range", "fpp1", "fpp2")
MOCAP_MAX_GAP_S = 0.5  # [s] motion capture at 100 Hz: a longer gap is a broken file
RANGE_MAX_GAP_S = 30.0  # [s] ranges come about twice a second per robot


def read_miluv(folder: Path) -> RealFlight:
    """The experiment in ``folder`` (DatasetError if a file is missing or malformed)."""
    if not folder.is_dir():
        raise DatasetError(f"{folder}: not a folder (give a MILUV experiment folder)")
    _timeshift(folder / "timeshift.yaml")
    robots = sorted(p.name for p in folder.iterdir() if p.is_dir() and p.name.startswith("ifo"))
    if not robots:
        raise DatasetError(f"{folder}: no robot folder ifo001, ifo002, ... in it")
    numbers = [_robot_number(folder / r) for r in robots]
    read = [_mocap(folder / r / "mocap.csv") for r in robots]
    ranges = RangeLog.concat(
        [_ranges(folder / r / "uwb_range.csv", k, numbers) for k, r in enumerate(robots)]
    )
    return RealFlight(
        f"miluv-{folder.name}",
        f"MILUV {folder.name} ({folder})",
        tuple(robots),
        tuple(m for m, _ in read),
        ranges,
        notes=tuple(f"{r}: {note}" for r, (_, note) in zip(robots, read, strict=True) if note),
    )


def _timeshift(path: Path) -> float:
    try:
        doc = yaml.safe_load(require_file(path).read_text(encoding="utf-8"))
    except yaml.YAMLError as err:
        raise DatasetError(f"{path}: not YAML ({err})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("timeshift_s"), int | float):
        raise DatasetError(f"{path}: no timeshift_s number (the clock's origin)")
    return float(doc["timeshift_s"])


def _robot_number(folder: Path) -> int:
    digits = folder.name[3:]
    if not digits.isdigit():
        raise DatasetError(f"{folder}: a robot folder must be named ifo<number>, like ifo001")
    return int(digits)


def _mocap(path: Path) -> tuple[Trajectory, str]:
    """The motion capture in ``path``, less its orientation glitches (a rigid body fitted
    the wrong way round for a moment: :func:`~.flight.orientation_glitches`), and a note
    of what was dropped ("" if nothing)."""
    c = read_csv(path, MOCAP_COLUMNS)
    check_clock(path, c["timestamp"], MOCAP_MAX_GAP_S, "timestamp")
    q = np.stack([c[f"pose.orientation.{a}"] for a in "xyzw"], axis=1)
    norm = np.linalg.norm(q, axis=1)
    if not np.all((norm > 0.5) & (norm < 1.5)):
        raise DatasetError(f"{path}: pose.orientation is not a unit quaternion in every row")
    p = np.stack([c[f"pose.position.{a}"] for a in "xyz"], axis=1)
    if not np.isfinite(p).all():
        raise DatasetError(f"{path}: pose.position holds a value that is not finite")
    track = Trajectory(c["timestamp"], p, q / norm[:, None])
    glitch = orientation_glitches(track.times_s, track.quaternions)
    if not glitch.any():
        return track, ""
    kept = track.without(glitch)
    t = track.times_s
    step = np.diff(kept.times_s)
    if step.size and step.max() > MOCAP_MAX_GAP_S:
        k = int(np.argmax(step))
        raise DatasetError(
            f"{path}: orientation glitches for {step[k]:.2f} s after {kept.times_s[k]:.3f} s "
            f"(the orientation turns faster than {MAX_TURN_RATE_DEG_S:g} deg/s for more than "
            f"{MOCAP_MAX_GAP_S:g} s)"
        )
    first = int(np.argmax(glitch))
    return kept, (
        f"{int(glitch.sum())} motion capture samples dropped as orientation glitches (turned "
        f"faster than {MAX_TURN_RATE_DEG_S:g} deg/s from the last good sample; the first at "
        f"{t[first]:.2f} s), interpolated across"
    )


def _ranges(path: Path, me: int, numbers: list[int]) -> RangeLog:
    """The inter-robot rows of robot ``me``'s (index into ``numbers``) uwb_range.csv."""
    c = read_csv(path, RANGE_COLUMNS)
    check_clock(path, c["timestamp"], RANGE_MAX_GAP_S, "timestamp")
    robot_of = {n * 10 + k: i for i, n in enumerate(numbers) for k in range(10)}
    src = np.array([robot_of.get(int(t), -1) for t in c["from_id"]])
    dst = np.array([robot_of.get(int(t), -1) for t in c["to_id"]])
    mine = (src == me) ^ (dst == me)
    other = np.where(src == me, dst, src)
    keep = mine & (other >= 0) & np.isfinite(c["range"]) & (c["range"] > 0)
    return RangeLog(
        times_s=c["timestamp"][keep],
        observer=np.full(int(keep.sum()), me),
        target=other[keep],
        range_m=c["range"][keep],
        truth_m=c["gt_range"][keep],
        first_path_dbm=0.5 * (c["fpp1"] + c["fpp2"])[keep],
    )
