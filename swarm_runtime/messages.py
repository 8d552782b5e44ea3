"""Wire schema: every message that crosses Zenoh, encoded with msgpack, versioned, validated.

Each payload is a msgpack array ``[SCHEMA_VERSION, KIND, ...fields]``; numeric arrays
travel as little-endian raw bytes (float32 for what agents share, float64 for the
simulator's ground truth). :func:`decode` checks the size limit *before* unpacking, then
the version, the kind, every size, every id range and that every number is finite, and
raises :class:`MessageError` otherwise; subscribers drop and count such payloads.

Frames: ``pvo`` is the body-frame increment dT_i = inv(T_w_i(t-1)) T_w_i(t) as
[rotation vector (3) rad, translation (3) m]; ``PosesMsg.t`` are t_i_j [m; sender's body
frame]; bearings are unit vectors in the observer's body frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from swarm_runtime.errors import MessageError

SCHEMA_VERSION = 1
MAX_PAYLOAD_BYTES = 64 * 1024
MAX_DRONES = 64
MAX_DETECTIONS = 256

KIND_SENSORS = 1
KIND_TRUTH = 2
KIND_PVO = 3
KIND_POSES = 4
KIND_TELEMETRY = 5
KIND_CONTROL = 6
KIND_STATE = 7

F32 = np.dtype("<f4")
F64 = np.dtype("<f8")
I16 = np.dtype("<i2")


@dataclass(frozen=True)
class SensorsMsg:
    """One frame of drone ``drone``'s sensors (simulator -> agent)."""

    frame: int
    time_s: float
    drone: int
    pvo: np.ndarray  # (6,) body-frame increment [rotvec rad, t m]
    range_ids: np.ndarray  # (K,) int ids of the ranged drones
    ranges_m: np.ndarray  # (K,) UWB ranges [m]
    bearings: np.ndarray  # (D, 3) anonymous unit bearings [observer body frame]


@dataclass(frozen=True)
class TruthMsg:
    """Ground truth of one frame (simulator -> recorder only, never to agents)."""

    frame: int
    time_s: float
    poses_w: np.ndarray  # (N, 6) [rotvec rad, position m; world frame]
    labels: tuple[np.ndarray, ...]  # per drone (D_i,) true id of each detection, -1 = fake


@dataclass(frozen=True)
class PvoMsg:
    """An agent's odometry increment for one frame (agent -> agents)."""

    frame: int
    drone: int
    pvo: np.ndarray  # (6,) [rotvec rad, t m; sender body frame at t-1]


@dataclass(frozen=True)
class PosesMsg:
    """An agent's optimized relative positions with variances (agent -> agents)."""

    frame: int
    drone: int
    ids: np.ndarray  # (K,) target ids
    t: np.ndarray  # (K, 3) t_i_j [m; sender body frame]
    var: np.ndarray  # (K,) isotropic variance [m^2]
    # (K,) bool: target matched to a detection by the sender this frame; (0,) = not given
    observed: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))
    # (K,) the sender's own UWB range to each target [m], -1 = none; (0,) = not given
    ranges_m: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.float32))


@dataclass(frozen=True)
class TelemetryMsg:
    """What an agent reports about one frame (agent -> recorder/world; not comm load)."""

    frame: int
    drone: int
    t_est: np.ndarray  # (N, 3) estimated t_i_j for every j (row of self is 0) [m]
    var: np.ndarray  # (N,) isotropic variance of t_est [m^2] (0 for self)
    assignment: np.ndarray  # (N,) detection index matched to each j, -1 if none
    latency_ms: float
    comm: dict[str, list[int]] = field(default_factory=dict)  # topic -> [txB, txN, rxB, rxN]
    rejected: int = 0
    missing: int = 0  # neighbours whose odometry is stale (not heard for a while)
    dropped: int = 0  # cumulative messages dropped by injected faults on receipt
    late: int = 0  # cumulative neighbour messages that arrived after their frame
    deadline_misses: int = 0  # cumulative frames cut short because the next one came


@dataclass(frozen=True)
class ControlMsg:
    """Run control from the world: ``end`` tells every agent to shut down."""

    command: str
    frame: int = 0


@dataclass(frozen=True)
class StateMsg:
    """An agent's full relative poses, sent once a second and when a neighbour (re)joins,
    so that a restarted or late agent can initialize without ground truth."""

    frame: int
    drone: int
    ids: np.ndarray  # (K,) target ids
    rotvec: np.ndarray  # (K, 3) rotation of each target in the sender's frame [rad]
    t: np.ndarray  # (K, 3) t_i_j [m; sender body frame]
    var: np.ndarray  # (K,) isotropic position variance [m^2]


Message = SensorsMsg | TruthMsg | PvoMsg | PosesMsg | TelemetryMsg | ControlMsg | StateMsg


def _arr(a: np.ndarray, dtype: np.dtype) -> bytes:
    return np.ascontiguousarray(a, dtype=dtype).tobytes()


def _pack(fields: list[Any]) -> bytes:
    out: bytes = msgpack.packb(fields, use_bin_type=True)
    return out


def encode(msg: Message) -> bytes:
    """Encode a message to its wire bytes."""
    v = SCHEMA_VERSION
    if isinstance(msg, SensorsMsg):
        return _pack(
            [
                v,
                KIND_SENSORS,
                msg.frame,
                msg.time_s,
                msg.drone,
                _arr(msg.pvo, F64),
                [int(i) for i in msg.range_ids],
                _arr(msg.ranges_m, F32),
                _arr(msg.bearings, F32),
            ]
        )
    if isinstance(msg, TruthMsg):
        return _pack(
            [
                v,
                KIND_TRUTH,
                msg.frame,
                msg.time_s,
                _arr(msg.poses_w, F64),
                [[int(x) for x in lab] for lab in msg.labels],
            ]
        )
    if isinstance(msg, PvoMsg):
        return _pack([v, KIND_PVO, msg.frame, msg.drone, _arr(msg.pvo, F32)])
    if isinstance(msg, PosesMsg):
        return _pack(
            [
                v,
                KIND_POSES,
                msg.frame,
                msg.drone,
                [int(i) for i in msg.ids],
                _arr(msg.t, F32),
                _arr(msg.var, F32),
                np.packbits(np.asarray(msg.observed, dtype=bool)).tobytes(),
                int(np.asarray(msg.observed).size),
                _arr(msg.ranges_m, F32),
            ]
        )
    if isinstance(msg, TelemetryMsg):
        return _pack(
            [
                v,
                KIND_TELEMETRY,
                msg.frame,
                msg.drone,
                _arr(msg.t_est, F64),
                _arr(msg.var, F32),
                _arr(msg.assignment, I16),
                float(msg.latency_ms),
                msg.comm,
                msg.rejected,
                msg.missing,
                msg.dropped,
                msg.late,
                msg.deadline_misses,
            ]
        )
    if isinstance(msg, StateMsg):
        return _pack(
            [
                v,
                KIND_STATE,
                msg.frame,
                msg.drone,
                [int(i) for i in msg.ids],
                _arr(msg.rotvec, F32),
                _arr(msg.t, F32),
                _arr(msg.var, F32),
            ]
        )
    if isinstance(msg, ControlMsg):
        return _pack([v, KIND_CONTROL, msg.command, msg.frame])
    raise TypeError(f"not a message: {type(msg).__name__}")


def _int(x: Any, name: str, lo: int, hi: int) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or not lo <= x <= hi:
        raise MessageError(f"{name} must be an int in [{lo}, {hi}], got {x!r}")
    return x


def _float(x: Any, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise MessageError(f"{name} must be a finite number, got {x!r}")
    return float(x)


def _array(b: Any, dtype: np.dtype, shape: tuple[int, ...], name: str) -> np.ndarray:
    if not isinstance(b, bytes):
        raise MessageError(f"{name} must be bytes")
    n = int(np.prod(shape)) if shape else 1
    if len(b) != n * dtype.itemsize:
        raise MessageError(f"{name}: {len(b)} bytes, expected {n * dtype.itemsize} for {shape}")
    a = np.frombuffer(b, dtype=dtype).reshape(shape)
    if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
        raise MessageError(f"{name} holds non-finite numbers")
    return a


def _ids(x: Any, name: str, limit: int) -> np.ndarray:
    if not isinstance(x, list) or len(x) > limit:
        raise MessageError(f"{name} must be a list of at most {limit} ids")
    return np.array([_int(i, name, 0, MAX_DRONES - 1) for i in x], dtype=np.int64)


def _fields(payload: bytes) -> list[Any]:
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise MessageError("payload must be bytes")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise MessageError(f"payload of {len(payload)} bytes exceeds {MAX_PAYLOAD_BYTES}")
    try:
        f = msgpack.unpackb(
            bytes(payload),
            raw=False,
            strict_map_key=True,
            max_bin_len=MAX_PAYLOAD_BYTES,
            max_array_len=4096,
            max_map_len=64,
        )
    except Exception as err:  # msgpack raises several unrelated types
        raise MessageError(f"not msgpack: {type(err).__name__}") from None
    if not isinstance(f, list) or len(f) < 2:
        raise MessageError("payload must be a msgpack array [version, kind, ...]")
    if isinstance(f[0], bool) or not isinstance(f[0], int) or f[0] != SCHEMA_VERSION:
        raise MessageError(f"schema version {f[0]!r}, expected {SCHEMA_VERSION}")
    return f


def _expect(f: list[Any], n: int, kind: str) -> None:
    if len(f) != n:
        raise MessageError(f"{kind} message has {len(f)} fields, expected {n}")


def _decode_sensors(f: list[Any]) -> SensorsMsg:
    _expect(f, 9, "sensors")
    ids = _ids(f[6], "range_ids", MAX_DRONES)
    if not isinstance(f[8], bytes) or len(f[8]) % 12 or len(f[8]) > MAX_DETECTIONS * 12:
        raise MessageError("bearings must be D x 3 float32, D <= 256")
    d = len(f[8]) // 12
    return SensorsMsg(
        frame=_int(f[2], "frame", 0, 2**31),
        time_s=_float(f[3], "time_s"),
        drone=_int(f[4], "drone", 0, MAX_DRONES - 1),
        pvo=_array(f[5], F64, (6,), "pvo"),
        range_ids=ids,
        ranges_m=_array(f[7], F32, (len(ids),), "ranges_m").astype(float),
        bearings=_array(f[8], F32, (d, 3), "bearings").astype(float),
    )


def _decode_truth(f: list[Any]) -> TruthMsg:
    _expect(f, 6, "truth")
    if not isinstance(f[5], list) or not 0 < len(f[5]) <= MAX_DRONES:
        raise MessageError("labels must be one list per drone")
    n = len(f[5])
    labels = []
    for lab in f[5]:
        if not isinstance(lab, list) or len(lab) > MAX_DETECTIONS:
            raise MessageError("labels: each entry must be a list of at most 256 ids")
        labels.append(np.array([_int(x, "label", -1, n - 1) for x in lab], dtype=np.int64))
    return TruthMsg(
        frame=_int(f[2], "frame", 0, 2**31),
        time_s=_float(f[3], "time_s"),
        poses_w=_array(f[4], F64, (n, 6), "poses_w"),
        labels=tuple(labels),
    )


def _decode_pvo(f: list[Any]) -> PvoMsg:
    _expect(f, 5, "pvo")
    return PvoMsg(
        frame=_int(f[2], "frame", 0, 2**31),
        drone=_int(f[3], "drone", 0, MAX_DRONES - 1),
        pvo=_array(f[4], F32, (6,), "pvo").astype(float),
    )


def _decode_poses(f: list[Any]) -> PosesMsg:
    _expect(f, 10, "poses")
    ids = _ids(f[4], "ids", MAX_DRONES)
    k = len(ids)
    n_obs = _int(f[8], "observed count", 0, k)
    if n_obs not in (0, k) or not isinstance(f[7], bytes) or len(f[7]) != (n_obs + 7) // 8:
        raise MessageError(f"observed must be a packed bit field of 0 or {k} flags")
    observed = np.unpackbits(np.frombuffer(f[7], dtype=np.uint8), count=n_obs).astype(bool)
    if not isinstance(f[9], bytes) or len(f[9]) not in (0, 4 * k):
        raise MessageError(f"ranges_m must be 0 or {k} float32 values")
    ranges = _array(f[9], F32, (len(f[9]) // 4,), "ranges_m").astype(float)
    return PosesMsg(
        frame=_int(f[2], "frame", 0, 2**31),
        drone=_int(f[3], "drone", 0, MAX_DRONES - 1),
        ids=ids,
        t=_array(f[5], F32, (k, 3), "t").astype(float),
        var=_array(f[6], F32, (k,), "var").astype(float),
        observed=observed,
        ranges_m=ranges,
    )


def _decode_telemetry(f: list[Any]) -> TelemetryMsg:
    _expect(f, 14, "telemetry")
    if not isinstance(f[4], bytes) or len(f[4]) % 24 or len(f[4]) > MAX_DRONES * 24:
        raise MessageError("t_est must be N x 3 float64")
    n = len(f[4]) // 24
    assignment = _array(f[6], I16, (n,), "assignment").astype(np.int64)
    if np.any((assignment < -1) | (assignment >= MAX_DETECTIONS)):
        raise MessageError(f"assignment must be -1 or a detection index < {MAX_DETECTIONS}")
    comm = f[8]
    if not isinstance(comm, dict) or not all(
        isinstance(k, str)
        and isinstance(v, list)
        and len(v) == 4
        and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v)
        for k, v in comm.items()
    ):
        raise MessageError("comm must map topic -> [txB, txN, rxB, rxN] counts")
    return TelemetryMsg(
        frame=_int(f[2], "frame", 0, 2**31),
        drone=_int(f[3], "drone", 0, MAX_DRONES - 1),
        t_est=_array(f[4], F64, (n, 3), "t_est"),
        var=_array(f[5], F32, (n,), "var").astype(float),
        assignment=assignment,
        latency_ms=_float(f[7], "latency_ms"),
        comm=comm,
        rejected=_int(f[9], "rejected", 0, 2**62),
        missing=_int(f[10], "missing", 0, 2**62),
        dropped=_int(f[11], "dropped", 0, 2**62),
        late=_int(f[12], "late", 0, 2**62),
        deadline_misses=_int(f[13], "deadline_misses", 0, 2**62),
    )


def _decode_state(f: list[Any]) -> StateMsg:
    _expect(f, 8, "state")
    ids = _ids(f[4], "ids", MAX_DRONES)
    k = len(ids)
    return StateMsg(
        frame=_int(f[2], "frame", 0, 2**31),
        drone=_int(f[3], "drone", 0, MAX_DRONES - 1),
        ids=ids,
        rotvec=_array(f[5], F32, (k, 3), "rotvec").astype(float),
        t=_array(f[6], F32, (k, 3), "t").astype(float),
        var=_array(f[7], F32, (k,), "var").astype(float),
    )


def _decode_control(f: list[Any]) -> ControlMsg:
    _expect(f, 4, "control")
    if f[2] not in ("end",):
        raise MessageError(f"unknown control command {f[2]!r}")
    return ControlMsg(command=f[2], frame=_int(f[3], "frame", 0, 2**31))


_DECODERS: dict[int, Callable[[list[Any]], Message]] = {
    KIND_SENSORS: _decode_sensors,
    KIND_TRUTH: _decode_truth,
    KIND_PVO: _decode_pvo,
    KIND_POSES: _decode_poses,
    KIND_TELEMETRY: _decode_telemetry,
    KIND_CONTROL: _decode_control,
    KIND_STATE: _decode_state,
}


def decode(payload: bytes, expect: type | None = None) -> Message:
    """Decode and validate wire bytes; ``expect`` restricts the accepted message type."""
    f = _fields(payload)
    known = isinstance(f[1], int) and not isinstance(f[1], bool)
    dec = _DECODERS.get(f[1]) if known else None
    if dec is None:
        raise MessageError(f"unknown message kind {f[1]!r}")
    msg = dec(f)
    if expect is not None and not isinstance(msg, expect):
        raise MessageError(f"expected {expect.__name__}, got {type(msg).__name__}")
    return msg
