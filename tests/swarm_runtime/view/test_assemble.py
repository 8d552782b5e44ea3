"""Frames from a stream of messages: complete, given up on, or dropped when behind."""

from __future__ import annotations

import numpy as np

from swarm_runtime.view.assemble import FrameAssembler
from swarm_runtime.wire import TelemetryMsg, TruthMsg


def _truth(k: int, n: int = 2) -> TruthMsg:
    return TruthMsg(k, k / 10, np.zeros((n, 6)), tuple(np.zeros(0, int) for _ in range(n)))


def _tel(k: int, i: int, n: int = 2) -> TelemetryMsg:
    return TelemetryMsg(
        k, i, np.zeros((n, 3)), np.zeros(n, np.float32), np.full(n, -1, np.int16), 1.0
    )


def test_a_frame_is_ready_once_its_truth_and_every_telemetry_are_in() -> None:
    a = FrameAssembler()
    a.add(_tel(0, 1))
    a.add(_truth(0))
    assert a.ready() == []
    a.add(_tel(0, 0))
    (parts,) = a.ready()
    assert parts.frame == 0 and set(parts.telemetry) == {0, 1}
    a.add(_tel(0, 0))  # late duplicate of a frame handed out: ignored
    assert a.ready() == [] and a.dropped == 0


def test_an_incomplete_frame_is_drawn_once_later_truth_came() -> None:
    a = FrameAssembler(patience=2)
    a.add(_truth(0))
    a.add(_tel(0, 0))
    a.add(_truth(1))
    assert a.ready() == []
    a.add(_truth(2))
    got = a.ready()
    assert [p.frame for p in got] == [0] and set(got[0].telemetry) == {0}


def test_a_viewer_that_is_behind_draws_only_the_newest_frames() -> None:
    a = FrameAssembler(keep=2)
    for k in range(5):
        a.add(_truth(k))
        a.add(_tel(k, 0))
        a.add(_tel(k, 1))
    assert [p.frame for p in a.ready()] == [3, 4]
    assert a.dropped == 3


def test_flush_hands_out_what_has_truth_and_drops_the_rest() -> None:
    a = FrameAssembler()
    a.add(_truth(0))
    a.add(_tel(1, 0))  # frame 1 never got its truth
    assert [p.frame for p in a.ready(flush=True)] == [0]
    assert a.dropped == 1
