"""The neighbourhood: nearest first by UWB range, bounded, with hysteresis."""

from __future__ import annotations

import numpy as np

from agents.neighbourhood import FRESH_FRAMES, LEAVE_AFTER_S, SWAP_MARGIN_M, Neighbourhood

RATE_HZ = 10.0


def _hood(k: int | None = 2, n: int = 6) -> Neighbourhood:
    # drone 0; in the plan drones 1..5 at 1..5 m
    return Neighbourhood.start(0, n, k, RATE_HZ, np.arange(n, dtype=float))


def test_the_first_members_are_the_nearest_in_the_plan() -> None:
    assert _hood(2).members == {1, 2}
    everyone = _hood(None)
    assert everyone.everyone and everyone.members == {1, 2, 3, 4, 5}
    assert _hood(9).everyone
    assert not everyone.update(0, np.array([1]), np.array([1.0]))  # never changes


def test_a_member_out_of_range_for_long_leaves_and_the_nearest_takes_its_place() -> None:
    h = _hood(2)
    leave = int(LEAVE_AFTER_S * RATE_HZ)
    for f in range(leave - 1):  # drone 2 unranged, 3 and 4 ranged: nothing changes yet
        change = h.update(f, np.array([1, 3, 4]), np.array([1.0, 4.0, 3.0]))
        assert not change, f
    change = h.update(leave, np.array([1, 3, 4]), np.array([1.0, 4.0, 3.0]))
    assert change.left == (2,) and change.entered == (4,)  # 4 is nearer than 3
    assert h.members == {1, 4}


def test_a_newcomer_must_be_clearly_nearer_to_swap() -> None:
    h = _hood(2)
    # 3 a little nearer than member 2: no swap (hysteresis)
    assert not h.update(0, np.array([1, 2, 3]), np.array([1.0, 5.0, 5.0 - SWAP_MARGIN_M / 2]))
    change = h.update(1, np.array([1, 2, 3]), np.array([1.0, 5.0, 5.0 - 2 * SWAP_MARGIN_M]))
    assert change.entered == (3,) and change.left == (2,)
    assert h.members == {1, 3}
    # and back only when 2 is clearly nearer again, one swap per frame
    assert not h.update(2, np.array([1, 2, 3]), np.array([1.0, 0.5, 0.5 + SWAP_MARGIN_M / 2]))


def test_only_recently_ranged_drones_enter() -> None:
    h = _hood(2, n=4)
    leave = int(LEAVE_AFTER_S * RATE_HZ)
    h.update(0, np.array([3]), np.array([2.0]))  # 3 ranged once, long ago
    for f in range(1, leave + FRESH_FRAMES + 1):
        change = h.update(f, np.array([1]), np.array([1.0]))
        assert 3 not in change.entered
    assert h.members == {1}  # 2 left, and 3's range is too old to let it in
    change = h.update(leave + FRESH_FRAMES + 2, np.array([1, 3]), np.array([1.0, 2.0]))
    assert change.entered == (3,) and h.members == {1, 3}
