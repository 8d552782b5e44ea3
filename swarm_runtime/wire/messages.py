"""Every message that crosses Zenoh, declared once: fields, shapes, units, frames, layout.

Each message is a frozen dataclass whose fields are declared with
:func:`~swarm_runtime.wire.fields.declare` (doc, codec, unit, frame, shape). The wire
codec (:mod:`swarm_runtime.wire.codec`: ``encode`` / ``decode``), the validation of every
received payload and the recording's schema all derive from these declarations; the
compact layouts of the agent-to-agent messages are in :mod:`swarm_runtime.wire.compact`.

Frames: ``pvo`` is the body-frame increment dT_i = inv(T_w_i(t-1)) T_w_i(t) as
[rotation vector (3) rad, translation (3) m]; ``PosesMsg.t`` are t_i_j [m; sender's body
frame]; bearings are unit vectors in the observer's body frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, StrEnum

import numpy as np

from swarm_runtime.wire.fields import (
    COUNT,
    DRONE,
    F16,
    F32,
    F64,
    FRAME,
    I16,
    MAX_DETECTIONS,
    Array,
    CommCounts,
    Flags,
    Ids,
    Labels,
    Real,
    Text,
    declare,
)


class Kind(IntEnum):
    """The kind number of each message (the second element of every payload)."""

    SENSORS = 1
    TRUTH = 2
    PVO = 3
    POSES = 4
    TELEMETRY = 5
    CONTROL = 6
    STATE = 7


class WireEncoding(StrEnum):
    """How the agent-to-agent messages (PVO, poses, state) carry their numbers."""

    COMPACT = "compact"
    FLOAT32 = "float32"
    FLOAT64 = "float64"


# Physical bounds of what a message may say (declared with the fields below; a decoded
# value outside them is rejected, never propagated into an estimate). Generous for any
# swarm of drones, tight enough that an absurd value cannot poison a solve.
MAX_POSITION_M = 5_000.0  # [m] a relative or world position
MAX_RANGE_M = 1_000.0  # [m] a UWB range
MAX_STEP_M = 100.0  # [m] one frame's translation (1 km/s at 10 Hz)
MAX_VAR_M2 = 1e6  # [m^2] a position variance (1 km standard deviation)
MAX_TIME_S = 1e7  # [s] simulated time (about 115 days)
MAX_LATENCY_MS = 1e7  # [ms]
MAX_AGE_MS = 32_767  # [ms] ages at use are reported up to this (int16)
# each component of a rotation vector of norm <= pi, with room for the compact yaw's
# rounding (2**-13 rad) and float32's [rad]
ANGLE_MAX = float(np.pi) + 1e-3
INCREMENT = (  # [rad, m]
    (-ANGLE_MAX,) * 3 + (-MAX_STEP_M,) * 3,
    (ANGLE_MAX,) * 3 + (MAX_STEP_M,) * 3,
)
POSITION = (-MAX_POSITION_M, MAX_POSITION_M)
VARIANCE = (0.0, MAX_VAR_M2)
ROTVEC = (-ANGLE_MAX, ANGLE_MAX)

ENCODING_CODE = {WireEncoding.FLOAT32: 0, WireEncoding.FLOAT64: 1, WireEncoding.COMPACT: 2}
FLOAT_DTYPE: dict[WireEncoding, np.dtype] = {WireEncoding.FLOAT32: F32, WireEncoding.FLOAT64: F64}


@dataclass(frozen=True)
class SensorsMsg:
    """One frame of drone ``drone``'s sensors (simulator -> agent)."""

    frame: int = declare("frame index k", FRAME)
    time_s: float = declare("k / rate_hz", Real(), "s", bound=(0.0, MAX_TIME_S))
    drone: int = declare("the observer i", DRONE)
    pvo: np.ndarray = declare(
        "body-frame increment dT_i", Array((6,), F64), "rotvec rad, t m", "", (6,),
        bound=INCREMENT,
    )  # fmt: skip
    range_ids: np.ndarray = declare("int, drones ranged by UWB", Ids("K"), shape=("K",))
    ranges_m: np.ndarray = declare(
        "UWB ranges", Array(("K",), F32), "m", shape=("K",), bound=(0.0, MAX_RANGE_M)
    )
    bearings: np.ndarray = declare(
        "anonymous unit bearings", Array(("D", 3), F32), "", "observer body frame", ("D", 3),
        bound=(-1.001, 1.001),
    )  # fmt: skip
    heard_ids: np.ndarray = declare(
        "int, the drones within radio range this frame (network.radio_range_m), the observer "
        "itself included; (0,) = no radio range, every drone heard, and then left out of the "
        "payload (as older writers sent it)",
        Ids("H"), shape=("H",), optional=True, factory=lambda: np.zeros(0, dtype=np.int64),
    )  # fmt: skip


@dataclass(frozen=True)
class TruthMsg:
    """Ground truth of one frame (simulator -> recorder only, never to agents)."""

    frame: int = declare("frame index k", FRAME)
    time_s: float = declare("k / rate_hz", Real(), "s", bound=(0.0, MAX_TIME_S))
    poses_w: np.ndarray = declare(
        "true poses T_W_i", Array(("N", 6), F64), "rotvec rad, position m", "world", ("N", 6),
        bound=((-ANGLE_MAX,) * 3 + (-1e6,) * 3, (ANGLE_MAX,) * 3 + (1e6,) * 3),
    )  # fmt: skip
    labels: tuple[np.ndarray, ...] = declare(
        "N lists (D_i,) int, true id of each detection of drone i, -1 = fake", Labels("N")
    )


@dataclass(frozen=True)
class PvoMsg:
    """An agent's odometry increment for one frame (agent -> agents)."""

    frame: int = declare("frame index k", FRAME)
    drone: int = declare("the sender i", DRONE)
    pvo: np.ndarray = declare(
        "odometry increment", Array((6,)), "rotvec rad, t m", "sender body frame at k-1", (6,),
        bound=INCREMENT,
    )  # fmt: skip


@dataclass(frozen=True)
class PosesMsg:
    """An agent's front-end relative positions with variances (agent -> agents).

    Decoded from the compact encoding, ``t`` and ``var`` are NaN for the targets that
    are not ``observed``: that encoding sends only what receivers turn into factors.
    """

    frame: int = declare("frame index k", FRAME)
    drone: int = declare("the sender i", DRONE)
    ids: np.ndarray = declare("int, targets j", Ids("K"), shape=("K",))
    t: np.ndarray = declare(
        "front-end t_i_j", Array(("K", 3)), "m", "sender body frame", ("K", 3), bound=POSITION
    )
    var: np.ndarray = declare(
        "isotropic variance", Array(("K",)), "m^2", shape=("K",), bound=VARIANCE
    )
    observed: np.ndarray = declare(
        "bool, target matched to a detection this frame; (0,) = not given",
        Flags("K"),
        shape=("K?",),
        factory=lambda: np.zeros(0, dtype=bool),
    )
    ranges_m: np.ndarray = declare(
        "the sender's UWB range to each target, -1 = none; (0,) = not given",
        Array(("K?",)),
        "m",
        shape=("K?",),
        factory=lambda: np.zeros(0, dtype=np.float32),
        bound=(-1.0, MAX_RANGE_M),
    )
    bearings: np.ndarray = declare(
        "the sender's anonymous detection bearings, sent only while it still initializes a "
        "neighbour (estimator.init coarse or unknown: the cold start); (0, 3) = not sent, "
        "and then left out of the payload",
        Array(("D", 3), F16), "", "sender body frame", ("D", 3),
        optional=True, factory=lambda: np.zeros((0, 3)), bound=(-1.001, 1.001),
    )  # fmt: skip


@dataclass(frozen=True)
class TelemetryMsg:
    """What an agent reports about one frame (agent -> recorder/world; not comm load).

    The counters (declared with a frames.csv ``column``) are the agent's
    :class:`agents.core.AgentCounters`; the recorder writes each to frames.csv and the
    report to metrics.json ``reliability``, from these declarations. ``cpu_ms`` has a
    column but no ``metric``: a measurement of the frame, not a counter (the report takes
    its percentiles, ``cpu_ms_per_agent_frame``).
    """

    frame: int = declare("frame index k", FRAME)
    drone: int = declare("the observer i", DRONE)
    t_est: np.ndarray = declare(
        "estimated t_i_j for every j, 0 for i", Array(("N", 3), F64), "m", "i's body frame",
        ("N", 3), bound=POSITION,
    )  # fmt: skip
    var: np.ndarray = declare(
        "isotropic variance of t_est, 0 for i", Array(("N",), F32), "m^2", shape=("N",),
        bound=VARIANCE,
    )  # fmt: skip
    assignment: np.ndarray = declare(
        "int, detection matched to each j, -1 = none",
        Array(("N",), I16, lo=-1, hi=MAX_DETECTIONS - 1),
        shape=("N",),
    )
    latency_ms: float = declare(
        "compute time of the frame", Real(), "ms", bound=(0.0, MAX_LATENCY_MS)
    )
    comm: dict[str, list[int]] = declare(
        "topic -> [tx bytes, tx msgs, rx bytes, rx msgs] of the frame",
        CommCounts(),
        factory=dict,
    )
    rejected: int = declare(
        "malformed payloads dropped (cumulative)",
        COUNT, column="rejected", metric="rejected", default=0,
    )  # fmt: skip
    missing: int = declare(
        "neighbours with stale odometry (not heard for a while)",
        COUNT, column="stale", metric="stale_frames", level=True, default=0,
    )  # fmt: skip
    dropped: int = declare(
        "messages dropped by injected faults on receipt (cumulative)",
        COUNT, column="dropped", metric="dropped_injected", default=0,
    )  # fmt: skip
    late: int = declare(
        "neighbour messages that came after their frame (cumulative)",
        COUNT, column="late", metric="late", default=0,
    )  # fmt: skip
    deadline_misses: int = declare(
        "realtime frames cut short by the next one or finished more than a period after "
        "their sensors arrived (cumulative)",
        COUNT, column="deadline_misses", metric="deadline_misses", default=0,
    )  # fmt: skip
    pgo_skipped: int = declare(
        "PGO frames finished without it: not the agent's turn, behind, or short of time "
        "(cumulative)",
        COUNT, column="pgo_skipped", metric="pgo_skipped", default=0, optional=True,
    )  # fmt: skip
    out_of_bounds: int = declare(
        "payloads with a value outside its physical bounds, or for a frame outside the run "
        "or too far ahead (cumulative)",
        COUNT, column="out_of_bounds", metric="out_of_bounds", default=0, optional=True,
    )  # fmt: skip
    overflow: int = declare(
        "early messages dropped, oldest first: the buffer of messages for frames not "
        "started yet was full (cumulative)",
        COUNT, column="overflow", metric="overflow", default=0, optional=True,
    )  # fmt: skip
    quarantined: int = declare(
        "messages ignored from quarantined neighbours (cumulative)",
        COUNT, column="quarantined", metric="quarantined", default=0, optional=True,
    )  # fmt: skip
    failures: int = declare(
        "frames whose matcher or PGO failed, ended with the prior (cumulative)",
        COUNT, column="failures", metric="failures", default=0, optional=True,
    )  # fmt: skip
    quarantine: int = declare(
        "neighbours quarantined now",
        COUNT, column="quarantine", metric="quarantine_frames", level=True, default=0,
        optional=True,
    )  # fmt: skip
    delayed: int = declare(
        "messages the emulated network held back, faults.delay (cumulative)",
        COUNT, column="delayed", metric="delayed", default=0, optional=True,
    )  # fmt: skip
    reordered: int = declare(
        "messages delivered after a later one of the same sender and topic (cumulative)",
        COUNT, column="reordered", metric="reordered", default=0, optional=True,
    )  # fmt: skip
    throttled: int = declare(
        "messages the sender's emulated rate cap dropped, faults.rate_cap (cumulative)",
        COUNT, column="throttled", metric="throttled", default=0, optional=True,
    )  # fmt: skip
    coasted: int = declare(
        "realtime frames finished without matching or sharing: a newer frame's sensors "
        "had come (cumulative)",
        COUNT, column="coasted", metric="coasted", default=0, optional=True,
    )  # fmt: skip
    pvo_age_ms: np.ndarray = declare(
        "int, age at use of the newest odometry increment of each j used this frame "
        "(fresh or amending), -1 = none",
        Array(("N?",), I16, lo=-1, hi=MAX_AGE_MS), "ms", shape=("N?",), optional=True,
        factory=lambda: np.zeros(0, dtype=np.int64),
    )  # fmt: skip
    share_age_ms: np.ndarray = declare(
        "int, age at use of each j's front end used this frame, -1 = none",
        Array(("N?",), I16, lo=-1, hi=MAX_AGE_MS), "ms", shape=("N?",), optional=True,
        factory=lambda: np.zeros(0, dtype=np.int64),
    )  # fmt: skip
    initializing: int = declare(
        "neighbours not localized yet (the cold start of estimator.init coarse or unknown)",
        COUNT, column="initializing", metric="initializing_frames", level=True, default=0,
        optional=True,
    )  # fmt: skip
    cpu_ms: float = declare(
        "process CPU time the agent spent on the frame, since its previous telemetry "
        "(0 = not measured: an agent's first frame over the network, older writers)",
        Real(), "ms", bound=(0.0, MAX_LATENCY_MS), column="cpu_ms", optional=True,
        default=0.0,
    )  # fmt: skip
    out_of_range: int = declare(
        "neighbour messages dropped because their sender was out of radio range, "
        "network.radio_range_m (cumulative)",
        COUNT, column="out_of_range", metric="out_of_range", default=0, optional=True,
    )  # fmt: skip
    regrouped: int = declare(
        "frames on which i's neighbourhood changed, estimator.max_neighbours (cumulative)",
        COUNT, column="regrouped", metric="regrouped", default=0, optional=True,
    )  # fmt: skip
    tracked: np.ndarray = declare(
        "bool, j is in i's neighbourhood (estimator.max_neighbours): t_est[j] is an "
        "estimate; (0,) = every j",
        Flags("N"), shape=("N?",), optional=True, factory=lambda: np.zeros(0, dtype=bool),
    )  # fmt: skip


def estimated(tel: TelemetryMsg) -> np.ndarray:
    """(N,) bool: the drones j whose ``t_est[j]`` is an estimate (not the observer; with a
    neighbourhood, estimator.max_neighbours, only the drones it tracks)."""
    n = tel.t_est.shape[0]
    out = tel.tracked.astype(bool) if tel.tracked.size == n else np.ones(n, dtype=bool)
    if 0 <= tel.drone < n:
        out[tel.drone] = False
    return out


@dataclass(frozen=True)
class ControlMsg:
    """Run control from the world: ``end`` tells every agent to shut down."""

    command: str = declare("the command", Text(("end",)))
    frame: int = declare("frames published", FRAME, default=0)


@dataclass(frozen=True)
class StateMsg:
    """An agent's full relative poses, sent once a second and when a neighbour (re)joins,
    so that a restarted or late agent can initialize without ground truth.

    Decoded from the compact encoding, ``rotvec`` is [0, 0, yaw]: the yaw of each rotation.
    """

    frame: int = declare("frame index k", FRAME)
    drone: int = declare("the sender i", DRONE)
    ids: np.ndarray = declare("int, targets j", Ids("K"), shape=("K",))
    rotvec: np.ndarray = declare(
        "rotation of each target", Array(("K", 3)), "rad", "sender body frame", ("K", 3),
        bound=ROTVEC,
    )  # fmt: skip
    t: np.ndarray = declare(
        "t_i_j", Array(("K", 3)), "m", "sender body frame", ("K", 3), bound=POSITION
    )
    var: np.ndarray = declare(
        "isotropic position variance", Array(("K",)), "m^2", shape=("K",), bound=VARIANCE
    )


Message = SensorsMsg | TruthMsg | PvoMsg | PosesMsg | TelemetryMsg | ControlMsg | StateMsg
AgentMessage = PvoMsg | PosesMsg | StateMsg

KINDS: dict[type, Kind] = {
    SensorsMsg: Kind.SENSORS,
    TruthMsg: Kind.TRUTH,
    PvoMsg: Kind.PVO,
    PosesMsg: Kind.POSES,
    TelemetryMsg: Kind.TELEMETRY,
    ControlMsg: Kind.CONTROL,
    StateMsg: Kind.STATE,
}
AGENT_KINDS = (Kind.PVO, Kind.POSES, Kind.STATE)  # the ones with the three encodings
