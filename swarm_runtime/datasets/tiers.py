"""TIERS uwb-cooperative-mrs-localization (University of Turku, MIT licence): TurtleBot4
ground robots with UWB nodes, wheel odometry and OptiTrack, in ROS 2 bags (sqlite3),
read with ``rosbags``. Topics:

    /vrpn_client_node/turtlebot<k>_cap/pose  or  /vrpn_client_node/tb0<k>/pose
                                                 geometry_msgs/PoseStamped: ground truth
    /cali/turtle0<k>/odom (else /turtle0<k>/odom) nav_msgs/Odometry: the robot's own
    /uwb/tof/n_<a>/n_<b>/distance                sensor_msgs/Range between UWB nodes a, b
    /vrpn_client_node/chair<...>/pose            tracked obstacles (chairs)

The robots are those with motion capture. Which UWB node rides on which robot is not in
the bag: :func:`node_map` finds it as the assignment whose ranges fit the motion
capture's distances best (in the repository's short bag: nodes 7, 3, 4, 5 on robots 1,
3, 4, 5, as a comment in its scripts says: "uwb 7 is in turtlebot 1"). Times are the
bag's receive times (the odometry of a static robot has zero header stamps).
"""

from __future__ import annotations

import itertools
import re
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from swarm_runtime.datasets.flight import RangeLog, RealFlight, Trajectory
from swarm_runtime.datasets.tables import check_clock
from swarm_runtime.errors import DatasetError

MOCAP = re.compile(r"^/vrpn_client_node/(?:turtlebot(\d+)_cap|tb0*(\d+))/pose$")
CHAIR = re.compile(r"^/vrpn_client_node/(chair[^/]*)/pose$")
ODOM = re.compile(r"^/(cali/)?turtle0*(\d+)/odom$")
UWB = re.compile(r"^/uwb/tof/n_(\d+)/n_(\d+)/distance$")
CHAIR_RADIUS_M, CHAIR_HEIGHT_M = 0.3, 1.0  # a chair as an obstacle cylinder [m]
MAX_GAP_S = 2.0  # [s] a longer silence of a robot's motion capture or odometry
MOTION_STEP_M = 0.05  # [m] a heading from motion: the direction of this much travel
DRIVE_M = 0.5  # [m] a robot that drives this far gets its driving frame
Samples = dict[str, list[tuple[float, Any]]]  # topic -> (receive time [s], message)
RangeTopics = dict[tuple[int, int], tuple[np.ndarray, np.ndarray]]  # (a, b) -> times, ranges


def read_tiers(bag: Path) -> RealFlight:
    """The flight in ROS 2 bag folder ``bag`` (DatasetError if it is not one, or lacks
    motion capture, UWB ranges or odometry)."""
    samples = _messages(bag)
    mocap = {_robot(MOCAP, t): v for t, v in samples.items() if MOCAP.match(t) and v}
    if len(mocap) < 2:
        raise DatasetError(f"{bag}: motion capture of fewer than 2 robots (topics {MOCAP.pattern})")
    robots = sorted(mocap)
    tracks = tuple(
        driving_frame(_pose_track(bag, f"robot {r} motion capture", mocap[r])) for r in robots
    )
    odometry = tuple(_odometry(bag, samples, r) for r in robots)
    uwb = _uwb_topics(samples)
    if not uwb:
        raise DatasetError(f"{bag}: no UWB ranges (topics /uwb/tof/n_<a>/n_<b>/distance)")
    nodes = node_map(tracks, uwb, bag)
    chairs = [
        _pose_track(bag, t, v).positions.mean(axis=0)
        for t, v in samples.items()
        if CHAIR.match(t) and v
    ]
    obstacles = np.array([[c[0], c[1], CHAIR_RADIUS_M, CHAIR_HEIGHT_M] for c in chairs])
    return RealFlight(
        name=f"tiers-{bag.name}",
        source=f"TIERS uwb-cooperative-mrs-localization {bag.name} ({bag}); UWB nodes "
        + ", ".join(f"n_{n} on robot {r}" for r, n in zip(robots, nodes, strict=True)),
        robots=tuple(f"turtlebot{r}" for r in robots),
        mocap=tracks,
        ranges=_ranges(uwb, nodes),
        odometry=odometry,
        obstacles=obstacles.reshape(-1, 4),
    )


def _messages(bag: Path) -> Samples:
    """topic -> [(receive time [s from the bag's start], message)] of the topics read."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_FOXY)
    if not bag.is_dir():
        raise DatasetError(f"{bag}: missing (give a ROS 2 bag folder)")
    if not (bag / "metadata.yaml").is_file():
        raise DatasetError(f"{bag}: not a ROS 2 bag folder (no metadata.yaml in it)")
    wanted = (MOCAP, CHAIR, ODOM, UWB)
    out: Samples = {}
    try:
        with Reader(bag) as reader:
            conns = [c for c in reader.connections if any(p.match(c.topic) for p in wanted)]
            for conn, stamp, raw in reader.messages(connections=conns):
                msg = store.deserialize_cdr(raw, conn.msgtype)
                out.setdefault(conn.topic, []).append(((stamp - reader.start_time) * 1e-9, msg))
    except DatasetError:
        raise
    except Exception as err:  # rosbags raises its own types for every broken part
        raise DatasetError(
            f"{bag}: not a readable ROS 2 bag ({type(err).__name__}: {err})"
        ) from None
    return out


def _uwb_topics(samples: Samples) -> RangeTopics:
    """The UWB topics' (times [s], ranges [m]) by node pair (a, b)."""
    out: RangeTopics = {}
    for topic, v in samples.items():
        m = UWB.match(topic)
        if m is not None and v:
            t = np.array([x[0] for x in v])
            out[(int(m.group(1)), int(m.group(2)))] = (t, np.array([float(x[1].range) for x in v]))
    return out


def _robot(pattern: re.Pattern[str], topic: str) -> int:
    m = pattern.match(topic)
    assert m is not None
    return int(next(g for g in m.groups() if g is not None and g.isdigit()))


def _pose_track(bag: Path, what: str, samples: list[tuple[float, Any]]) -> Trajectory:
    """A trajectory from PoseStamped or Odometry messages (their pose)."""
    t = np.array([s[0] for s in samples])
    poses = [m.pose for _, m in samples]
    poses = [getattr(p, "pose", p) for p in poses]  # Odometry: pose.pose
    p = np.array([[q.position.x, q.position.y, q.position.z] for q in poses])
    q = np.array(
        [[o.orientation.x, o.orientation.y, o.orientation.z, o.orientation.w] for o in poses]
    )
    check_clock(bag, t, MAX_GAP_S, f"{what} time")
    norm = np.linalg.norm(q, axis=1)
    if not np.all(norm > 0.5):
        raise DatasetError(f"{bag}: {what}: an orientation that is not a quaternion")
    return Trajectory(t, p, q / norm[:, None])


def _odometry(bag: Path, samples: Samples, robot: int) -> Trajectory:
    """Robot ``robot``'s own odometry: the calibrated topic if it has messages."""
    for topic in (f"/cali/turtle0{robot}/odom", f"/turtle0{robot}/odom"):
        if samples.get(topic):
            return heading_from_motion(_pose_track(bag, topic, samples[topic]))
    raise DatasetError(
        f"{bag}: no odometry of robot {robot} (/cali/turtle0{robot}/odom or /turtle0{robot}/odom)"
    )


def driving_frame(track: Trajectory) -> Trajectory:
    """The motion capture turned into the robot's own body frame: a rigid body's markers
    need not point where the robot drives (measured in the short bag: 26 degrees on
    turtlebot1), and the robot's odometry and camera look along its driving direction.
    The yaw offset is the median angle between the direction of travel and the rigid
    body's x axis while the robot drives (a differential drive moves along its heading);
    a robot that drives less than DRIVE_M keeps the rigid body's frame."""
    t = np.arange(track.span_s[0], track.span_s[1], 0.1)
    if t.size < 3:
        return track
    P = track.poses_at(t)
    step = np.diff(P[:, :2, 3], axis=0)
    moving = np.linalg.norm(step, axis=1) > 0.01  # [m per 0.1 s]
    if np.linalg.norm(step[moving], axis=1).sum() < DRIVE_M:
        return track
    yaw = np.arctan2(P[:-1, 1, 0], P[:-1, 0, 0])
    offset = np.angle(np.exp(1j * (np.arctan2(step[:, 1], step[:, 0]) - yaw))[moving])
    turn = Rotation.from_rotvec([0.0, 0.0, float(np.median(offset))])
    q = (Rotation.from_quat(track.quaternions) * turn).as_quat()
    return Trajectory(track.times_s, track.positions, q)


def heading_from_motion(track: Trajectory) -> Trajectory:
    """The odometry with headings along its own motion where its orientation never turns
    while the robot drives (the repository's calibrated odometry republishes positions
    with the first orientation): a differential drive moves along its heading, so the
    heading is the direction of the last MOTION_STEP_M of travel, held while it stands
    still, and before it first moves its first such heading."""
    yaw = _yaw(track.quaternions)
    travel = np.linalg.norm(track.positions[-1, :2] - track.positions[0, :2])
    if travel < MOTION_STEP_M or np.ptp(np.unwrap(yaw)) > np.deg2rad(1.0):
        return track
    heading = np.full(len(yaw), np.nan)
    anchor = 0
    for k in range(1, len(yaw)):
        step = track.positions[k, :2] - track.positions[anchor, :2]
        if np.linalg.norm(step) >= MOTION_STEP_M:
            heading[k], anchor = np.arctan2(step[1], step[0]), k
    known = np.flatnonzero(np.isfinite(heading))
    heading[: known[0]] = heading[known[0]]
    for k in range(known[0] + 1, len(heading)):
        if not np.isfinite(heading[k]):
            heading[k] = heading[k - 1]
    half = heading / 2.0
    q = np.stack([np.zeros_like(half), np.zeros_like(half), np.sin(half), np.cos(half)], axis=1)
    return Trajectory(track.times_s, track.positions, q)


def _yaw(q: np.ndarray) -> np.ndarray:
    """(M, 4) x, y, z, w -> (M,) yaw [rad]."""
    x, y, z, w = q.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def node_map(tracks: tuple[Trajectory, ...], uwb: RangeTopics, bag: Path) -> tuple[int, ...]:
    """The UWB node of each robot: the one-to-one assignment whose ranges fit the motion
    capture's distances best (the median absolute error after the assignment's own median
    bias), over the pairs of robots it ranges."""
    nodes = sorted({n for pair in uwb for n in pair})
    if len(nodes) < len(tracks):
        raise DatasetError(f"{bag}: {len(nodes)} UWB nodes for {len(tracks)} robots")
    err = {
        (a, b, i, j): _range_errors(t, r, tracks[i], tracks[j])
        for (a, b), (t, r) in uwb.items()
        for i, j in itertools.permutations(range(len(tracks)), 2)
    }
    best, best_cost = None, np.inf
    for combo in itertools.permutations(nodes, len(tracks)):
        pairs = itertools.combinations(range(len(tracks)), 2)
        found = [
            err.get((combo[i], combo[j], i, j), err.get((combo[j], combo[i], j, i)))
            for i, j in pairs
        ]
        e = [x for x in found if x is not None and x.size]
        if len(e) < len(tracks) - 1:
            continue
        every = np.concatenate(e)
        cost = float(np.median(np.abs(every - np.median(every))))
        if cost < best_cost:
            best, best_cost = combo, cost
    if best is None:
        raise DatasetError(f"{bag}: the UWB ranges do not connect the robots with motion capture")
    return tuple(int(n) for n in best)


def _range_errors(t: np.ndarray, r: np.ndarray, a: Trajectory, b: Trajectory) -> np.ndarray:
    """Ranges (R,) [m] at times (R,) [s] minus the distance between two trajectories, at
    the times both cover."""
    lo, hi = max(a.span_s[0], b.span_s[0]), min(a.span_s[1], b.span_s[1])
    inside = (t >= lo) & (t <= hi)
    if not inside.any():
        return np.zeros(0)
    d = np.linalg.norm(a.poses_at(t[inside])[:, :3, 3] - b.poses_at(t[inside])[:, :3, 3], axis=1)
    out: np.ndarray = r[inside] - d
    return out


def _ranges(uwb: RangeTopics, nodes: tuple[int, ...]) -> RangeLog:
    """Every range between two robots' nodes, once for each robot (both ends know it)."""
    robot = {n: k for k, n in enumerate(nodes)}
    rows = []
    for (a, b), (times, ranges) in uwb.items():
        if a in robot and b in robot:
            for t, r in zip(times, ranges, strict=True):
                if np.isfinite(r) and r > 0:
                    rows += [(t, robot[a], robot[b], r), (t, robot[b], robot[a], r)]
    rows.sort()
    arr = np.array(rows, dtype=float).reshape(-1, 4)
    none = np.full(len(arr), np.nan)
    return RangeLog(
        arr[:, 0],
        arr[:, 1].astype(np.int64),
        arr[:, 2].astype(np.int64),
        arr[:, 3],
        none,
        none.copy(),
    )
