"""Reading a MILUV experiment folder, and what a broken one says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from swarm_runtime.datasets.flight import orientation_glitches
from swarm_runtime.datasets.miluv import read_miluv
from swarm_runtime.errors import DatasetError
from tests.swarm_runtime.datasets.files import truth, write_miluv


def test_a_miluv_folder_reads_as_three_robots_with_their_inter_robot_ranges(tmp_path: Path) -> None:
    f = read_miluv(write_miluv(tmp_path / "exp"))
    assert f.robots == ("ifo001", "ifo002", "ifo003") and f.name == "miluv-exp"
    g = f.ranges
    assert set(np.unique(g.target)) <= {0, 1, 2} and np.all(g.observer != g.target)
    assert g.range_m.size > 0 and np.isfinite(g.truth_m).all()  # the anchor rows left out
    pos, _ = truth(np.array([2.0]))
    assert np.allclose(f.mocap[1].poses_at(np.array([2.0]))[0, :3, 3], pos[0, 1], atol=1e-3)


def _broken(tmp_path: Path, edit: str) -> Path:
    folder = write_miluv(tmp_path / "exp")
    mocap = folder / "ifo002" / "mocap.csv"
    if edit == "missing":
        mocap.unlink()
    elif edit == "empty":
        mocap.write_text("")
    elif edit == "columns":
        mocap.write_text(mocap.read_text().replace("pose.position.x", "x"))
    elif edit == "rows":
        mocap.write_text(mocap.read_text().splitlines()[0] + "\n")
    elif edit == "number":
        lines = mocap.read_text().splitlines()
        lines[5] = "a" + lines[5]
        mocap.write_text("\n".join(lines) + "\n")
    elif edit == "backwards":
        lines = mocap.read_text().splitlines()
        lines[10], lines[20] = lines[20], lines[10]
        mocap.write_text("\n".join(lines) + "\n")
    elif edit == "timeshift":
        (folder / "timeshift.yaml").unlink()
    return folder


@pytest.mark.parametrize(
    ("edit", "says"),
    [
        ("missing", r"ifo002/mocap\.csv: missing"),
        ("empty", r"ifo002/mocap\.csv: empty"),
        ("columns", r"ifo002/mocap\.csv: no column pose\.position\.x"),
        ("rows", r"ifo002/mocap\.csv: empty \(a header line and no rows\)"),
        ("number", r"ifo002/mocap\.csv: row 6, column timestamp: .* is not a number"),
        ("backwards", r"ifo002/mocap\.csv: the clock runs backwards"),
        ("timeshift", r"timeshift\.yaml: missing"),
    ],
)
def test_a_broken_folder_names_the_file_and_what_is_wrong(
    tmp_path: Path, edit: str, says: str
) -> None:
    with pytest.raises(DatasetError, match=says):
        read_miluv(_broken(tmp_path, edit))


def test_a_clock_gap_in_the_motion_capture_is_an_error(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"ifo001/mocap\.csv: a clock gap of 1\.\d+ s"):
        read_miluv(write_miluv(tmp_path / "exp", gap_s=1.0))


def test_not_a_folder_and_no_robots(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not a folder"):
        read_miluv(tmp_path / "nothing")
    (tmp_path / "bare").mkdir()
    (tmp_path / "bare" / "timeshift.yaml").write_text("timeshift_s: 1\n")
    with pytest.raises(DatasetError, match="no robot folder"):
        read_miluv(tmp_path / "bare")


def _flip(mocap: Path, t0: float, t1: float) -> int:
    """Turn the orientations of ``mocap``'s rows in [t0, t1) by 170 deg of roll (a rigid
    body fitted the wrong way round); returns how many rows."""
    lines = mocap.read_text().splitlines()
    flip, n = Rotation.from_euler("x", 170.0, degrees=True), 0
    for k in range(1, len(lines)):
        v = [float(x) for x in lines[k].split(",")]
        if t0 <= v[0] < t1:
            v[4:8] = (Rotation.from_quat(v[4:8]) * flip).as_quat()
            lines[k], n = ",".join(f"{x:.6f}" for x in v), n + 1
    mocap.write_text("\n".join(lines) + "\n")
    return n


def test_orientation_glitches_are_dropped_and_said(tmp_path: Path) -> None:
    folder = write_miluv(tmp_path / "exp")
    n = _flip(folder / "ifo002" / "mocap.csv", 4.0, 4.4)
    f = read_miluv(folder)
    assert f.mocap[1].times_s.size == f.mocap[0].times_s.size - n
    assert len(f.notes) == 1 and f.notes[0].startswith(f"ifo002: {n} motion capture samples")
    t = np.array([4.05, 4.2, 4.35])
    _, q = truth(t)
    got = Rotation.from_matrix(f.mocap[1].poses_at(t)[:, :3, :3])
    assert np.rad2deg((got.inv() * Rotation.from_quat(q[:, 1])).magnitude()).max() < 1.0


def test_a_glitch_longer_than_the_clock_allows_is_an_error(tmp_path: Path) -> None:
    folder = write_miluv(tmp_path / "exp")
    _flip(folder / "ifo003" / "mocap.csv", 4.0, 4.6)
    with pytest.raises(DatasetError, match=r"ifo003/mocap\.csv: orientation glitches for 0\.6\d s"):
        read_miluv(folder)


def test_orientation_glitches_keep_real_turns() -> None:
    t = np.arange(0.0, 2.0, 0.01)
    q = Rotation.from_euler("z", 100.0 * t[:, None], degrees=True).as_quat()  # 100 deg/s: real
    assert not orientation_glitches(t, q).any()
    q[50:60] = (Rotation.from_quat(q[50:60]) * Rotation.from_euler("y", 90, degrees=True)).as_quat()
    assert np.flatnonzero(orientation_glitches(t, q)).tolist() == list(range(50, 60))
