"""The emulated network: seeded delays with jitter, the token bucket, the delay line."""

from __future__ import annotations

import numpy as np
import pytest

from swarm_runtime.faults.network import DelayLine, NetworkEmulator, delivery_frame
from swarm_runtime.net.metering import TX_OVERHEAD_BYTES_PER_MSG
from swarm_runtime.scenario import Scenario, ScenarioError, scenario_from_dict


def _scenario(**faults: object) -> Scenario:
    return scenario_from_dict(
        {"name": "t", "duration_s": 2.0, "formation": {"drones": 4}, "faults": faults}
    )


def test_no_emulation_by_default() -> None:
    net = NetworkEmulator(_scenario(), 0)
    assert not net.active
    assert net.deliver_at(1, "pvo", 3, 100, 0.3) == 0.3


def test_a_fixed_delay_and_the_first_frame_at_or_after_it() -> None:
    net = NetworkEmulator(_scenario(delay={"mean_ms": 40}), 0)
    assert net.active
    at = net.deliver_at(1, "pvo", 3, 100, 0.3)
    assert at == pytest.approx(0.34)
    assert delivery_frame(at, 0.1) == 4  # sent at frame 3, 40 ms: delivered at frame 4
    assert delivery_frame(0.3, 0.1) == 3  # no delay: the frame itself
    assert delivery_frame(0.5, 0.1) == 5


def test_jitter_is_seeded_per_message_never_negative_and_has_its_spread() -> None:
    sc = _scenario(delay={"mean_ms": 20, "jitter_ms": 15})
    a, b = NetworkEmulator(sc, 0), NetworkEmulator(sc, 0)
    d = np.array([a.delay_s(1, "pvo", k) for k in range(4000)]) * 1e3
    assert np.array_equal(d, [b.delay_s(1, "pvo", k) * 1e3 for k in range(4000)])
    assert d.min() >= 0.0
    assert abs(np.median(d) - 20.0) < 1.0 and 12.0 < np.std(d) < 15.0  # clipped at 0
    other = [NetworkEmulator(sc, 2).delay_s(1, "pvo", k) * 1e3 for k in range(50)]
    assert not np.array_equal(d[:50], other)  # another link, other draws


def test_link_and_topic_overrides_take_precedence() -> None:
    sc = _scenario(
        delay={"mean_ms": 10},
        topic_delay={"poses": {"mean_ms": 30}},
        link_delay=[{"src": 1, "dst": 0, "mean_ms": 90}, {"src": 2, "dst": 0, "topic": "pvo"}],
    )
    net = NetworkEmulator(sc, 0)
    assert net.delay_s(1, "pvo", 0) == pytest.approx(0.09)  # the link's
    assert net.delay_s(2, "pvo", 0) == 0.0  # the link's, for that topic
    assert net.delay_s(2, "poses", 0) == pytest.approx(0.03)  # the topic's
    assert net.delay_s(3, "state", 0) == pytest.approx(0.01)  # the default
    assert NetworkEmulator(sc, 3).delay_s(1, "pvo", 0) == pytest.approx(0.01)


def test_the_rate_cap_queues_then_drops_and_refills_at_its_rate() -> None:
    cap = {"bytes_per_s": 1000, "burst_bytes": 500, "queue_bytes": 1000}
    net = NetworkEmulator(_scenario(rate_cap=cap), 0)
    size = 250 - TX_OVERHEAD_BYTES_PER_MSG  # 250 wire bytes each
    leaves = [net.deliver_at(1, "poses", k, size, 0.0) for k in range(8)]
    assert leaves[:2] == [0.0, 0.0]  # the burst
    assert leaves[2] == pytest.approx(0.25) and leaves[3] == pytest.approx(0.5)  # queued
    assert leaves[5] == pytest.approx(1.0)  # the queue holds 1000 B: four messages
    assert leaves[6] is None and leaves[7] is None  # dropped: the queue is full
    assert net.deliver_at(1, "poses", 9, size, 5.0) == 5.0  # refilled
    assert net.deliver_at(2, "poses", 0, size, 0.0) == 0.0  # another sender's bucket


def test_a_sender_under_its_cap_is_not_delayed() -> None:
    net = NetworkEmulator(_scenario(rate_cap={"bytes_per_s": 4000}), 0)
    t = np.arange(100) * 0.1
    out = [net.deliver_at(1, "pvo", k, 60, s) for k, s in enumerate(t)]
    assert out == list(t)  # 100 B every 100 ms: 1 kB/s under 4 kB/s


def test_the_delay_line_releases_in_time_order() -> None:
    line: DelayLine[str] = DelayLine()
    line.hold(0.3, "c")
    line.hold(0.1, "a")
    line.hold(0.1, "b")
    assert line.next_at() == 0.1 and len(line) == 3
    assert line.due(0.05) == []
    assert line.due(0.2) == ["a", "b"]
    assert line.due(1.0) == ["c"] and line.next_at() is None


def test_scenario_checks_the_link_delay_ids() -> None:
    with pytest.raises(ScenarioError, match="drones \\[7\\]"):
        _scenario(link_delay=[{"src": 7, "dst": 0, "mean_ms": 5}])
    with pytest.raises(ScenarioError):
        _scenario(rate_cap={"bytes_per_s": 0})
    with pytest.raises(ScenarioError):
        _scenario(delay={"mean_ms": -1})
