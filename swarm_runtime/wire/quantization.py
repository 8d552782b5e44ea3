"""Number formats of the compact wire encoding: bit-packed fixed-point lengths, angles,
log-scale variances, id and flag bit masks. Pure numpy; :mod:`swarm_runtime.wire.messages`
lays the fields out and validates them.

Saturation rules (a value a format cannot hold is clamped, never wrapped):

- Lengths are 12-bit fixed point (two's complement for positions, unsigned for ranges,
  whose top code 4095 means "no range"), packed little-endian bit first, with one step of
  ``2**e`` mm per message, ``e`` in [0, 15]: the smallest step that holds the message's
  largest value. A 16-drone formation (|t| < 16 m, ranges < 32 m) gets 8 mm steps
  (error <= 4 mm); values beyond 2047 (positions) or 4094 (ranges) x 32.768 m saturate.
- Angles (yaw) are int16 in steps of 2**-13 rad (about 0.007 degrees): +-4 rad holds
  every angle in [-pi, pi].
- Variances are uint8 codes on a log2 scale, 8 codes per octave: 2**-16 .. 2**15.875 m^2,
  relative error <= 4.4% (2**(1/16) - 1); smaller values, zero included, saturate to
  2**-16 m^2, larger ones to 2**15.875 m^2.
- Bit masks are Python ints: bit k set = id k present (ids < 64) or flag k true.
"""

from __future__ import annotations

import math

import numpy as np

LENGTH_BITS = 12
POSITION_MAX = 2 ** (LENGTH_BITS - 1) - 1  # 2047: largest signed length code
CODE_MASK = 2**LENGTH_BITS - 1
NO_RANGE = CODE_MASK  # 4095: the range code for "no range"
RANGE_MAX = NO_RANGE - 1  # largest unsigned length code
LENGTH_BASE_STEP_M = 1e-3  # [m] fixed-point step of lengths at exponent 0
MAX_STEP_EXP = 15  # largest step 2**15 mm = 32.768 m
ANGLE_STEP_RAD = 2.0**-13  # [rad] int16 step of angles
VAR_CODES_PER_OCTAVE = 8
VAR_MIN_LOG2 = -16  # code 0 = 2**-16 m^2


def length_step_exp(positions_m: np.ndarray, ranges_m: np.ndarray) -> int:
    """Smallest step exponent e (step 2**e mm) that holds every |position| in
    :data:`POSITION_MAX` steps and every range in :data:`RANGE_MAX` steps, at most
    :data:`MAX_STEP_EXP`.

    positions_m: (...) signed lengths [m]; ranges_m: (...) non-negative lengths [m].
    """
    need = 0.0
    if positions_m.size:
        need = float(np.max(np.abs(positions_m))) / POSITION_MAX
    if ranges_m.size:
        need = max(need, float(np.max(ranges_m)) / RANGE_MAX)
    if need <= LENGTH_BASE_STEP_M:
        return 0
    return min(MAX_STEP_EXP, math.ceil(math.log2(need / LENGTH_BASE_STEP_M)))


def length_step_m(exp: int) -> float:
    """The fixed-point step [m] of exponent ``exp``."""
    return LENGTH_BASE_STEP_M * 2.0**exp


def packed_size(n: int) -> int:
    """Bytes of ``n`` packed length codes."""
    return (n * LENGTH_BITS + 7) // 8


def _pack(codes: np.ndarray) -> bytes:
    """(n,) ints in [0, 2**LENGTH_BITS) -> :func:`packed_size` (n) bytes."""
    bits = (codes.reshape(-1, 1) >> np.arange(LENGTH_BITS)) & 1
    return np.packbits(bits.astype(np.uint8).reshape(-1), bitorder="little").tobytes()


def _unpack(data: bytes, n: int) -> np.ndarray:
    """:func:`packed_size` (n) bytes -> (n,) int64 codes; ValueError if a padding bit is set.

    The bytes read as one little-endian integer, code i in its bits [12 i, 12 i + 12):
    the layout of :func:`_pack`, 2 x faster than unpacking the bits for the tens of codes
    of a message (tests/swarm_runtime/test_quantization.py checks it against the bits)."""
    v = int.from_bytes(data, "little")
    if v >> (n * LENGTH_BITS):
        raise ValueError("packed lengths: padding bits must be zero")
    w = LENGTH_BITS
    return np.array([v >> (w * i) & CODE_MASK for i in range(n)], dtype=np.int64)


def pack_positions(x_m: np.ndarray, step: float) -> bytes:
    """(...) positions [m] -> packed signed codes in units of ``step`` (rounded, saturated)."""
    q = np.clip(np.rint(np.asarray(x_m, dtype=float) / step), -POSITION_MAX, POSITION_MAX)
    return _pack(q.astype(np.int64) & CODE_MASK)  # two's complement


def unpack_positions(data: bytes, n: int, step: float) -> np.ndarray:
    """Packed signed codes -> (n,) positions [m]; ValueError on set padding bits."""
    c = _unpack(data, n)
    return np.where(c > POSITION_MAX, c - 2**LENGTH_BITS, c) * step


def pack_ranges(ranges_m: np.ndarray, step: float) -> bytes:
    """(K,) ranges [m], negative or non-finite = none -> packed codes (none =
    :data:`NO_RANGE`; others rounded to ``step`` and saturated at :data:`RANGE_MAX`)."""
    r = np.asarray(ranges_m, dtype=float)
    ok = np.isfinite(r) & (r >= 0)
    q = np.clip(np.rint(np.where(ok, r, 0.0) / step), 0, RANGE_MAX)
    return _pack(np.where(ok, q, NO_RANGE).astype(np.int64))


def unpack_ranges(data: bytes, n: int, step: float) -> np.ndarray:
    """Packed codes -> (n,) ranges [m], -1.0 where none; ValueError on set padding bits."""
    c = _unpack(data, n)
    return np.where(c == NO_RANGE, -1.0, c * step)


def angles_to_i16(angle_rad: np.ndarray) -> np.ndarray:
    """(...) angles [rad] -> (...) int16 codes in :data:`ANGLE_STEP_RAD` (saturated)."""
    q = np.rint(np.asarray(angle_rad, dtype=float) / ANGLE_STEP_RAD)
    return np.clip(q, -(2**15), 2**15 - 1).astype("<i2")


def var_to_u8(var_m2: np.ndarray) -> np.ndarray:
    """(...) variances [m^2] -> (...) uint8 log2 codes (saturated at both ends)."""
    v = np.maximum(np.asarray(var_m2, dtype=float), 2.0**VAR_MIN_LOG2)
    q = np.rint(VAR_CODES_PER_OCTAVE * (np.log2(v) - VAR_MIN_LOG2))
    return np.clip(q, 0, 255).astype(np.uint8)


def var_of_u8(codes: np.ndarray) -> np.ndarray:
    """(...) uint8 codes -> (...) variances [m^2]."""
    c = np.asarray(codes, dtype=float)
    return np.asarray(2.0 ** (c / VAR_CODES_PER_OCTAVE + VAR_MIN_LOG2))


def mask_of_ids(ids: np.ndarray) -> int:
    """(K,) distinct ids in [0, 64) -> bit mask."""
    out = 0
    for j in np.asarray(ids).reshape(-1).tolist():  # Python ints: 10 x faster than numpy's
        out |= 1 << j
    return out


def ids_of_mask(mask: int) -> np.ndarray:
    """Bit mask (< 2**64) -> (K,) int64 ids of the set bits, increasing."""
    return np.array(bits_of(mask), dtype=np.int64)


def bits_of(mask: int) -> list[int]:
    """The indices of the set bits of ``mask`` (>= 0), increasing (Python ints: 2 x faster
    than numpy's unpackbits for a message's tens of bits)."""
    out = []
    while mask:
        low = mask & -mask
        out.append(low.bit_length() - 1)
        mask ^= low
    return out


def mask_of_flags(flags: np.ndarray) -> int:
    """(K,) bool -> bit mask (bit k = flags[k])."""
    return mask_of_ids(np.flatnonzero(np.asarray(flags, dtype=bool)))


def flags_of_mask(mask: int, k: int) -> np.ndarray:
    """Bit mask -> (k,) bool (bit k = flags[k]); the caller checks mask < 2**k."""
    raw = np.frombuffer(mask.to_bytes(8, "little"), np.uint8)
    return np.unpackbits(raw, count=k, bitorder="little").astype(bool)
