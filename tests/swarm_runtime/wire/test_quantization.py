"""Number formats of the compact encoding: exact round trips of codes, rounding bounds,
saturation, the step choice."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_runtime.wire import quantization as qz


@pytest.mark.parametrize("n", [0, 1, 2, 3, 7, 15, 45])
def test_positions_round_trip_within_half_a_step(n: int) -> None:
    rng = np.random.default_rng(n)
    x = rng.uniform(-16.0, 16.0, n)
    exp = qz.length_step_exp(x, np.zeros(0))
    step = qz.length_step_m(exp)
    data = qz.pack_positions(x, step)
    assert len(data) == qz.packed_size(n) == (12 * n + 7) // 8
    np.testing.assert_allclose(qz.unpack_positions(data, n, step), x, rtol=0, atol=step / 2)


def test_every_code_survives_packing() -> None:
    codes = np.arange(-qz.POSITION_MAX, qz.POSITION_MAX + 1)
    out = qz.unpack_positions(qz.pack_positions(codes * 1.0, 1.0), codes.size, 1.0)
    np.testing.assert_array_equal(out, codes)
    r = np.arange(qz.RANGE_MAX + 1, dtype=float)
    np.testing.assert_array_equal(qz.unpack_ranges(qz.pack_ranges(r, 1.0), r.size, 1.0), r)


def test_set_padding_bits_are_rejected() -> None:
    data = bytearray(qz.pack_ranges(np.array([1.0]), 1.0))  # 12 bits in 2 bytes
    data[1] |= 0x10
    with pytest.raises(ValueError, match="padding"):
        qz.unpack_ranges(bytes(data), 1, 1.0)


def test_step_is_the_smallest_power_of_two_that_holds_the_largest_value() -> None:
    z = np.zeros(0)
    assert qz.length_step_exp(z, z) == 0
    assert qz.length_step_exp(np.array([2.047]), z) == 0  # 2047 steps of 1 mm
    assert qz.length_step_exp(np.array([-2.048]), z) == 1
    assert qz.length_step_exp(np.array([14.3]), np.array([25.0])) == 3
    assert qz.length_step_exp(z, np.array([4.095])) == 1  # 4094 codes of 1 mm hold 4.094 m
    assert qz.length_step_exp(np.array([1e12]), z) == qz.MAX_STEP_EXP


def test_ranges_none_and_saturation() -> None:
    r = np.array([-1.0, np.nan, np.inf, 0.0, 1e9])
    out = qz.unpack_ranges(qz.pack_ranges(r, 0.01), r.size, 0.01)
    np.testing.assert_allclose(out, [-1.0, -1.0, -1.0, 0.0, qz.RANGE_MAX * 0.01])


def test_variance_codes_are_within_4_4_percent_and_saturate() -> None:
    v = np.geomspace(2.0**-16, 2.0**15.875, 500)
    out = qz.var_of_u8(qz.var_to_u8(v))
    np.testing.assert_allclose(out, v, rtol=2 ** (1 / 16) - 1)
    np.testing.assert_allclose(
        qz.var_of_u8(qz.var_to_u8(np.array([0.0, -1.0, 1e-9, 1e9]))),
        [2.0**-16, 2.0**-16, 2.0**-16, 2.0**15.875],
    )


def test_angles_hold_plus_minus_pi() -> None:
    a = np.linspace(-np.pi, np.pi, 101)
    out = qz.angles_to_i16(a) * qz.ANGLE_STEP_RAD
    np.testing.assert_allclose(out, a, rtol=0, atol=qz.ANGLE_STEP_RAD / 2)


def test_masks_round_trip() -> None:
    ids = np.array([0, 3, 15, 63])
    assert qz.mask_of_ids(ids) == 1 | 8 | 1 << 15 | 1 << 63
    np.testing.assert_array_equal(qz.ids_of_mask(qz.mask_of_ids(ids)), ids)
    assert qz.ids_of_mask(0).size == 0
    flags = np.array([True, False, False, True, True])
    np.testing.assert_array_equal(qz.flags_of_mask(qz.mask_of_flags(flags), 5), flags)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 4, 5, 16, 45])
def test_byte_unpacking_equals_the_bit_layout(n: int) -> None:
    """The byte arithmetic of ``_unpack`` reads the little-endian bit layout of ``_pack``."""
    codes = np.random.default_rng(n).integers(0, 2**qz.LENGTH_BITS, n)
    data = qz._pack(codes)
    bits = np.unpackbits(np.frombuffer(data, np.uint8), bitorder="little")[: n * qz.LENGTH_BITS]
    by_bits = bits.reshape(n, qz.LENGTH_BITS).astype(np.int64) @ (1 << np.arange(qz.LENGTH_BITS))
    np.testing.assert_array_equal(qz._unpack(data, n), by_bits)
    np.testing.assert_array_equal(qz._unpack(data, n), codes)


def test_masks_of_every_width() -> None:
    for k in (1, 8, 15, 16, 63, 64):
        flags = np.random.default_rng(k).random(k) < 0.5
        np.testing.assert_array_equal(qz.flags_of_mask(qz.mask_of_flags(flags), k), flags)
    assert qz.ids_of_mask(2**64 - 1).tolist() == list(range(64))
