"""Wire schema: round trips in every encoding, and every malformed payload raises
MessageError (only)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from swarm_runtime.errors import MessageError, SwarmError
from swarm_runtime.wire import (
    MAX_DETECTIONS,
    MAX_DRONES,
    MAX_PAYLOAD_BYTES,
    SCHEMA_VERSION,
    ControlMsg,
    Kind,
    Message,
    PosesMsg,
    PvoMsg,
    SensorsMsg,
    StateMsg,
    TelemetryMsg,
    TruthMsg,
    WireEncoding,
    codec,
    decode,
    encode,
    kind_code,
)
from swarm_runtime.wire import quantization as qz
from swarm_runtime.wire.fields import MAX_SWARM_DRONES, BoundsError, fields_of

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
ROUND_TRIP = settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _samples() -> list[Message]:
    rng = np.random.default_rng(0)
    b = rng.normal(size=(4, 3))
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    return [
        SensorsMsg(
            frame=3,
            time_s=0.3,
            drone=2,
            pvo=rng.normal(size=6),
            range_ids=np.array([0, 1, 3]),
            ranges_m=np.array([1.5, 2.25, 7.0]),
            bearings=b,
        ),
        SensorsMsg(
            frame=0,
            time_s=0.0,
            drone=0,
            pvo=np.zeros(6),
            range_ids=np.zeros(0, int),
            ranges_m=np.zeros(0),
            bearings=np.zeros((0, 3)),
        ),
        TruthMsg(
            frame=5,
            time_s=0.5,
            poses_w=rng.normal(size=(3, 6)),
            labels=(np.array([1, -1, 2]), np.array([], dtype=np.int64), np.array([0])),
        ),
        PvoMsg(frame=7, drone=4, pvo=np.array([0.01, -0.02, 0.5, 0.25, -1.0, 0.0])),
        PosesMsg(
            frame=8,
            drone=1,
            ids=np.array([0, 2]),
            t=np.array([[1.0, 2.0, 3.0], [-4.0, 0.5, 0.0]]),
            var=np.array([0.25, 1.5]),
        ),
        PosesMsg(frame=8, drone=1, ids=np.zeros(0, int), t=np.zeros((0, 3)), var=np.zeros(0)),
        TelemetryMsg(
            frame=9,
            drone=0,
            t_est=rng.normal(size=(3, 3)),
            var=np.array([0.0, 0.5, 2.0]),
            assignment=np.array([-1, 0, 3]),
            latency_ms=1.25,
            comm={"pvo": [10, 1, 40, 4], "poses": [0, 0, 0, 0]},
            rejected=2,
            missing=1,
            dropped=5,
            late=1,
            deadline_misses=2,
            pgo_skipped=3,
        ),
        PosesMsg(
            frame=8,
            drone=1,
            ids=np.array([0, 2, 3]),
            t=np.ones((3, 3)),
            var=np.ones(3),
            observed=np.array([True, False, True]),
            ranges_m=np.array([4.0, -1.0, 2.5]),
        ),
        StateMsg(
            frame=10,
            drone=2,
            ids=np.array([0, 1]),
            rotvec=np.array([[0.0, 0.0, 0.5], [0.1, 0.0, -0.2]]),
            t=np.array([[3.0, 1.0, 0.0], [-2.0, 4.0, 0.5]]),
            var=np.array([0.01, 0.2]),
        ),
        ControlMsg(command="end", frame=200),
    ]


SAMPLES = _samples()
AGENT_MESSAGES = (PvoMsg, PosesMsg, StateMsg)
FLOAT32, FLOAT64, COMPACT = WireEncoding.FLOAT32, WireEncoding.FLOAT64, WireEncoding.COMPACT
PAYLOADS = [encode(s) for s in SAMPLES]  # default: compact for the agent messages
ALL_PAYLOADS = PAYLOADS + [
    encode(s, e) for s in SAMPLES if isinstance(s, AGENT_MESSAGES) for e in (FLOAT32, FLOAT64)
]


def _assert_same(a: Message, b: Message) -> None:
    assert type(a) is type(b)
    for name, va in vars(a).items():
        vb = getattr(b, name)
        if isinstance(va, np.ndarray):
            np.testing.assert_array_equal(np.asarray(vb), va, err_msg=name)
        elif name == "labels":
            assert len(va) == len(vb)
            for x, y in zip(va, vb, strict=True):
                np.testing.assert_array_equal(x, y)
        else:
            assert va == vb, name


def _f32(a: np.ndarray) -> np.ndarray:
    return np.asarray(a, dtype=np.float32).astype(float)


def _as_wire(msg: Message, encoding: WireEncoding = FLOAT32) -> Message:
    """What the receiver should see in a float encoding: float32 fields rounded, as the
    schema says (float64 carries the agent messages exactly)."""
    if encoding is FLOAT64 and isinstance(msg, AGENT_MESSAGES):
        return msg
    if isinstance(msg, SensorsMsg):
        return SensorsMsg(
            msg.frame,
            msg.time_s,
            msg.drone,
            msg.pvo,
            msg.range_ids,
            _f32(msg.ranges_m),
            _f32(msg.bearings),
        )
    if isinstance(msg, PvoMsg):
        return PvoMsg(msg.frame, msg.drone, _f32(msg.pvo))
    if isinstance(msg, PosesMsg):
        return PosesMsg(
            msg.frame,
            msg.drone,
            msg.ids,
            _f32(msg.t),
            _f32(msg.var),
            msg.observed,
            _f32(msg.ranges_m),
        )
    if isinstance(msg, StateMsg):
        return StateMsg(msg.frame, msg.drone, msg.ids, _f32(msg.rotvec), _f32(msg.t), _f32(msg.var))
    if isinstance(msg, TelemetryMsg):
        return TelemetryMsg(
            msg.frame,
            msg.drone,
            msg.t_est,
            _f32(msg.var),
            msg.assignment,
            msg.latency_ms,
            msg.comm,
            msg.rejected,
            msg.missing,
            msg.dropped,
            msg.late,
            msg.deadline_misses,
            msg.pgo_skipped,
        )
    return msg


def _decode_or_message_error(payload: Any) -> None:
    try:
        out = decode(payload)
    except MessageError:
        return
    assert isinstance(out, Message)


# ---- round trips ---------------------------------------------------------------------------


@pytest.mark.parametrize("encoding", [FLOAT32, FLOAT64])
@pytest.mark.parametrize("msg", SAMPLES, ids=lambda s: type(s).__name__)
def test_round_trip_of_every_message_type(msg: Message, encoding: WireEncoding) -> None:
    payload = encode(msg, encoding)
    assert isinstance(payload, bytes) and len(payload) <= MAX_PAYLOAD_BYTES
    _assert_same(decode(payload), _as_wire(msg, encoding))
    _assert_same(decode(payload, expect=type(msg)), _as_wire(msg, encoding))
    _assert_same(decode(bytearray(payload)), _as_wire(msg, encoding))
    _assert_same(decode(memoryview(payload)), _as_wire(msg, encoding))


def test_decoded_arrays_have_the_documented_dtypes() -> None:
    s = decode(PAYLOADS[0])
    assert isinstance(s, SensorsMsg)
    assert s.range_ids.dtype == np.int64 and s.bearings.dtype == np.float64
    assert s.bearings.shape == (4, 3) and s.pvo.shape == (6,)
    t = decode(PAYLOADS[6])
    assert isinstance(t, TelemetryMsg) and t.assignment.dtype == np.int64


def test_expect_restricts_the_type() -> None:
    with pytest.raises(MessageError, match="expected PosesMsg, got PvoMsg"):
        decode(encode(SAMPLES[3]), expect=PosesMsg)


def test_encode_rejects_non_messages() -> None:
    with pytest.raises(TypeError, match="not a message"):
        encode("hello")  # type: ignore[arg-type]


def test_message_error_is_a_swarm_error() -> None:
    assert issubclass(MessageError, SwarmError)


_ids = st.lists(st.integers(0, MAX_DRONES - 1), max_size=8)
_frame = st.integers(0, 2**31)
_drone = st.integers(0, MAX_DRONES - 1)


def _within(lo: float, hi: float, width: int = 64) -> st.SearchStrategy[float]:
    """Floats inside a field's physical bounds (the valid messages)."""
    return st.floats(lo, hi, width=width)  # type: ignore[arg-type]


_pos32, _pos64 = _within(-4096.0, 4096.0, 32), _within(-4096.0, 4096.0)
_rad32, _rad64 = _within(-3.0, 3.0, 32), _within(-3.0, 3.0)
_step32, _step64 = _within(-64.0, 64.0, 32), _within(-64.0, 64.0)
_var32 = _within(0.0, 65536.0, 32)
_range32 = _within(0.0, 512.0, 32)
_unit32 = _within(-1.0, 1.0, 32)
_time64 = _within(0.0, 1e6)


def _increment(
    draw: st.DrawFn, rot: st.SearchStrategy[float], step: st.SearchStrategy[float]
) -> np.ndarray:
    return np.concatenate(
        [
            draw(hnp.arrays(np.float64, 3, elements=rot)),
            draw(hnp.arrays(np.float64, 3, elements=step)),
        ]
    )


@st.composite
def _messages(draw: st.DrawFn) -> Message:
    kind = draw(st.sampled_from(["sensors", "truth", "pvo", "poses", "telemetry", "control"]))
    if kind == "sensors":
        ids = np.array(draw(_ids), dtype=np.int64)
        d = draw(st.integers(0, 10))
        return SensorsMsg(
            draw(_frame),
            draw(_time64),
            draw(_drone),
            _increment(draw, _rad64, _step64),
            ids,
            draw(hnp.arrays(np.float64, ids.size, elements=_range32)),
            draw(hnp.arrays(np.float64, (d, 3), elements=_unit32)),
        )
    if kind == "truth":
        n = draw(st.integers(1, 6))
        labels = tuple(
            np.array(draw(st.lists(st.integers(-1, n - 1), max_size=5)), dtype=np.int64)
            for _ in range(n)
        )
        poses = np.stack([_increment(draw, _rad64, _pos64) for _ in range(n)])
        return TruthMsg(draw(_frame), draw(_time64), poses, labels)
    if kind == "pvo":
        return PvoMsg(draw(_frame), draw(_drone), _increment(draw, _rad32, _step32))
    if kind == "poses":
        ids = np.array(draw(_ids), dtype=np.int64)
        return PosesMsg(
            draw(_frame),
            draw(_drone),
            ids,
            draw(hnp.arrays(np.float64, (ids.size, 3), elements=_pos32)),
            draw(hnp.arrays(np.float64, ids.size, elements=_var32)),
        )
    if kind == "telemetry":
        n = draw(st.integers(0, 6))
        comm = draw(
            st.dictionaries(
                st.text(max_size=8),
                st.lists(st.integers(0, 2**40), min_size=4, max_size=4),
                max_size=4,
            )
        )
        return TelemetryMsg(
            draw(_frame),
            draw(_drone),
            draw(hnp.arrays(np.float64, (n, 3), elements=_pos64)),
            draw(hnp.arrays(np.float64, n, elements=_var32)),
            draw(hnp.arrays(np.int64, n, elements=st.integers(-1, MAX_DETECTIONS - 1))),
            draw(_within(0.0, 1e6)),
            comm,
            draw(st.integers(0, 2**40)),
            draw(st.integers(0, 2**40)),
        )
    return ControlMsg("end", draw(_frame))


@ROUND_TRIP
@given(_messages(), st.sampled_from([FLOAT32, FLOAT64]))
def test_round_trip_of_random_valid_messages(msg: Message, encoding: WireEncoding) -> None:
    _assert_same(decode(encode(msg, encoding)), _as_wire(msg, encoding))


# ---- rejection -----------------------------------------------------------------------------


def _fields(msg: Message, encoding: WireEncoding = FLOAT32) -> list[Any]:
    out: list[Any] = msgpack.unpackb(encode(msg, encoding), raw=False)
    return out


def _pack(fields: Any) -> bytes:
    out: bytes = msgpack.packb(fields, use_bin_type=True)
    return out


def _with(msg: Message, index: int, value: Any, encoding: WireEncoding = FLOAT32) -> bytes:
    f = _fields(msg, encoding)
    f[index] = value
    return _pack(f)


@pytest.mark.parametrize(
    "payload",
    [b"", b"\xc1", b"\x91\xc1", b"\xff" * 10, b"hello world", b"\x93\x01\x06"],
    ids=["empty", "reserved", "nested-reserved", "ff", "text", "short-array"],
)
def test_non_msgpack_bytes(payload: bytes) -> None:
    with pytest.raises(MessageError):
        decode(payload)


@pytest.mark.parametrize("payload", ALL_PAYLOADS, ids=lambda p: str(p[1]))
def test_truncated_and_extended_payloads(payload: bytes) -> None:
    for k in range(len(payload)):
        with pytest.raises(MessageError):
            decode(payload[:k])
    with pytest.raises(MessageError, match="not msgpack"):
        decode(payload + b"\x00")


@pytest.mark.parametrize("value", [None, "x", 123, [], {}])
def test_payload_must_be_bytes(value: Any) -> None:
    with pytest.raises(MessageError, match="payload must be bytes"):
        decode(value)


@pytest.mark.parametrize(
    "payload",
    [_pack(1), _pack("x"), _pack({"a": 1}), _pack([]), _pack([1])],
    ids=["int", "str", "map", "empty-array", "version-only"],
)
def test_payload_must_be_an_array_with_version_and_kind(payload: bytes) -> None:
    with pytest.raises(MessageError, match="msgpack array"):
        decode(payload)


@pytest.mark.parametrize("version", [0, 1, 3, -1, True, 2.0, "2", None, [2]])
def test_wrong_version(version: Any) -> None:
    with pytest.raises(MessageError, match="schema version"):
        decode(_with(SAMPLES[-1], 0, version))


@pytest.mark.parametrize("kind", [0, 8, 17, 21, 40, 99, -1, True, 6.0, "control", None, [6]])
def test_wrong_kind(kind: Any) -> None:
    with pytest.raises(MessageError, match="unknown message kind"):
        decode(_with(SAMPLES[-1], 1, kind))


@pytest.mark.parametrize("encoding", list(WireEncoding))
@pytest.mark.parametrize("msg", SAMPLES, ids=lambda s: type(s).__name__)
def test_wrong_field_counts(msg: Message, encoding: WireEncoding) -> None:
    f = _fields(msg, encoding)
    # telemetry of older agents had 14 fields (before pgo_skipped), still accepted
    short = f[:13] if isinstance(msg, TelemetryMsg) else f[:-1]
    # poses without bearings and sensors without heard_ids leave their optional last
    # field out: one more is that field
    # and telemetry of every drone leaves out its tracked flags (two elements)
    extra = (
        [*f, 0, 0, 0]
        if isinstance(msg, TelemetryMsg)
        else [*f, 0, 0]
        if isinstance(msg, PosesMsg | SensorsMsg)
        else [*f, 0]
    )
    for bad in (short, extra, f[:2]):
        with pytest.raises(MessageError, match="fields, expected"):
            decode(_pack(bad))


def _bad_cases() -> list[tuple[str, bytes]]:
    s, tr, pv, po, te, co = SAMPLES[0], SAMPLES[2], SAMPLES[3], SAMPLES[4], SAMPLES[6], SAMPLES[-1]
    nan32 = np.array([np.nan], np.float32).tobytes()
    f32x6 = np.zeros(6, np.float32)
    return [
        # wrong types / ranges of scalar fields
        ("frame-str", _with(s, 2, "3")),
        ("frame-bool", _with(pv, 2, True)),
        ("frame-float", _with(pv, 2, 3.0)),
        ("frame-negative", _with(pv, 2, -1)),
        ("frame-huge", _with(co, 3, 2**40)),
        ("drone-128", _with(pv, 3, MAX_SWARM_DRONES)),
        ("drone-negative", _with(po, 3, -1)),
        ("drone-none", _with(te, 3, None)),
        ("time-str", _with(s, 3, "0.3")),
        ("time-bool", _with(tr, 3, False)),
        ("latency-list", _with(te, 7, [1.0])),
        ("rejected-negative", _with(te, 9, -1)),
        ("missing-float", _with(te, 10, 1.5)),
        ("control-command", _with(co, 2, "stop")),
        ("control-command-type", _with(co, 2, 1)),
        # non-finite numbers
        ("time-nan", _with(s, 3, math.nan)),
        ("time-inf", _with(tr, 3, math.inf)),
        ("latency-inf", _with(te, 7, -math.inf)),
        ("pvo-f64-nan", _with(s, 5, np.r_[np.zeros(5), np.nan].tobytes())),
        ("pvo-f32-inf", _with(pv, 4, np.r_[f32x6[:5], np.float32(np.inf)].astype("<f4").tobytes())),
        ("ranges-nan", _with(s, 7, np.array([1, 2, np.nan], "<f4").tobytes())),
        ("bearings-inf", _with(s, 8, np.array([[np.inf, 0, 0]] * 4, "<f4").tobytes())),
        ("poses-t-nan", _with(po, 5, np.full((2, 3), np.nan, "<f4").tobytes())),
        ("poses-var-nan", _with(po, 6, np.array([0.0], "<f4").tobytes() + nan32)),
        ("truth-poses-nan", _with(tr, 4, np.full((3, 6), np.nan).tobytes())),
        ("telemetry-t-inf", _with(te, 4, np.full((3, 3), np.inf).tobytes())),
        ("telemetry-var-nan", _with(te, 5, np.full(3, np.nan, "<f4").tobytes())),
        # ids
        ("range-ids-128", _with(s, 6, [0, 1, MAX_SWARM_DRONES])),
        ("range-ids-negative", _with(s, 6, [0, -1, 3])),
        ("range-ids-not-list", _with(s, 6, b"\x00\x01\x03")),
        ("range-ids-bool", _with(s, 6, [0, True, 3])),
        ("range-ids-too-many", _with(s, 6, list(range(MAX_SWARM_DRONES)) + [0])),
        ("poses-ids-str", _with(po, 4, ["a", "b"])),
        ("truth-label-out-of-range", _with(tr, 5, [[3], [], [0]])),
        ("truth-label-below-fake", _with(tr, 5, [[-2], [], [0]])),
        ("truth-labels-not-lists", _with(tr, 5, [1, 2, 3])),
        ("truth-labels-empty", _with(tr, 5, [])),
        ("truth-labels-too-long", _with(tr, 5, [[0] * 257, [], []])),
        ("telemetry-assignment-below", _with(te, 6, np.array([-2, 0, 0], "<i2").tobytes())),
        ("telemetry-assignment-above", _with(te, 6, np.array([0, 256, 0], "<i2").tobytes())),
        # wrong array shapes / types
        ("pvo-5", _with(s, 5, np.zeros(5).tobytes())),
        ("pvo-f32-as-f64", _with(pv, 4, np.zeros(6).tobytes())),
        ("pvo-list", _with(pv, 4, [0.0] * 6)),
        ("ranges-length", _with(s, 7, np.zeros(2, "<f4").tobytes())),
        ("bearings-13-bytes", _with(s, 8, b"\x00" * 13)),
        ("bearings-too-many", _with(s, 8, np.zeros((257, 3), "<f4").tobytes())),
        ("bearings-list", _with(s, 8, [[1.0, 0.0, 0.0]])),
        ("poses-t-shape", _with(po, 5, np.zeros((3, 3), "<f4").tobytes())),
        ("poses-var-shape", _with(po, 6, np.zeros(1, "<f4").tobytes())),
        ("truth-poses-shape", _with(tr, 4, np.zeros((2, 6)).tobytes())),
        ("telemetry-t-odd", _with(te, 4, np.zeros(8).tobytes())),
        ("telemetry-t-too-many", _with(te, 4, np.zeros((65, 3)).tobytes())),
        ("telemetry-var-shape", _with(te, 5, np.zeros(4, "<f4").tobytes())),
        ("telemetry-assignment-shape", _with(te, 6, np.zeros(3, "<i4").tobytes())),
        # telemetry comm
        ("comm-list", _with(te, 8, [[1, 2, 3, 4]])),
        ("comm-3-counts", _with(te, 8, {"pvo": [1, 2, 3]})),
        ("comm-negative", _with(te, 8, {"pvo": [1, 2, -3, 4]})),
        ("comm-float", _with(te, 8, {"pvo": [1, 2, 3.0, 4]})),
        ("comm-bool", _with(te, 8, {"pvo": [1, True, 3, 4]})),
        ("comm-bytes-key", _with(te, 8, {b"pvo": [1, 2, 3, 4]})),
    ]


BAD = _bad_cases()


@pytest.mark.parametrize("payload", [p for _, p in BAD], ids=[n for n, _ in BAD])
def test_malformed_fields_are_rejected(payload: bytes) -> None:
    with pytest.raises(MessageError):
        decode(payload)


def test_oversize_is_rejected_before_unpacking(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []
    real: Callable[..., Any] = msgpack.unpackb

    def spy(data: bytes, **kw: Any) -> Any:
        calls.append(len(data))
        return real(data, **kw)

    monkeypatch.setattr(codec.msgpack, "unpackb", spy)
    big = _pack([1, 1, b"\x00" * MAX_PAYLOAD_BYTES])
    assert len(big) > MAX_PAYLOAD_BYTES
    with pytest.raises(MessageError, match="exceeds"):
        decode(big)
    with pytest.raises(MessageError, match="exceeds"):
        decode(b"\xc1" * (MAX_PAYLOAD_BYTES + 1))
    assert calls == []
    # at the limit the payload is unpacked (and then rejected for its content)
    at_limit = b"\x00" * MAX_PAYLOAD_BYTES
    with pytest.raises(MessageError, match="not msgpack"):
        decode(at_limit)
    assert calls == [MAX_PAYLOAD_BYTES]


def test_deep_nesting_is_a_message_error() -> None:
    with pytest.raises(MessageError):
        decode(b"\x91" * 5000 + b"\x00")


# ---- the compact encoding ------------------------------------------------------------------


def _poses16(observed: np.ndarray, seed: int = 1) -> PosesMsg:
    """Drone 3's poses of 15 targets in a 16-drone swarm (7 m ring: |t| < 15 m)."""
    rng = np.random.default_rng(seed)
    ids = np.array([j for j in range(16) if j != 3])
    return PosesMsg(
        frame=200,
        drone=3,
        ids=ids,
        t=rng.uniform(-14.0, 14.0, (15, 3)),
        var=rng.uniform(1e-4, 0.1, 15),
        observed=observed,
        ranges_m=np.where(rng.random(15) < 0.1, -1.0, rng.uniform(0.5, 25.0, 15)),
    )


def test_compact_poses_carry_observed_targets_within_the_quantization() -> None:
    observed = np.arange(15) % 2 == 0
    msg = _poses16(observed)
    out = decode(encode(msg, COMPACT))
    assert isinstance(out, PosesMsg)
    np.testing.assert_array_equal(out.ids, msg.ids)
    np.testing.assert_array_equal(out.observed, observed)
    step = 8e-3  # 2**3 mm: the smallest step whose 2047 codes hold 14 m
    assert _fields(msg, COMPACT)[6] == 3
    np.testing.assert_allclose(out.t[observed], msg.t[observed], rtol=0, atol=step / 2)
    np.testing.assert_allclose(out.var[observed], msg.var[observed], rtol=2 ** (1 / 16) - 1)
    assert np.all(np.isnan(out.t[~observed])) and np.all(np.isnan(out.var[~observed]))
    none = msg.ranges_m < 0
    np.testing.assert_array_equal(out.ranges_m[none], -1.0)
    np.testing.assert_allclose(out.ranges_m[~none], msg.ranges_m[~none], rtol=0, atol=step / 2)


def test_compact_poses_take_under_a_third_of_float32() -> None:
    msg = _poses16(np.arange(15) < 7)  # 7 of 15 observed, as in forest-16
    compact, f32 = len(encode(msg, COMPACT)), len(encode(msg, FLOAT32))
    assert compact <= 100 and compact < f32 / 3
    pvo = SAMPLES[3]
    assert len(encode(pvo, COMPACT)) <= 21 < len(encode(pvo, FLOAT32))


def test_compact_poses_without_flags_or_ranges_mean_none_observed_and_no_ranges() -> None:
    out = decode(encode(SAMPLES[4], COMPACT))
    assert isinstance(out, PosesMsg)
    np.testing.assert_array_equal(out.observed, [False, False])
    np.testing.assert_array_equal(out.ranges_m, [-1.0, -1.0])
    empty = decode(encode(SAMPLES[5], COMPACT))
    assert isinstance(empty, PosesMsg) and empty.ids.size == 0 and empty.t.shape == (0, 3)


def test_compact_step_grows_with_the_largest_length_instead_of_saturating() -> None:
    msg = PosesMsg(
        frame=1,
        drone=0,
        ids=np.array([1, 2]),
        t=np.array([[40.0, -0.0123, 1.0], [-3.0, 2.0, 1.0]]),
        var=np.ones(2),
        observed=np.array([True, True]),
        ranges_m=np.array([100.0, 3.0]),
    )
    assert _fields(msg, COMPACT)[6] == 5  # 32 mm steps: 4094 of them hold a 100 m range
    out = decode(encode(msg, COMPACT))
    assert isinstance(out, PosesMsg)
    np.testing.assert_allclose(out.t, msg.t, rtol=0, atol=16e-3 + 1e-9)
    np.testing.assert_allclose(out.ranges_m, msg.ranges_m, rtol=0, atol=16e-3 + 1e-9)


def test_compact_saturation_rules() -> None:
    """The compact encoder never fails on a large value: it saturates. What saturates
    beyond a field's physical bound is then rejected by the receiver (BoundsError)."""
    big = PosesMsg(
        frame=1,
        drone=0,
        ids=np.array([1, 2, 3]),
        t=np.array([[4000.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]]),
        var=np.array([0.0, 1e9, 1.0]),
        observed=np.array([True, True, True]),
        ranges_m=np.array([np.nan, np.inf, 600.0]),
    )
    out = decode(encode(big, COMPACT))
    assert isinstance(out, PosesMsg)
    assert out.t[0, 0] == pytest.approx(4000.0, abs=qz.length_step_m(qz.MAX_STEP_EXP))
    np.testing.assert_allclose(out.var, [2.0**-16, 2.0**15.875, 1.0])  # log2 codes saturate
    assert out.ranges_m[0] == out.ranges_m[1] == -1.0  # no code for nan and inf: "none"
    far = PosesMsg(
        1, 0, np.array([1]), np.array([[5e6, 0.0, 0.0]]), np.array([1.0]), np.array([True])
    )
    far_enc = msgpack.unpackb(encode(far, COMPACT), raw=False)
    step = qz.length_step_m(far_enc[6])
    assert step == qz.length_step_m(qz.MAX_STEP_EXP)  # saturated: the largest step, 67 km
    with pytest.raises(BoundsError, match="t holds values outside"):
        decode(encode(far, COMPACT))
    with pytest.raises(BoundsError, match="pvo holds values outside"):  # float16: 65504
        decode(encode(PvoMsg(1, 0, np.array([1e6, -1e6, 0.0, 0.1, 0.0, 0.0])), COMPACT))
    pvo = decode(encode(PvoMsg(1, 0, np.array([0.5, -0.5, 0.0, 0.1, 0.0, 0.0])), COMPACT))
    assert isinstance(pvo, PvoMsg) and pvo.pvo[3] == pytest.approx(0.1, rel=2**-11)


def test_compact_state_keeps_yaw_positions_and_variances() -> None:
    from estimator.geometry import pose_from_rotvec
    from estimator.relocalize import level

    msg = SAMPLES[8]
    assert isinstance(msg, StateMsg)
    out = decode(encode(msg, COMPACT))
    assert isinstance(out, StateMsg)
    np.testing.assert_array_equal(out.ids, msg.ids)
    np.testing.assert_array_equal(out.rotvec[:, :2], 0.0)
    np.testing.assert_allclose(
        level(pose_from_rotvec(out.rotvec, out.t)),
        level(pose_from_rotvec(msg.rotvec, msg.t)),
        atol=1e-3,
    )
    np.testing.assert_allclose(out.var, msg.var, rtol=2 ** (1 / 16) - 1)


@pytest.mark.parametrize(
    "msg",
    [
        PosesMsg(1, 0, np.array([2, 1]), np.zeros((2, 3)), np.ones(2)),
        PosesMsg(1, 0, np.array([1, 1]), np.zeros((2, 3)), np.ones(2)),
        PosesMsg(1, 0, np.array([64]), np.zeros((1, 3)), np.ones(1)),
        PosesMsg(1, 0, np.array([1, 2]), np.zeros((2, 3)), np.ones(2), np.array([True])),
    ],
    ids=["unsorted", "duplicate", "id-64", "flags-length"],
)
def test_compact_encode_refuses_ids_or_shapes_it_cannot_carry(msg: Message) -> None:
    with pytest.raises(ValueError):
        encode(msg, COMPACT)


def test_compact_leaves_out_non_finite_numbers(caplog: pytest.LogCaptureFixture) -> None:
    poses = PosesMsg(
        frame=1,
        drone=0,
        ids=np.array([1, 2, 3]),
        t=np.array([[np.nan, 0.0, 0.0], [1.0, 1.0, 1.0], [np.inf, 0.0, 0.0]]),
        var=np.array([1.0, np.inf, 1.0]),
        observed=np.array([True, True, False]),  # the unobserved inf is not sent anyway
    )
    out = decode(encode(poses, COMPACT))
    assert isinstance(out, PosesMsg)
    np.testing.assert_array_equal(out.observed, [False, False, False])
    assert "2 target(s) with non-finite numbers" in caplog.text
    state = StateMsg(
        2,
        0,
        np.array([1, 2]),
        np.zeros((2, 3)),
        np.array([[1.0, 0, 0], [np.nan, 0, 0]]),
        np.ones(2),
    )
    out_state = decode(encode(state, COMPACT))
    assert isinstance(out_state, StateMsg)
    np.testing.assert_array_equal(out_state.ids, [1])
    with pytest.raises(MessageError, match="non-finite"):  # rejected on receipt, as float32
        decode(encode(PvoMsg(1, 0, np.array([0.0, np.nan, np.inf, 0, 0, 0])), COMPACT))


def test_every_encoding_has_its_own_kind_byte() -> None:
    kinds = {_fields(s, e)[1] for s in SAMPLES[3:5] + SAMPLES[8:9] for e in WireEncoding}
    assert len(kinds) == 9
    # a float32 layout under the compact kind byte is rejected, not misread
    f = _fields(SAMPLES[3], FLOAT32)
    f[1] = kind_code(Kind.PVO, COMPACT)
    with pytest.raises(MessageError, match="pvo"):
        decode(_pack(f))


def _compact_bad_cases() -> list[tuple[str, bytes]]:
    pv, po, st_ = SAMPLES[3], SAMPLES[7], SAMPLES[8]
    return [
        ("ids-mask-negative", _with(po, 4, -1, COMPACT)),
        ("ids-mask-int64-min", _with(po, 4, -(2**63), COMPACT)),
        ("ids-mask-bytes", _with(po, 4, b"\x0d", COMPACT)),
        ("observed-mask-beyond-k", _with(po, 5, 1 << 3, COMPACT)),
        ("observed-mask-bool", _with(po, 5, True, COMPACT)),
        ("step-16", _with(po, 6, 16, COMPACT)),
        ("step-negative", _with(po, 6, -1, COMPACT)),
        ("t-one-row-short", _with(po, 7, b"\x00" * 5, COMPACT)),
        ("t-f32", _with(po, 7, np.zeros((2, 3), "<f4").tobytes(), COMPACT)),
        ("var-length", _with(po, 8, b"\x00" * 3, COMPACT)),
        ("ranges-length", _with(po, 9, b"\x00" * 4, COMPACT)),
        ("ranges-padding-bit", _with(po, 9, b"\x00\x00\x00\x00\x80", COMPACT)),
        ("ranges-list", _with(po, 9, [1, 2, 3], COMPACT)),
        ("pvo-f16-inf", _with(pv, 4, np.r_[np.zeros(5), np.inf].astype("<f2").tobytes(), COMPACT)),
        ("pvo-f16-nan", _with(pv, 4, np.full(6, np.nan, "<f2").tobytes(), COMPACT)),
        ("pvo-f32-size", _with(pv, 4, np.zeros(6, "<f4").tobytes(), COMPACT)),
        ("state-ids-mask-float", _with(st_, 4, 6.0, COMPACT)),
        ("state-yaw-length", _with(st_, 6, b"\x00" * 12, COMPACT)),
        ("state-t-length", _with(st_, 7, b"\x00" * 6, COMPACT)),
        ("state-var-length", _with(st_, 8, b"\x00", COMPACT)),
    ]


COMPACT_BAD = _compact_bad_cases()


@pytest.mark.parametrize("payload", [p for _, p in COMPACT_BAD], ids=[n for n, _ in COMPACT_BAD])
def test_malformed_compact_fields_are_rejected(payload: bytes) -> None:
    with pytest.raises(MessageError):
        decode(payload)


# ---- fuzz ----------------------------------------------------------------------------------


@FUZZ
@given(st.binary(max_size=600))
def test_fuzz_random_bytes(payload: bytes) -> None:
    _decode_or_message_error(payload)


@FUZZ
@given(st.data())
def test_fuzz_mutated_valid_payloads(data: st.DataObject) -> None:
    buf = bytearray(data.draw(st.sampled_from(ALL_PAYLOADS)))
    for _ in range(data.draw(st.integers(1, 6))):
        op = data.draw(st.sampled_from(["flip", "set", "insert", "delete", "truncate"]))
        if not buf:
            break
        i = data.draw(st.integers(0, len(buf) - 1))
        if op == "flip":
            buf[i] ^= 1 << data.draw(st.integers(0, 7))
        elif op == "set":
            buf[i] = data.draw(st.integers(0, 255))
        elif op == "insert":
            buf[i:i] = data.draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del buf[i : i + data.draw(st.integers(1, 8))]
        else:
            del buf[i:]
    _decode_or_message_error(bytes(buf))


_leaf = (
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**64 - 1)
    | st.sampled_from([-2, -1, 0, 1, 3, 6, 15, 16, 63, 64, 255, 256, 2**31, 2**62, 2**64 - 1])
    | st.floats()
    | st.text(max_size=6)
    | st.sampled_from(["end", "pvo"])
    | st.binary(max_size=48)
    | st.integers(0, 8).map(lambda n: b"\x00" * (12 * n))
    | st.integers(0, 8).map(lambda n: np.full(6 * n, np.nan).tobytes())
)
_values = st.recursive(
    _leaf,
    lambda inner: (
        st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=4), inner, max_size=3)
    ),
    max_leaves=20,
)


KINDS = [1, 2, 5, 6] + [
    kind_code(k, e) for k in (Kind.PVO, Kind.POSES, Kind.STATE) for e in WireEncoding
]


@FUZZ
@given(st.sampled_from(KINDS), st.lists(_values, max_size=11))
def test_fuzz_structured_fields(kind: int, fields: list[Any]) -> None:
    _decode_or_message_error(_pack([SCHEMA_VERSION, kind, *fields]))


@FUZZ
@given(st.data())
def test_fuzz_one_field_of_a_valid_message(data: st.DataObject) -> None:
    f = _fields(data.draw(st.sampled_from(SAMPLES)), data.draw(st.sampled_from(list(WireEncoding))))
    i = data.draw(st.integers(2, len(f) - 1))
    f[i] = data.draw(_values)
    _decode_or_message_error(_pack(f))


def test_telemetry_of_older_agents_without_pgo_skipped_decodes() -> None:
    """Recordings made before pgo_skipped carry 14 telemetry fields: they still decode."""
    tel = TelemetryMsg(
        frame=3,
        drone=1,
        t_est=np.zeros((2, 3)),
        var=np.zeros(2),
        assignment=np.array([-1, 0]),
        latency_ms=1.0,
        deadline_misses=4,
        pgo_skipped=2,
    )
    fields = msgpack.unpackb(encode(tel), raw=False)
    old = decode(msgpack.packb(fields[:14]))
    assert isinstance(old, TelemetryMsg) and old.deadline_misses == 4 and old.pgo_skipped == 0
    most = 2 + sum(spec.codec.slots for _, spec in fields_of(TelemetryMsg))  # [version, kind]
    with pytest.raises(MessageError, match=rf"expected {most} \(14 from older writers\)"):
        decode(msgpack.packb(fields[:13]))


def _slot_of(cls: type, name: str) -> int:
    """The payload index of field ``name`` of a one-layout message ([version, kind] first)."""
    i = 2
    for n, spec in fields_of(cls):
        if n == name:
            return i
        i += spec.codec.slots
    raise KeyError(name)


def test_telemetry_cpu_ms_round_trips_and_older_payloads_without_it_decode() -> None:
    """cpu_ms, the frame's CPU time [ms], travels; a payload of a writer before it (it
    ends at ``initializing``) decodes with 0.0, not measured; negative or non-finite
    values are refused."""
    tel = TelemetryMsg(
        frame=3, drone=1, t_est=np.zeros((2, 3)), var=np.zeros(2),
        assignment=np.array([-1, 0]), latency_ms=1.0, initializing=1, cpu_ms=12.375,
    )  # fmt: skip
    got = decode(encode(tel))
    assert isinstance(got, TelemetryMsg) and got.cpu_ms == 12.375 and got.initializing == 1
    fields = msgpack.unpackb(encode(tel), raw=False)
    k = _slot_of(TelemetryMsg, "cpu_ms")
    assert fields[k] == 12.375
    old = decode(msgpack.packb(fields[:k]))
    assert isinstance(old, TelemetryMsg) and old.cpu_ms == 0.0 and old.initializing == 1
    with pytest.raises(BoundsError, match="cpu_ms"):
        decode(_with(tel, k, -0.5))
    for bad in (math.nan, math.inf, "1.0"):
        with pytest.raises(MessageError, match="cpu_ms"):
            decode(_with(tel, k, bad))


def test_rotations_at_the_edge_of_their_bounds_round_trip_in_every_encoding() -> None:
    """A yaw of +-pi rounds to just beyond pi in the compact code (2**-13 rad steps): an
    honest state must still pass the bounds (seen: a rejected state of nlos-5)."""
    for yaw in (np.pi, -np.pi, np.nextafter(np.pi, 0.0)):
        msg = StateMsg(3, 0, np.array([1, 2]), np.array([[0, 0, yaw]] * 2), np.ones((2, 3)),
                       np.ones(2))  # fmt: skip
        for encoding in WireEncoding:
            out = decode(encode(msg, encoding))
            assert isinstance(out, StateMsg) and abs(abs(out.rotvec[0, 2]) - np.pi) < 1e-3
    pvo = PvoMsg(3, 0, np.array([np.pi, -np.pi, 0.0, 0.0, 0.0, 0.0]))
    for encoding in WireEncoding:
        assert isinstance(decode(encode(pvo, encoding)), PvoMsg)


def test_poses_bearings_travel_only_when_given() -> None:
    """The cold start's bearings: an empty array leaves the payload as it was (plan-mode
    runs keep their bytes), a given one round-trips in every encoding (float16)."""
    base = PosesMsg(3, 1, np.array([0, 2]), np.ones((2, 3)), np.ones(2), np.array([True, False]),
                    np.array([4.0, -1.0]))  # fmt: skip
    b = np.array([[1.0, 0.0, 0.0], [0.0, 0.6, 0.8]])
    for encoding in WireEncoding:
        plain = encode(base, encoding)
        with_b = encode(replace(base, bearings=b), encoding)
        assert len(with_b) > len(plain)
        got = decode(with_b)
        assert isinstance(got, PosesMsg) and np.allclose(got.bearings, b, atol=1e-3)
        empty = decode(plain)
        assert isinstance(empty, PosesMsg) and empty.bearings.shape == (0, 3)
