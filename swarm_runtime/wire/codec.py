"""Encode and decode every message, from its declaration (msgpack, versioned, validated).

Each payload is a msgpack array ``[SCHEMA_VERSION, kind byte, ...fields]``. The fields
follow the message's declared order (:mod:`swarm_runtime.wire.messages`), each packed by
its declared codec; the agent-to-agent messages (PVO, poses, state) come in three
:class:`~swarm_runtime.wire.messages.WireEncoding` s, told apart by the kind byte
(kind + 16 x encoding code): ``float64`` and ``float32`` (the declared layout with the
encoding's floats) and ``compact`` (:mod:`swarm_runtime.wire.compact`). The other
messages have one layout. Numeric arrays always travel as little-endian raw bytes.

:func:`decode` checks the size limit *before* unpacking, then the version, the kind, the
field count and every field through its codec (sizes, id ranges, that every number is
finite), then every value against its declared physical bound, and raises
:class:`MessageError` otherwise (:class:`~swarm_runtime.wire.fields.BoundsError` for a
value out of bounds); subscribers drop and count such
payloads. The float encodings send non-finite numbers, and receivers reject them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import msgpack
import numpy as np

from swarm_runtime.errors import MessageError
from swarm_runtime.wire.compact import COMPACT
from swarm_runtime.wire.fields import Context, Field, check_bounds, fields_of
from swarm_runtime.wire.messages import (
    AGENT_KINDS,
    ENCODING_CODE,
    FLOAT_DTYPE,
    KINDS,
    Kind,
    Message,
    WireEncoding,
)

SCHEMA_VERSION = 2  # 2: the wire encodings (kind + 16 x encoding code)
MAX_PAYLOAD_BYTES = 64 * 1024
_HEAD = 2  # [version, kind]


def kind_code(kind: int, encoding: WireEncoding) -> int:
    """The kind byte of an agent-to-agent message kind in ``encoding``."""
    return kind + 16 * ENCODING_CODE[encoding]


@dataclass(frozen=True)
class _Layout:
    """How one kind byte's payloads are laid out.

    cls: the message class; fields: its declarations in wire order; float_dtype: the
    encoding's float (agent messages in float32/float64); compact: the number of
    declared fields encoded generically before the compact part (frame, drone), or None.
    """

    cls: type
    fields: tuple[tuple[str, Field], ...]
    float_dtype: np.dtype | None = None
    compact: int | None = None

    @property
    def name(self) -> str:
        return Kind(KINDS[self.cls]).name.lower()

    @property
    def head(self) -> tuple[tuple[str, Field], ...]:
        """The fields before the compact part (all of them without one)."""
        return self.fields if self.compact is None else self.fields[: self.compact]

    @property
    def tail(self) -> tuple[tuple[str, Field], ...]:
        """The declared fields after the compact part, in their generic codecs."""
        if self.compact is None:
            return ()
        return self.fields[self.compact + COMPACT[self.cls].covers :]

    def sizes(self) -> tuple[int, int]:
        """The payload's (least, most) element count, [version, kind] included."""
        generic = self.head + self.tail
        most = _HEAD + sum(spec.codec.slots for _, spec in generic)
        if self.compact is not None:
            most += COMPACT[self.cls].slots
        least = most - sum(spec.codec.slots for _, spec in generic if spec.optional)
        return least, most


def _layouts() -> dict[int, _Layout]:
    out: dict[int, _Layout] = {}
    for cls, kind in KINDS.items():
        fields = fields_of(cls)
        if kind not in AGENT_KINDS:
            out[int(kind)] = _Layout(cls, fields)
            continue
        for enc, dt in FLOAT_DTYPE.items():
            out[kind_code(kind, enc)] = _Layout(cls, fields, dt)
        out[kind_code(kind, WireEncoding.COMPACT)] = _Layout(cls, fields, compact=2)
    return out


_LAYOUTS = _layouts()


def _code(msg: Message, encoding: WireEncoding) -> int:
    kind = KINDS.get(type(msg))
    if kind is None:
        raise TypeError(f"not a message: {type(msg).__name__}")
    return kind_code(kind, encoding) if kind in AGENT_KINDS else int(kind)


def encode(msg: Message, encoding: WireEncoding = WireEncoding.COMPACT) -> bytes:
    """Encode a message to its wire bytes.

    ``encoding`` applies to :class:`PvoMsg`, :class:`PosesMsg` and :class:`StateMsg`; the
    other messages have one layout. Compact raises ValueError for target ids that are not
    strictly increasing in [0, 64).
    """
    code = _code(msg, encoding)
    lay = _LAYOUTS[code]
    ctx = Context(lay.float_dtype)
    out: list[Any] = [SCHEMA_VERSION, code]
    for name, spec in lay.head:
        out += spec.codec.pack(getattr(msg, name), ctx)
    if lay.compact is not None:
        out += COMPACT[lay.cls].pack(msg)
    for name, spec in _sent(lay.tail if lay.compact is not None else (), msg):
        out += spec.codec.pack(getattr(msg, name), ctx)
    if lay.compact is None:  # an empty optional array at the end is left out
        out = out[: len(out) - _left_out(lay.fields, msg)]
    packed: bytes = msgpack.packb(out, use_bin_type=True)
    return packed


def _left_out(fields: tuple[tuple[str, Field], ...], msg: Message) -> int:
    """Payload elements of the trailing optional fields that hold an empty array: left
    out, a receiver decodes them as their default (plan-mode payloads keep their size)."""
    n = 0
    for name, spec in reversed(fields):
        value = getattr(msg, name)
        if not (spec.optional and isinstance(value, np.ndarray) and value.size == 0):
            break
        n += spec.codec.slots
    return n


def _sent(fields: tuple[tuple[str, Field], ...], msg: Message) -> tuple[tuple[str, Field], ...]:
    """``fields`` without the trailing empty optional arrays (:func:`_left_out`)."""
    out = list(fields)
    while out and _left_out((out[-1],), msg):
        out.pop()
    return tuple(out)


def _unpacked(payload: bytes) -> list[Any]:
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


def _unpack_fields(lay: _Layout, f: list[Any]) -> dict[str, Any]:
    """The declared fields' values from the payload's elements (after the head)."""
    ctx = Context(lay.float_dtype)
    values: dict[str, Any] = {}
    i = _generic(lay.head, f, _HEAD, ctx, values)
    if lay.compact is not None:
        n = COMPACT[lay.cls].slots
        values |= COMPACT[lay.cls].unpack(f[i : i + n])
        _generic(lay.tail, f, i + n, ctx, values)
    return values


def _generic(
    fields: tuple[tuple[str, Field], ...], f: list[Any], i: int, ctx: Context, out: dict
) -> int:
    """Unpack ``fields`` in their own codecs from ``f[i:]`` into ``out``; an optional
    field past the end takes its default (the dataclass's, if it declares none).
    Returns the index after them."""
    for name, spec in fields:
        n = spec.codec.slots
        if i + n > len(f) and spec.optional:
            if spec.default is not None:
                out[name] = spec.default
            continue
        out[name] = spec.codec.unpack(f[i : i + n], name, ctx)
        i += n
    return i


def peek_frame(payload: bytes) -> int | None:
    """The frame a payload says it describes (its first field after the head), without
    decoding it; None if it has none or is not a message (:func:`decode` says why)."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        return None
    try:
        f = msgpack.unpackb(payload, raw=False, max_bin_len=MAX_PAYLOAD_BYTES)
    except Exception:  # msgpack raises several unrelated types
        return None
    if not isinstance(f, list) or len(f) <= _HEAD:
        return None
    frame = f[_HEAD]
    return frame if isinstance(frame, int) and not isinstance(frame, bool) else None


def decode(payload: bytes, expect: type | None = None) -> Message:
    """Decode and validate wire bytes; ``expect`` restricts the accepted message type."""
    f = _unpacked(payload)
    known = isinstance(f[1], int) and not isinstance(f[1], bool)
    lay = _LAYOUTS.get(f[1]) if known else None
    if lay is None:
        raise MessageError(f"unknown message kind {f[1]!r}")
    least, most = lay.sizes()
    if not least <= len(f) <= most:
        older = "" if least == most else f" ({least} from older writers)"
        raise MessageError(f"{lay.name} message has {len(f)} fields, expected {most}{older}")
    msg = lay.cls(**_unpack_fields(lay, f))
    check_bounds(lay.cls, msg)
    if expect is not None and not isinstance(msg, expect):
        raise MessageError(f"expected {expect.__name__}, got {type(msg).__name__}")
    msg_: Message = msg
    return msg_


__all__ = ["MAX_PAYLOAD_BYTES", "SCHEMA_VERSION", "decode", "encode", "kind_code"]
