"""A realtime agent's PGO pacing: turns, stride, wall-time prediction."""

from __future__ import annotations

import pytest

from agents.pacing import PGO_WALL_DECAY, PGO_WALL_EMA, STRIDE_MAX, STRIDE_START, PgoPacer


def test_the_first_frames_run_at_the_start_stride_and_never_below_the_period() -> None:
    assert PgoPacer.start(1).stride == STRIDE_START
    assert PgoPacer.start(STRIDE_START + 3).stride == STRIDE_START + 3
    p = PgoPacer(period_frames=3, stride=4)
    for _ in range(5):
        p.after_frame(late=False, pgo_in_time=True)
    assert p.stride == 3


def test_turns_are_staggered_by_drone() -> None:
    p = PgoPacer(period_frames=1, stride=4)
    for frame in range(12):
        turns = [d for d in range(8) if p.turn(frame, d)]
        assert turns == [d for d in range(8) if (frame + d) % 4 == 0] and len(turns) == 2


def test_late_frames_widen_up_to_the_cap_and_frames_without_a_pgo_change_nothing() -> None:
    p = PgoPacer.start(1)
    p.after_frame(late=False, pgo_in_time=False)
    assert p.stride == STRIDE_START
    for _ in range(3 * STRIDE_MAX):
        p.after_frame(late=True, pgo_in_time=False)
    assert p.stride == STRIDE_MAX
    p.after_frame(late=True, pgo_in_time=True)  # a late frame never narrows
    assert p.stride == STRIDE_MAX


def test_the_wall_prediction_starts_at_the_first_pgo_then_follows_an_ema() -> None:
    p = PgoPacer.start(1, wall_s=0.025)  # a guess until the first PGO
    assert not p.measured and p.fits(now=0.0, end=0.03) and not p.fits(now=0.0, end=0.02)
    p.ran(0.020)
    assert p.measured and p.wall_s == pytest.approx(0.020)  # the first one replaces it
    p.ran(0.030)
    assert p.wall_s == pytest.approx(0.020 + PGO_WALL_EMA * 0.010)


def test_a_pgo_that_would_end_late_lowers_the_prediction_and_widens_the_stride() -> None:
    p = PgoPacer(period_frames=1, stride=2, wall_s=0.05)
    assert p.fits(now=1.0, end=1.06)
    assert not p.fits(now=1.0, end=1.04)
    assert p.wall_s == pytest.approx(0.05 * PGO_WALL_DECAY)
    p.after_frame(late=True, pgo_in_time=False)  # short of time and late: one step
    assert p.stride == 3 and not p.short
    p.after_frame(late=False, pgo_in_time=True)
    assert p.stride == 2


def test_an_agent_behind_still_runs_a_pgo_once_a_stride_has_passed_without_one() -> None:
    p = PgoPacer(period_frames=1, stride=2)  # whatever the stride
    assert not p.overdue(STRIDE_MAX - 2) and p.overdue(STRIDE_MAX - 1)  # none yet
    p.ran(0.01, frame=20)
    assert p.last_frame == 20
    assert not any(p.overdue(f) for f in range(20, 20 + STRIDE_MAX))
    assert p.overdue(20 + STRIDE_MAX)
    p.ran(0.01, frame=10)  # an older frame's PGO never moves the last one back
    assert p.last_frame == 20
