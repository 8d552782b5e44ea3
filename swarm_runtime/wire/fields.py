"""Field declarations: what a message field is, and how it travels in the fixed layouts.

A message is a frozen dataclass whose fields are declared with :func:`declare`: a doc
line, the unit and frame of the value, its shape, and a :class:`Codec` that packs it into
msgpack values and unpacks and validates them again. From these declarations the wire
codec (:mod:`swarm_runtime.wire.codec`) encodes and decodes every fixed layout, and the
recording writes its schema (:func:`field_docs`); a new field is one declaration.

Shapes name their dimensions: an int is fixed; a name (``"K"``) is bound by the first
field that fixes it (an id list, or an array whose byte length gives it) and checked on
every later field; ``"K?"`` accepts K or 0 entries (a field a sender may leave out).
Dimensions are bounded by :data:`DIM_LIMITS`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from swarm_runtime.errors import MessageError

MAX_SWARM_DRONES = 128  # drone ids 0 .. 127: what every declared field carries
MAX_DRONES = 64  # ids 0 .. 63: what the compact encoding's 64-bit id masks carry (compact.py)
MAX_DETECTIONS = 256
MAX_FRAME = 2**31
MAX_COUNT = 2**62
# N: drones, K: targets or ranged drones, H: drones heard, D: detections
DIM_LIMITS = {
    "N": MAX_SWARM_DRONES,
    "K": MAX_SWARM_DRONES,
    "H": MAX_SWARM_DRONES,
    "D": MAX_DETECTIONS,
}

F16 = np.dtype("<f2")
F32 = np.dtype("<f4")
F64 = np.dtype("<f8")
I16 = np.dtype("<i2")
U8 = np.dtype("u1")


class Context:
    """What decoding one message has learnt so far: its bound dimensions and the float
    dtype of its encoding (None for messages with one fixed layout)."""

    def __init__(self, float_dtype: np.dtype | None = None) -> None:
        self.dims: dict[str, int] = {}
        self.float_dtype = float_dtype

    def bind(self, name: str, n: int, what: str) -> int:
        """Bind dimension ``name`` to ``n`` (or check it against its binding)."""
        bound = self.dims.setdefault(name, n)
        if bound != n:
            raise MessageError(f"{what}: {n} entries, expected {bound} ({name})")
        return n


class Codec(Protocol):
    """How one field travels: ``slots`` msgpack values; :meth:`unpack` validates."""

    @property
    def slots(self) -> int: ...

    def pack(self, value: Any, ctx: Context) -> list[Any]: ...

    def unpack(self, raw: list[Any], name: str, ctx: Context) -> Any: ...


@dataclass(frozen=True)
class Field:
    """The declaration of one message field.

    doc: what it is. unit: its unit ("m", "rad", "m^2", "s", "ms"; "" for none). frame:
    the reference frame of a vector ("" for none). shape: dims (see the module
    docstring); () for a scalar. codec: how it travels in the fixed layouts. column: the
    frames.csv column of a telemetry counter, metric: its metrics.json reliability key
    (None: not a counter); level: the counter is a current level (the report counts the
    frames where it is above 0), not a cumulative count (the report takes its last,
    largest value). optional: a trailing field that older writers did not send;
    decoded as ``default`` when absent. bound: the physical range (lo, hi) of its values
    in its unit, scalars or one per column of the last dim; a decoded value outside it is
    rejected (:func:`check_bounds`); NaN (an absent value) passes.
    """

    doc: str
    codec: Codec
    unit: str = ""
    frame: str = ""
    shape: tuple[int | str, ...] = ()
    column: str | None = None
    metric: str | None = None
    level: bool = False
    optional: bool = False
    default: Any = None
    bound: tuple[Any, Any] | None = None

    def describe(self) -> str:
        """One line for the recording's schema: shape, doc, [unit; frame], bounds."""
        shape = "" if not self.shape else f"({', '.join(str(d) for d in self.shape)}) "
        where = "; ".join(x for x in (self.unit, self.frame) if x)
        text = f"{shape}{self.doc}" + (f" [{where}]" if where else "")
        return text if self.bound is None else f"{text}, within {_range(self.bound)}"


def declare(
    doc: str,
    codec: Codec,
    unit: str = "",
    frame: str = "",
    shape: tuple[int | str, ...] = (),
    *,
    column: str | None = None,
    metric: str | None = None,
    level: bool = False,
    optional: bool = False,
    default: Any = None,
    factory: Callable[[], Any] | None = None,
    bound: tuple[Any, Any] | None = None,
) -> Any:
    """A dataclass field carrying its :class:`Field` declaration (``metadata["wire"]``);
    ``default`` / ``factory`` give the dataclass default."""
    spec = Field(doc, codec, unit, frame, shape, column, metric, level, optional, default, bound)
    meta = {"wire": spec}
    if factory is not None:
        return dataclasses.field(default_factory=factory, metadata=meta)
    if default is not None:
        return dataclasses.field(default=default, metadata=meta)
    return dataclasses.field(metadata=meta)


def fields_of(cls: type) -> tuple[tuple[str, Field], ...]:
    """The declared fields of a message class, in wire order."""
    return tuple((f.name, f.metadata["wire"]) for f in dataclasses.fields(cls))


class BoundsError(MessageError):
    """A well-formed payload with a value outside its field's physical bounds."""


def check_bounds(cls: type, msg: Any) -> None:
    """Raise :class:`BoundsError` if a value of ``msg`` is outside its declared bound.

    NaN is left to the codecs (which refuse it where a value must be given); a float
    array's extremes are taken ignoring NaN (``fmin`` / ``fmax``), so one NaN cannot hide
    an out-of-bounds value beside it."""
    bounded = _BOUNDED.get(cls)
    for name, spec, lo, hi in _bounded(cls) if bounded is None else bounded:
        value = getattr(msg, name)
        if lo is None:  # per-element bounds
            a = np.asarray(value, dtype=float)
            bad = a.size and bool(np.any((a < spec.bound[0]) | (a > spec.bound[1])))  # type: ignore[index]
        elif isinstance(value, np.ndarray):
            if not value.size:
                continue
            if value.dtype.kind == "f":
                bad = np.fmin.reduce(value, axis=None) < lo or np.fmax.reduce(value, axis=None) > hi
            else:
                bad = value.min() < lo or value.max() > hi
        else:
            bad = value < lo or value > hi
        if bad:
            lo_, hi_ = spec.bound  # type: ignore[misc]
            raise BoundsError(f"{name} holds values outside [{lo_}, {hi_}] {spec.unit}".rstrip())


_BOUNDED: dict[type, tuple[tuple[str, Field, float | None, float | None], ...]] = {}


def _bounded(cls: type) -> tuple[tuple[str, Field, float | None, float | None], ...]:
    """The bounded fields of ``cls``: name, declaration and the scalar bounds (None, None
    where the bound is per element)."""
    out = []
    for n, s in fields_of(cls):
        if s.bound is None:
            continue
        lo, hi = s.bound
        flat = np.ndim(lo) == 0 and np.ndim(hi) == 0
        out.append((n, s, float(lo) if flat else None, float(hi) if flat else None))
    _BOUNDED[cls] = tuple(out)
    return _BOUNDED[cls]


def field_docs(cls: type) -> dict[str, str]:
    """name -> one-line description of every field (the recording's schema)."""
    return {name: spec.describe() for name, spec in fields_of(cls)}


def _range(bound: tuple[Any, Any]) -> str:
    lo, hi = (np.asarray(b, dtype=float).tolist() for b in bound)
    return f"[{lo}, {hi}]"


# ----------------------------------------------------------------------------- checks


def check_int(x: Any, name: str, lo: int, hi: int) -> int:
    if isinstance(x, bool) or not isinstance(x, int) or not lo <= x <= hi:
        raise MessageError(f"{name} must be an int in [{lo}, {hi}], got {x!r}")
    return x


def check_float(x: Any, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        raise MessageError(f"{name} must be a finite number, got {x!r}")
    return float(x)


def array_of(b: Any, dtype: np.dtype, shape: tuple[int, ...], name: str) -> np.ndarray:
    """``b`` as an array of ``shape``; MessageError if its length is wrong or a float in it
    is not finite."""
    if not isinstance(b, bytes):
        raise MessageError(f"{name} must be bytes")
    n = math.prod(shape)
    if len(b) != n * dtype.itemsize:
        raise MessageError(f"{name}: {len(b)} bytes, expected {n * dtype.itemsize} for {shape}")
    a = np.frombuffer(b, dtype=dtype).reshape(shape)
    if a.dtype.kind == "f" and not np.isfinite(a).all():
        raise MessageError(f"{name} holds non-finite numbers")
    return a


def raw_bytes(a: Any, dtype: np.dtype) -> bytes:
    """``a`` as little-endian ``dtype`` bytes; a value too large for it becomes inf (which
    the receiver rejects), without numpy's overflow warning."""
    with np.errstate(over="ignore", invalid="ignore"):
        return np.ascontiguousarray(a, dtype=dtype).tobytes()


# ----------------------------------------------------------------------------- codecs


@dataclass(frozen=True)
class Int:
    """An int in [lo, hi]."""

    lo: int = 0
    hi: int = MAX_COUNT
    slots: int = 1

    def pack(self, value: Any, ctx: Context) -> list[Any]:
        return [int(value)]

    def unpack(self, raw: list[Any], name: str, ctx: Context) -> int:
        return check_int(raw[0], name, self.lo, self.hi)


@dataclass(frozen=True)
class Real:
    """A finite float."""

    slots: int = 1

    def pack(self, value: Any, ctx: Context) -> list[Any]:
        return [float(value)]

    def unpack(self, raw: list[Any], name: str, ctx: Context) -> float:
        return check_float(raw[0], name)


@dataclass(frozen=True)
class Text:
    """One of a closed set of strings."""

    choices: tuple[str, ...]
    slots: int = 1

    def pack(self, value: Any, ctx: Context) -> list[Any]:
        return [str(value)]

    def unpack(self, raw: list[Any], name: str, ctx: Context) -> str:
        if raw[0] not in self.choices:
            raise MessageError(f"unknown {name} {raw[0]!r}; expected one of {self.choices}")
        return str(raw[0])


@dataclass(frozen=True)
class Ids:
    """A list of drone ids in [0, MAX_SWARM_DRONES); binds dimension ``dim`` to its length."""

    dim: str
    slots: int = 1

    def pack(self, value: Any, ctx: Context) -> list[Any]:
        return [[int(i) for i in value]]

    def unpack(self, raw: list[Any], name: str, ctx: Context) -> np.ndarray:
        x, limit = raw[0], DIM_LIMITS[self.dim]
        if not isinstance(x, list) or len(x) > limit:
            raise MessageError(f"{name} must be a list of at most {limit} ids")
        ctx.bind(self.dim, len(x), name)
        return np.array([check_int(i, name, 0, MAX_SWARM_DRONES - 1) for i in x], dtype=np.int64)


@dataclass(frozen=True)
class Array:
    """Raw little-endian numbers of ``dtype`` (None: the encoding's float) in the field's
    ``shape``; decoded as float64 (floats) or int64 (ints). ``lo``/``hi``: bounds on
    every element of an int array."""

    shape: tuple[int | str, ...]
    dtype: np.dtype | None = None
    lo: int | None = None
    hi: int | None = None
    slots: int = 1

    def _dtype(self, ctx: Context) -> np.dtype:
        dt = self.dtype or ctx.float_dtype
        assert dt is not None, "an encoding-float array outside an agent message"
        return dt

    def pack(self, value: Any, ctx: Context) -> list[Any]:
        return [raw_bytes(value, self._dtype(ctx))]

    def unpack(self, raw: list[Any], name: str, ctx: Context) -> np.ndarray:
        dt = self._dtype(ctx)
        shape = _resolve(self.shape, raw[0], dt, name, ctx)
        a = array_of(raw[0], dt, shape, name)
        if self.lo is not None and self.hi is not None and np.any((a < self.lo) | (a > self.hi)):
            raise MessageError(f"{name} must hold values in [{self.lo}, {self.hi}]")
        return a.astype(np.int64 if a.dtype.kind in "iu" else float)


def _resolve(
    dims: tuple[int | str, ...], b: Any, dtype: np.dtype, name: str, ctx: Context
) -> tuple[int, ...]:
    """The concrete shape of an array field: bound dims from the context, at most one
    free dim from the byte length (within DIM_LIMITS), "K?" as K or 0."""
    if not isinstance(b, bytes):
        raise MessageError(f"{name} must be bytes")
    known = math.prod(d for d in dims if isinstance(d, int))
    out: list[int] = []
    for d in dims:
        if isinstance(d, int):
            out.append(d)
        elif d.endswith("?"):
            k = ctx.dims[d[:-1]]
            out.append(k if len(b) else 0)
        elif d in ctx.dims:
            out.append(ctx.dims[d])
        else:
            step = known * dtype.itemsize
            n, rest = divmod(len(b), step)
            if rest or n > DIM_LIMITS[d]:
                raise MessageError(
                    f"{name} must be {d} x {known} {dtype.name}, {d} <= {DIM_LIMITS[d]}"
                )
            out.append(ctx.bind(d, n, name))
    return tuple(out)


@dataclass(frozen=True)
class Flags:
    """K booleans as a packed bit field and their count (0: not given); two slots."""

    dim: str
    slots: int = 2

    def pack(self, value: Any, ctx: Context) -> list[Any]:
        flags = np.asarray(value, dtype=bool)
        return [np.packbits(flags).tobytes(), int(flags.size)]

    def unpack(self, raw: list[Any], name: str, ctx: Context) -> np.ndarray:
        bits, count = raw
        k = ctx.dims[self.dim]
        n = check_int(count, f"{name} count", 0, k)
        if n not in (0, k) or not isinstance(bits, bytes) or len(bits) != (n + 7) // 8:
            raise MessageError(f"{name} must be a packed bit field of 0 or {k} flags")
        return np.unpackbits(np.frombuffer(bits, dtype=np.uint8), count=n).astype(bool)


@dataclass(frozen=True)
class Labels:
    """One list per drone (dimension ``dim``) of detection labels in [-1, N)."""

    dim: str
    slots: int = 1

    def pack(self, value: Any, ctx: Context) -> list[Any]:
        return [[[int(x) for x in lab] for lab in value]]

    def unpack(self, raw: list[Any], name: str, ctx: Context) -> tuple[np.ndarray, ...]:
        x = raw[0]
        if not isinstance(x, list) or not 0 < len(x) <= DIM_LIMITS[self.dim]:
            raise MessageError(f"{name} must be one list per drone")
        n = ctx.bind(self.dim, len(x), name)
        out = []
        for lab in x:
            if not isinstance(lab, list) or len(lab) > MAX_DETECTIONS:
                raise MessageError(f"{name}: each entry must be a list of at most 256 ids")
            out.append(np.array([check_int(v, name, -1, n - 1) for v in lab], dtype=np.int64))
        return tuple(out)


@dataclass(frozen=True)
class CommCounts:
    """topic -> [tx bytes, tx msgs, rx bytes, rx msgs], non-negative ints."""

    slots: int = 1

    def pack(self, value: Any, ctx: Context) -> list[Any]:
        return [value]

    def unpack(self, raw: list[Any], name: str, ctx: Context) -> dict[str, list[int]]:
        comm = raw[0]
        ok = isinstance(comm, dict) and all(
            isinstance(k, str)
            and isinstance(v, list)
            and len(v) == 4
            and all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in v)
            for k, v in comm.items()
        )
        if not ok:
            raise MessageError(f"{name} must map topic -> [txB, txN, rxB, rxN] counts")
        return comm


FRAME = Int(0, MAX_FRAME)
DRONE = Int(0, MAX_SWARM_DRONES - 1)
COUNT = Int(0, MAX_COUNT)


def counters(cls: type) -> Mapping[str, Field]:
    """The telemetry counters of a message class: name -> declaration with a column."""
    return {name: spec for name, spec in fields_of(cls) if spec.column is not None}
