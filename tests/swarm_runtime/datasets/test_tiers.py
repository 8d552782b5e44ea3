"""Reading a TIERS ROS 2 bag: robots, which UWB node rides on which, own odometry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_runtime.datasets.flight import Trajectory
from swarm_runtime.datasets.tiers import heading_from_motion, read_tiers
from swarm_runtime.errors import DatasetError
from tests.swarm_runtime.datasets.files import write_tiers


def test_a_bag_reads_as_its_robots_with_the_uwb_nodes_found_from_the_motion_capture(
    tmp_path: Path,
) -> None:
    f = read_tiers(write_tiers(tmp_path / "bag"))
    assert f.robots == ("turtlebot1", "turtlebot3", "turtlebot4")
    assert "n_7 on robot 1, n_3 on robot 3, n_4 on robot 4" in f.source
    assert f.odometry is not None and len(f.odometry) == 3
    g = f.ranges
    assert g.range_m.size and set(np.unique(g.observer)) == {0, 1, 2}  # node 9: not a robot
    t = np.array([4.0])
    d = np.linalg.norm(f.mocap[0].poses_at(t)[0, :3, 3] - f.mocap[1].poses_at(t)[0, :3, 3])
    near = np.abs(g.times_s - 4.0) < 0.03
    assert abs(np.median(g.range_m[near & (g.observer == 0) & (g.target == 1)]) - d - 0.3) < 0.2


def test_an_odometry_that_never_turns_gets_its_headings_from_its_motion() -> None:
    t = np.linspace(0.0, 4.0, 41)
    pos = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    q = np.tile([0.0, 0.0, 0.0, 1.0], (t.size, 1))
    out = heading_from_motion(Trajectory(t, pos, q))
    yaw = 2 * np.arctan2(out.quaternions[:, 2], out.quaternions[:, 3])
    expected = t + np.pi / 2
    err = np.angle(np.exp(1j * (yaw - expected)))
    assert np.abs(err[5:]).max() < np.deg2rad(8.0)
    turning = Trajectory(
        t, pos, np.stack([np.zeros_like(t), np.zeros_like(t), np.sin(t / 2), np.cos(t / 2)], 1)
    )
    assert heading_from_motion(turning) is turning


def test_not_a_bag(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"nothing: missing \(give a ROS 2 bag folder\)"):
        read_tiers(tmp_path / "nothing")
    with pytest.raises(DatasetError, match="not a ROS 2 bag folder"):
        read_tiers(tmp_path)
    (tmp_path / "metadata.yaml").write_text("not: a bag\n")
    with pytest.raises(DatasetError, match="not a readable ROS 2 bag"):
        read_tiers(tmp_path)
