"""The live viewer's inbox drops, never blocks; the frame rate comes from the truth."""

from __future__ import annotations

import numpy as np

from swarm_runtime.view.assemble import FrameParts
from swarm_runtime.view.live import DropInbox, rate_of
from swarm_runtime.wire import TruthMsg


def test_a_full_inbox_drops_its_oldest_payloads() -> None:
    inbox = DropInbox(capacity=3)
    for k in range(5):
        inbox.put(bytes([k]))  # never waits for the reader
    assert inbox.take(0.0) == [b"\x02", b"\x03", b"\x04"]
    assert inbox.dropped == 2 and inbox.take(0.01) == []


def test_rate_from_the_truth_or_the_default() -> None:
    truth = TruthMsg(40, 2.0, np.zeros((1, 6)), (np.zeros(0, int),))
    assert rate_of(FrameParts(40, truth), 10.0) == 20.0
    assert rate_of(FrameParts(0), 10.0) == 10.0
