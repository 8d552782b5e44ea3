"""Wire schema: every message that crosses Zenoh, encoded with msgpack, versioned, validated.

Each payload is a msgpack array ``[SCHEMA_VERSION, KIND, ...fields]``. :func:`decode`
checks the size limit *before* unpacking, then the version, the kind, every size, every
id range and that every number is finite, and raises :class:`MessageError` otherwise;
subscribers drop and count such payloads.

The agent-to-agent messages (PVO, poses, state: the communication load) come in three
:class:`WireEncoding` s, told apart by the kind byte (message kind + 16 x encoding code):

- ``float64``: every number as little-endian float64 (the reference);
- ``float32``: the same fields as float32 (schema 1's layout);
- ``compact`` (default): what the receivers use, in the number formats of
  :mod:`swarm_runtime.wire.quantization`. PVO: 6 x float16. Poses: target ids and the
  ``observed`` flags as bit masks; positions and variances of the *observed* targets
  only, since only those become factors at the receiver (``estimator.local.Share``); the
  UWB range to every target. State: ids as a bit mask, the yaw of each rotation only
  (decoded as the rotation vector [0, 0, yaw]), since the receiver levels the borrowed
  view (``estimator.relocalize.level``), positions and variances. Lengths are 12-bit
  fixed point with one step of 2**e mm per message, yaw int16 in 2**-13 rad, variances
  uint8 log2 codes.

The simulator feed, truth, telemetry and control have one layout each (float32/float64
raw arrays as below). Numeric arrays always travel as little-endian raw bytes.

Frames: ``pvo`` is the body-frame increment dT_i = inv(T_w_i(t-1)) T_w_i(t) as
[rotation vector (3) rad, translation (3) m]; ``PosesMsg.t`` are t_i_j [m; sender's body
frame]; bearings are unit vectors in the observer's body frame.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum
from functools import partial
from typing import Any

import msgpack
import numpy as np

from estimator.geometry import so3_exp
from swarm_runtime.errors import MessageError
from swarm_runtime.wire import quantization as qz

log = logging.getLogger(__name__)

SCHEMA_VERSION = 2  # 2: the wire encodings (kind + 16 x encoding code)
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

F16 = np.dtype("<f2")
F32 = np.dtype("<f4")
F64 = np.dtype("<f8")
I16 = np.dtype("<i2")
U8 = np.dtype("u1")
F16_MAX = float(np.finfo(np.float16).max)


class WireEncoding(StrEnum):
    """How the agent-to-agent messages (PVO, poses, state) carry their numbers."""

    COMPACT = "compact"
    FLOAT32 = "float32"
    FLOAT64 = "float64"


ENCODING_CODE = {WireEncoding.FLOAT32: 0, WireEncoding.FLOAT64: 1, WireEncoding.COMPACT: 2}
_FLOAT_DTYPE: dict[WireEncoding, np.dtype] = {WireEncoding.FLOAT32: F32, WireEncoding.FLOAT64: F64}


def kind_code(kind: int, encoding: WireEncoding) -> int:
    """The kind byte of an agent-to-agent message kind in ``encoding``."""
    return kind + 16 * ENCODING_CODE[encoding]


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
    """An agent's front-end relative positions with variances (agent -> agents).

    Decoded from the compact encoding, ``t`` and ``var`` are NaN for the targets that
    are not ``observed``: that encoding sends only what receivers turn into factors.
    """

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
    # cumulative realtime frames cut short by the next one, or finished over a period late
    deadline_misses: int = 0
    # cumulative PGO frames finished without it: not the agent's turn, behind, short of time
    pgo_skipped: int = 0


@dataclass(frozen=True)
class ControlMsg:
    """Run control from the world: ``end`` tells every agent to shut down."""

    command: str
    frame: int = 0


@dataclass(frozen=True)
class StateMsg:
    """An agent's full relative poses, sent once a second and when a neighbour (re)joins,
    so that a restarted or late agent can initialize without ground truth.

    Decoded from the compact encoding, ``rotvec`` is [0, 0, yaw]: the yaw of each rotation.
    """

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


def encode(msg: Message, encoding: WireEncoding = WireEncoding.COMPACT) -> bytes:
    """Encode a message to its wire bytes.

    ``encoding`` applies to :class:`PvoMsg`, :class:`PosesMsg` and :class:`StateMsg`; the
    other messages have one layout. The float encodings send non-finite numbers, and
    receivers reject the message. Compact has no code for them: a non-finite PVO travels as
    float16 NaN/inf (rejected the same way); a target with a non-finite position or
    variance is sent as not observed (poses) or left out (state), with a warning. Compact
    raises ValueError for target ids that are not strictly increasing in [0, 64).
    """
    v = SCHEMA_VERSION
    if isinstance(msg, PvoMsg | PosesMsg | StateMsg):
        return _pack([v, *_agent_fields(msg, encoding)])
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
                msg.pgo_skipped,
            ]
        )
    if isinstance(msg, ControlMsg):
        return _pack([v, KIND_CONTROL, msg.command, msg.frame])
    raise TypeError(f"not a message: {type(msg).__name__}")


def _agent_fields(msg: PvoMsg | PosesMsg | StateMsg, encoding: WireEncoding) -> list[Any]:
    """[kind byte, frame, drone, ...] of an agent-to-agent message."""
    base = KIND_PVO if isinstance(msg, PvoMsg) else KIND_POSES
    base = KIND_STATE if isinstance(msg, StateMsg) else base
    head: list[Any] = [kind_code(base, encoding), msg.frame, msg.drone]
    if encoding is WireEncoding.COMPACT:
        return head + _compact_fields(msg)
    dt = _FLOAT_DTYPE[encoding]
    if isinstance(msg, PvoMsg):
        return [*head, _arr(msg.pvo, dt)]
    ids = [int(i) for i in msg.ids]
    if isinstance(msg, StateMsg):
        return [*head, ids, _arr(msg.rotvec, dt), _arr(msg.t, dt), _arr(msg.var, dt)]
    observed = np.asarray(msg.observed, dtype=bool)
    return [
        *head,
        ids,
        _arr(msg.t, dt),
        _arr(msg.var, dt),
        np.packbits(observed).tobytes(),
        int(observed.size),
        _arr(msg.ranges_m, dt),
    ]


def _finite_rows(msg: PosesMsg | StateMsg, *arrays: np.ndarray) -> np.ndarray:
    """(K,) bool: targets whose rows in every (K, ...) array are finite (warns otherwise)."""
    ok = np.ones(arrays[0].shape[0], dtype=bool)
    for a in arrays:
        ok &= np.isfinite(a).all(axis=tuple(range(1, a.ndim)))
    if not ok.all():
        log.warning(
            "drone %d frame %d: %d target(s) with non-finite numbers left out of the compact "
            "%s message",
            msg.drone,
            msg.frame,
            int((~ok).sum()),
            type(msg).__name__,
        )
    return ok


def _increasing_ids(ids: np.ndarray) -> np.ndarray:
    out = np.asarray(ids, dtype=np.int64).reshape(-1)
    if out.size and (out[0] < 0 or out[-1] >= MAX_DRONES or np.any(np.diff(out) <= 0)):
        raise ValueError(f"compact encoding: ids must be strictly increasing in [0, {MAX_DRONES})")
    return out


def _per_target(a: np.ndarray, k: int, fill: float, name: str) -> np.ndarray:
    """A (K,) per-target field, or (K,) of ``fill`` where it is not given (size 0)."""
    out = np.asarray(a, dtype=float).reshape(-1)
    if out.size not in (0, k):
        raise ValueError(f"{name} must have 0 or {k} entries, got {out.size}")
    return out if out.size else np.full(k, fill)


def _compact_fields(msg: PvoMsg | PosesMsg | StateMsg) -> list[Any]:
    """The fields after [kind, frame, drone] in the compact encoding."""
    if isinstance(msg, PvoMsg):
        pvo = np.asarray(msg.pvo, dtype=float)
        return [_arr(np.where(np.isfinite(pvo), np.clip(pvo, -F16_MAX, F16_MAX), pvo), F16)]
    ids = _increasing_ids(msg.ids)
    k = ids.size
    t = np.asarray(msg.t, dtype=float).reshape(k, 3)
    var = np.asarray(msg.var, dtype=float).reshape(k)
    if isinstance(msg, StateMsg):
        rotvec = np.asarray(msg.rotvec, dtype=float).reshape(k, 3)
        ok = _finite_rows(msg, rotvec, t, var)
        R = so3_exp(rotvec[ok])
        exp = qz.length_step_exp(t[ok], np.zeros(0))
        return [
            qz.mask_of_ids(ids[ok]),
            exp,
            qz.angles_to_i16(np.arctan2(R[:, 1, 0], R[:, 0, 0])).tobytes(),
            qz.pack_positions(t[ok], qz.length_step_m(exp)),
            qz.var_to_u8(var[ok]).tobytes(),
        ]
    observed = _per_target(msg.observed, k, 0.0, "observed").astype(bool)
    ranges = _per_target(msg.ranges_m, k, -1.0, "ranges_m")
    observed &= _finite_rows(msg, np.where(observed[:, None], t, 0.0), np.where(observed, var, 0.0))
    t_obs, var_obs = t[observed], var[observed]
    exp = qz.length_step_exp(t_obs, ranges[np.isfinite(ranges) & (ranges >= 0)])
    step = qz.length_step_m(exp)
    return [
        qz.mask_of_ids(ids),
        qz.mask_of_flags(observed),
        exp,
        qz.pack_positions(t_obs, step),
        qz.var_to_u8(var_obs).tobytes(),
        qz.pack_ranges(ranges, step),
    ]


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
    n = math.prod(shape)
    if len(b) != n * dtype.itemsize:
        raise MessageError(f"{name}: {len(b)} bytes, expected {n * dtype.itemsize} for {shape}")
    a = np.frombuffer(b, dtype=dtype).reshape(shape)
    if a.dtype.kind == "f" and not np.isfinite(a).all():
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


def _frame_drone(f: list[Any]) -> tuple[int, int]:
    return _int(f[2], "frame", 0, 2**31), _int(f[3], "drone", 0, MAX_DRONES - 1)


def _decode_pvo(f: list[Any], dtype: np.dtype) -> PvoMsg:
    _expect(f, 5, "pvo")
    frame, drone = _frame_drone(f)
    return PvoMsg(frame, drone, _array(f[4], dtype, (6,), "pvo").astype(float))


def _decode_poses(f: list[Any], dtype: np.dtype) -> PosesMsg:
    _expect(f, 10, "poses")
    ids = _ids(f[4], "ids", MAX_DRONES)
    k, size = len(ids), dtype.itemsize
    n_obs = _int(f[8], "observed count", 0, k)
    if n_obs not in (0, k) or not isinstance(f[7], bytes) or len(f[7]) != (n_obs + 7) // 8:
        raise MessageError(f"observed must be a packed bit field of 0 or {k} flags")
    observed = np.unpackbits(np.frombuffer(f[7], dtype=np.uint8), count=n_obs).astype(bool)
    if not isinstance(f[9], bytes) or len(f[9]) not in (0, size * k):
        raise MessageError(f"ranges_m must be 0 or {k} {dtype.name} values")
    ranges = _array(f[9], dtype, (len(f[9]) // size,), "ranges_m").astype(float)
    return PosesMsg(
        *_frame_drone(f),
        ids=ids,
        t=_array(f[5], dtype, (k, 3), "t").astype(float),
        var=_array(f[6], dtype, (k,), "var").astype(float),
        observed=observed,
        ranges_m=ranges,
    )


def _mask_ids(x: Any) -> np.ndarray:
    return qz.ids_of_mask(_int(x, "ids mask", 0, 2**MAX_DRONES - 1))


def _step(x: Any) -> float:
    return qz.length_step_m(_int(x, "step exponent", 0, qz.MAX_STEP_EXP))


def _packed(b: Any, n: int, name: str, unpack: Callable[[bytes, int], np.ndarray]) -> np.ndarray:
    """``n`` bit-packed length codes decoded by ``unpack``, or MessageError."""
    if not isinstance(b, bytes) or len(b) != qz.packed_size(n):
        raise MessageError(f"{name} must be {n} packed {qz.LENGTH_BITS}-bit codes")
    try:
        return unpack(b, n)
    except ValueError as err:
        raise MessageError(f"{name}: {err}") from None


def _decode_pvo_compact(f: list[Any]) -> PvoMsg:
    _expect(f, 5, "pvo")
    frame, drone = _frame_drone(f)
    return PvoMsg(frame, drone, _array(f[4], F16, (6,), "pvo").astype(float))


def _decode_poses_compact(f: list[Any]) -> PosesMsg:
    _expect(f, 10, "poses")
    ids = _mask_ids(f[4])
    k = ids.size
    observed = qz.flags_of_mask(_int(f[5], "observed mask", 0, 2**k - 1), k)
    step, m = _step(f[6]), int(observed.sum())
    t, var = np.full((k, 3), np.nan), np.full(k, np.nan)
    t[observed] = _packed(f[7], 3 * m, "t", partial(qz.unpack_positions, step=step)).reshape(m, 3)
    var[observed] = qz.var_of_u8(_array(f[8], U8, (m,), "var"))
    ranges = _packed(f[9], k, "ranges_m", partial(qz.unpack_ranges, step=step))
    return PosesMsg(*_frame_drone(f), ids, t, var, observed, ranges)


def _decode_telemetry(f: list[Any]) -> TelemetryMsg:
    if len(f) not in (14, 15):  # 14: written before pgo_skipped (older recordings)
        raise MessageError(f"telemetry message has {len(f)} fields, expected 15")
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
        pgo_skipped=_int(f[14], "pgo_skipped", 0, 2**62) if len(f) > 14 else 0,
    )


def _decode_state(f: list[Any], dtype: np.dtype) -> StateMsg:
    _expect(f, 8, "state")
    ids = _ids(f[4], "ids", MAX_DRONES)
    k = len(ids)
    return StateMsg(
        *_frame_drone(f),
        ids=ids,
        rotvec=_array(f[5], dtype, (k, 3), "rotvec").astype(float),
        t=_array(f[6], dtype, (k, 3), "t").astype(float),
        var=_array(f[7], dtype, (k,), "var").astype(float),
    )


def _decode_state_compact(f: list[Any]) -> StateMsg:
    _expect(f, 9, "state")
    ids = _mask_ids(f[4])
    k, step = ids.size, _step(f[5])
    rotvec = np.zeros((k, 3))
    rotvec[:, 2] = _array(f[6], I16, (k,), "yaw") * qz.ANGLE_STEP_RAD
    return StateMsg(
        *_frame_drone(f),
        ids=ids,
        rotvec=rotvec,
        t=_packed(f[7], 3 * k, "t", partial(qz.unpack_positions, step=step)).reshape(k, 3),
        var=qz.var_of_u8(_array(f[8], U8, (k,), "var")),
    )


def _decode_control(f: list[Any]) -> ControlMsg:
    _expect(f, 4, "control")
    if f[2] not in ("end",):
        raise MessageError(f"unknown control command {f[2]!r}")
    return ControlMsg(command=f[2], frame=_int(f[3], "frame", 0, 2**31))


_DECODERS: dict[int, Callable[[list[Any]], Message]] = {
    KIND_SENSORS: _decode_sensors,
    KIND_TRUTH: _decode_truth,
    KIND_TELEMETRY: _decode_telemetry,
    KIND_CONTROL: _decode_control,
    kind_code(KIND_PVO, WireEncoding.COMPACT): _decode_pvo_compact,
    kind_code(KIND_POSES, WireEncoding.COMPACT): _decode_poses_compact,
    kind_code(KIND_STATE, WireEncoding.COMPACT): _decode_state_compact,
}
_DECODERS |= {
    kind_code(kind, enc): partial(dec, dtype=dt)
    for enc, dt in _FLOAT_DTYPE.items()
    for kind, dec in (
        (KIND_PVO, _decode_pvo),
        (KIND_POSES, _decode_poses),
        (KIND_STATE, _decode_state),
    )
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
