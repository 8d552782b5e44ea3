from __future__ import annotations

import numpy as np
import pytest

from swarm_runtime.faults.links import LinkLoss, uniform_draw
from swarm_runtime.net.metering import (
    RX_OVERHEAD_BYTES_PER_MSG,
    TX_OVERHEAD_BYTES_PER_MSG,
    Direction,
    Meter,
    wire_bytes,
)
from swarm_runtime.wire import keys


def test_loss_is_deterministic_and_has_the_right_rate() -> None:
    loss = LinkLoss(seed=3, p=0.3)
    draws = [loss.dropped(s, d, "pvo", f) for s in range(4) for d in range(4) for f in range(500)]
    again = [loss.dropped(s, d, "pvo", f) for s in range(4) for d in range(4) for f in range(500)]
    assert draws == again
    assert np.mean(draws) == pytest.approx(0.3, abs=0.02)
    assert not any(LinkLoss(3, 0.0).dropped(0, 1, "pvo", f) for f in range(100))
    assert all(LinkLoss(3, 1.0).dropped(0, 1, "pvo", f) for f in range(100))


def test_loss_draws_differ_by_link_topic_and_seed() -> None:
    base = uniform_draw(1, 0, 1, "pvo", 5)
    assert base != uniform_draw(1, 1, 0, "pvo", 5)
    assert base != uniform_draw(1, 0, 1, "poses", 5)
    assert base != uniform_draw(2, 0, 1, "pvo", 5)
    with pytest.raises(ValueError, match="probability"):
        LinkLoss(0, 1.5)


def test_meter_counts_tx_without_the_key_and_rx_with_it() -> None:
    m = Meter()
    m.tx("pvo", "swarm/r/drone/1/pvo", 31)
    m.rx("pvo", "swarm/r/drone/2/pvo", 31)
    m.rx("pvo", "swarm/r/drone/3/pvo", 31)
    tx = wire_bytes("swarm/r/drone/1/pvo", 31)
    rx = wire_bytes("swarm/r/drone/2/pvo", 31, Direction.RX)
    assert tx == 31 + TX_OVERHEAD_BYTES_PER_MSG  # declared publisher: a key id, not the key
    assert rx == 31 + 19 + RX_OVERHEAD_BYTES_PER_MSG  # the router forwards the full key
    assert m.take() == {"pvo": [tx, 1, 2 * rx, 2]}
    assert m.take() == {}
    assert m.totals()["pvo"] == [tx, 1, 2 * rx, 2]


def test_meter_counts_a_local_delivery_of_its_own_put_at_its_transmit_size() -> None:
    # Zenoh hands a session its own puts; taking tx out of rx must leave the link's bytes
    m = Meter()
    m.tx("pvo", "swarm/r/drone/1/pvo", 31)
    m.rx("pvo", "swarm/r/drone/1/pvo", 31)  # our own, delivered locally
    m.rx("pvo", "swarm/r/drone/2/pvo", 40)  # a neighbour's, through the router
    tx_b, tx_n, rx_b, rx_n = m.totals()["pvo"]
    assert (rx_b - tx_b, rx_n - tx_n) == (wire_bytes("swarm/r/drone/2/pvo", 40, Direction.RX), 1)


def test_keys_round_trip_drone_ids() -> None:
    assert keys.drone_of(keys.swarm("ab", 7, "pvo")) == 7
    assert keys.drone_of(keys.alive("ab", 12)) == 12
    assert keys.drone_of(keys.sensors("ab", 3)) == 3
    assert keys.drone_of(keys.truth("ab")) is None
    assert keys.drone_of("swarm/ab/drone/x/pvo") is None
