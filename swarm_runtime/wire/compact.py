"""The compact layouts of the agent-to-agent messages (PVO, poses, state).

What the receivers use, in the number formats of :mod:`swarm_runtime.wire.quantization`:

- PVO: 6 x float16 (saturates at +-65504).
- Poses: target ids and the ``observed`` flags as bit masks; positions and variances of
  the *observed* targets only, since only those become factors at the receiver
  (``estimator.local.Share``); the UWB range to every target. Unobserved targets decode
  with NaN positions and variances.
- State: ids as a bit mask, the yaw of each rotation only (decoded as the rotation
  vector [0, 0, yaw]), since the receiver levels the borrowed view
  (``estimator.relocalize.level``), positions and variances.

Lengths are 12-bit fixed point with one step of 2**e mm per message, yaw int16 in 2**-13
rad, variances uint8 log2 codes. Each layout packs the fields after [kind, frame, drone]
and unpacks them into the message's other fields (the codec handles frame and drone).
Compact has no code for a non-finite number: a non-finite PVO travels as float16 NaN/inf
(rejected by the receiver); a target with a non-finite position or variance is sent as
not observed (poses) or left out (state), with a warning.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np

from estimator.geometry import so3_exp
from swarm_runtime.errors import MessageError
from swarm_runtime.wire import quantization as qz
from swarm_runtime.wire.fields import F16, MAX_DRONES, U8, array_of, check_int, raw_bytes
from swarm_runtime.wire.messages import AgentMessage, PosesMsg, PvoMsg, StateMsg

log = logging.getLogger(__name__)

F16_MAX = float(np.finfo(np.float16).max)


@dataclass(frozen=True)
class CompactLayout:
    """pack: message -> the msgpack values after [kind, frame, drone]; unpack: those
    values -> the message's fields it covers (MessageError if malformed); covers: how
    many declared fields after frame and drone it packs (the declared fields after those
    follow in their generic codecs, as in the float encodings)."""

    slots: int
    pack: Callable[[Any], list[Any]]
    unpack: Callable[[list[Any]], dict[str, Any]]
    covers: int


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


def _mask_ids(x: Any) -> np.ndarray:
    return qz.ids_of_mask(check_int(x, "ids mask", 0, 2**MAX_DRONES - 1))


def _step(x: Any) -> float:
    return qz.length_step_m(check_int(x, "step exponent", 0, qz.MAX_STEP_EXP))


def _packed(b: Any, n: int, name: str, unpack: Callable[[bytes, int], np.ndarray]) -> np.ndarray:
    """``n`` bit-packed length codes decoded by ``unpack``, or MessageError."""
    if not isinstance(b, bytes) or len(b) != qz.packed_size(n):
        raise MessageError(f"{name} must be {n} packed {qz.LENGTH_BITS}-bit codes")
    try:
        return unpack(b, n)
    except ValueError as err:
        raise MessageError(f"{name}: {err}") from None


# ------------------------------------------------------------------------------- PVO


def _pack_pvo(msg: PvoMsg) -> list[Any]:
    pvo = np.asarray(msg.pvo, dtype=float)
    return [raw_bytes(np.where(np.isfinite(pvo), np.clip(pvo, -F16_MAX, F16_MAX), pvo), F16)]


def _unpack_pvo(f: list[Any]) -> dict[str, Any]:
    return {"pvo": array_of(f[0], F16, (6,), "pvo").astype(float)}


# ----------------------------------------------------------------------------- poses


def _pack_poses(msg: PosesMsg) -> list[Any]:
    ids = _increasing_ids(msg.ids)
    k = ids.size
    t = np.asarray(msg.t, dtype=float).reshape(k, 3)
    var = np.asarray(msg.var, dtype=float).reshape(k)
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


def _unpack_poses(f: list[Any]) -> dict[str, Any]:
    ids = _mask_ids(f[0])
    k = ids.size
    rows = qz.bits_of(check_int(f[1], "observed mask", 0, 2**k - 1))
    step, m = _step(f[2]), len(rows)
    observed = np.zeros(k, dtype=bool)
    t, var = np.full((k, 3), np.nan), np.full(k, np.nan)
    t_obs = _packed(f[3], 3 * m, "t", partial(qz.unpack_positions, step=step))
    var_obs = qz.var_of_u8(array_of(f[4], U8, (m,), "var"))
    if m:
        observed[rows] = True
        t[rows] = t_obs.reshape(m, 3)
        var[rows] = var_obs
    ranges = _packed(f[5], k, "ranges_m", partial(qz.unpack_ranges, step=step))
    return {"ids": ids, "t": t, "var": var, "observed": observed, "ranges_m": ranges}


# ----------------------------------------------------------------------------- state


def _pack_state(msg: StateMsg) -> list[Any]:
    ids = _increasing_ids(msg.ids)
    k = ids.size
    t = np.asarray(msg.t, dtype=float).reshape(k, 3)
    var = np.asarray(msg.var, dtype=float).reshape(k)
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


def _unpack_state(f: list[Any]) -> dict[str, Any]:
    ids = _mask_ids(f[0])
    k, step = ids.size, _step(f[1])
    rotvec = np.zeros((k, 3))
    rotvec[:, 2] = array_of(f[2], np.dtype("<i2"), (k,), "yaw") * qz.ANGLE_STEP_RAD
    return {
        "ids": ids,
        "rotvec": rotvec,
        "t": _packed(f[3], 3 * k, "t", partial(qz.unpack_positions, step=step)).reshape(k, 3),
        "var": qz.var_of_u8(array_of(f[4], U8, (k,), "var")),
    }


COMPACT: dict[type[AgentMessage], CompactLayout] = {
    PvoMsg: CompactLayout(1, _pack_pvo, _unpack_pvo, covers=1),
    PosesMsg: CompactLayout(6, _pack_poses, _unpack_poses, covers=5),  # not bearings
    StateMsg: CompactLayout(5, _pack_state, _unpack_state, covers=4),
}
