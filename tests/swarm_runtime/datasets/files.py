"""Small files in each dataset's format, written by the tests (the datasets themselves are
not in the repository): three robots circling a room, seeded."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

DURATION_S = 8.0


def truth(t: np.ndarray, n: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """(T, N, 3) positions [m] and (T, N, 4) quaternions x, y, z, w of robots driving
    circles of 1, 1.6, 2.2 m (each its own phase), facing where they drive."""
    phase = 2 * np.pi * np.arange(n) / n
    a = 0.4 * t[:, None] + phase[None]
    radius = 1.0 + 0.6 * np.arange(n)[None]
    pos = np.stack([radius * np.cos(a), radius * np.sin(a), np.full_like(a, 1.2)], axis=2)
    q = Rotation.from_euler("z", (a + np.pi / 2).reshape(-1, 1)).as_quat().reshape(len(t), n, 4)
    return pos, q


def write_miluv(folder: Path, seed: int = 0, gap_s: float = 0.0) -> Path:
    """A MILUV experiment folder: timeshift.yaml, ifo00k/{mocap,uwb_range}.csv; ``gap_s``:
    a hole of that many seconds in ifo001's motion capture."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "timeshift.yaml").write_text("timeshift_ns: 1\ntimeshift_s: 1706822508\n")
    t = np.arange(0.2, DURATION_S, 0.01)
    t = t[(t < 3.0) | (t > 3.0 + gap_s)] if gap_s else t
    pos, q = truth(t)
    times = np.arange(0.5, DURATION_S - 0.5, 0.25)
    ranges = _range_rows(times, rng)
    for k in range(3):
        d = folder / f"ifo00{k + 1}"
        d.mkdir(exist_ok=True)
        head = "timestamp,pose.position.x,pose.position.y,pose.position.z," + ",".join(
            f"pose.orientation.{a}" for a in "xyzw"
        )
        rows = [",".join(f"{x:.6f}" for x in (tk, *pos[i, k], *q[i, k])) for i, tk in enumerate(t)]
        (d / "mocap.csv").write_text(head + "\n" + "\n".join(rows) + "\n")
        mine = [r for r in ranges if int(r[1]) // 10 == k + 1 or int(r[2]) // 10 == k + 1]
        body = "\n".join(
            ",".join(f"{x:.6f}" if j != 1 and j != 2 else str(int(x)) for j, x in enumerate(r))
            for r in mine
        )
        (d / "uwb_range.csv").write_text(
            "timestamp,from_id,to_id,range,gt_range,fpp1,fpp2\n" + body + "\n"
        )
    return folder


def _range_rows(times: np.ndarray, rng: np.random.Generator) -> list[tuple[float, ...]]:
    """Tag-to-tag ranges (tags 10 x robot + k) between random pairs, and to an anchor."""
    rows = []
    for tk in times:
        a, b = rng.choice(3, 2, replace=False)
        pos, _ = truth(np.array([tk]))
        d = float(np.linalg.norm(pos[0, a] - pos[0, b]))
        r = d + rng.normal(0.0, 0.05) + (0.4 if rng.random() < 0.1 else 0.0)
        rows.append(
            (
                tk,
                10 * (a + 1) + rng.integers(2),
                10 * (b + 1) + rng.integers(2),
                r,
                d,
                -85.0 + rng.normal(),
                -85.0 + rng.normal(),
            )
        )
        rows.append((tk + 0.01, 10 * (a + 1), 3, 2.0, 2.0, -80.0, -80.0))  # an anchor: not read
    return rows


def write_tiers(bag: Path, seed: int = 0) -> Path:
    """A ROS 2 bag (sqlite3) of the TIERS layout: robots 1, 3, 4 with motion capture
    (turtlebot<k>_cap), calibrated odometry whose orientation never turns (as in the
    repository's bag), UWB nodes 7, 3, 4 on them and node 9 elsewhere."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    rng = np.random.default_rng(seed)
    store = get_typestore(Stores.ROS2_FOXY)
    robots, nodes = (1, 3, 4), (7, 3, 4)
    t = np.arange(0.0, DURATION_S, 0.05)
    pos, q = truth(t)
    with Writer(bag, version=8) as w:
        conns = {}
        for k, r in enumerate(robots):
            conns[("mocap", k)] = w.add_connection(
                f"/vrpn_client_node/turtlebot{r}_cap/pose",
                "geometry_msgs/msg/PoseStamped",
                typestore=store,
            )
            conns[("odom", k)] = w.add_connection(
                f"/cali/turtle0{r}/odom", "nav_msgs/msg/Odometry", typestore=store
            )
        for a, b in ((7, 3), (7, 4), (3, 4), (9, 7)):
            conns[(a, b)] = w.add_connection(
                f"/uwb/tof/n_{a}/n_{b}/distance", "sensor_msgs/msg/Range", typestore=store
            )
        for i, tk in enumerate(t):
            ns = int(tk * 1e9) + 1
            for k in range(3):
                w.write(
                    conns[("mocap", k)],
                    ns,
                    store.serialize_cdr(
                        _pose(store, pos[i, k], q[i, k]), "geometry_msgs/msg/PoseStamped"
                    ),
                )
                w.write(
                    conns[("odom", k)],
                    ns,
                    store.serialize_cdr(
                        _odom(store, pos[i, k] + 0.01, q[0, k]), "nav_msgs/msg/Odometry"
                    ),
                )
            for (a, b), conn in ((p, c) for p, c in conns.items() if isinstance(p[0], int)):
                if a in nodes and b in nodes:
                    d = (
                        np.linalg.norm(pos[i, nodes.index(a)] - pos[i, nodes.index(b)])
                        + 0.3
                        + rng.normal(0, 0.05)
                    )
                else:
                    d = 5.0
                w.write(
                    conn, ns, store.serialize_cdr(_range(store, float(d)), "sensor_msgs/msg/Range")
                )
    return bag


def _header(store: object) -> object:
    T = store.types  # type: ignore[attr-defined]
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="world"
    )


def _pose(store: object, p: np.ndarray, q: np.ndarray) -> object:
    T = store.types  # type: ignore[attr-defined]
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=p[0], y=p[1], z=p[2]),
        orientation=T["geometry_msgs/msg/Quaternion"](x=q[0], y=q[1], z=q[2], w=q[3]),
    )
    return T["geometry_msgs/msg/PoseStamped"](header=_header(store), pose=pose)


def _odom(store: object, p: np.ndarray, q: np.ndarray) -> object:
    T = store.types  # type: ignore[attr-defined]
    stamped = _pose(store, p, q)
    twist = T["geometry_msgs/msg/TwistWithCovariance"](
        twist=T["geometry_msgs/msg/Twist"](
            linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
            angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        ),
        covariance=np.zeros(36),
    )
    pose = T["geometry_msgs/msg/PoseWithCovariance"](pose=stamped.pose, covariance=np.zeros(36))  # type: ignore[attr-defined]
    return T["nav_msgs/msg/Odometry"](
        header=_header(store), child_frame_id="base_link", pose=pose, twist=twist
    )


def _range(store: object, d: float) -> object:
    T = store.types  # type: ignore[attr-defined]
    return T["sensor_msgs/msg/Range"](
        header=_header(store),
        radiation_type=0,
        field_of_view=0.0,
        min_range=0.0,
        max_range=0.0,
        range=d,
    )
