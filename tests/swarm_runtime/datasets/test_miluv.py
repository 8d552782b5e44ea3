"""Reading a MILUV experiment folder, and what a broken one says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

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
