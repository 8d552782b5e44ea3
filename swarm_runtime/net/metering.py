"""Per-topic, per-direction byte and message counters.

Bytes are wire estimates: what one message adds to the TCP payload of its link, modelled
by direction from what Zenoh puts on the wire (zenoh 1.x, client sessions through a
router: every topology but the peer mesh, which is not measured):

- **Transmit** (:func:`wire_bytes`, ``Direction.TX``): ``payload + TX_OVERHEAD_BYTES_PER_MSG``. The
  agents put through declared publishers; Zenoh sends the key once, in the declaration
  (key + 31 B on loopback, a one-off that the meter leaves out), and then a numeric key
  id with every put. Measured on loopback, one put per batch: a put is payload + 11 B on
  the client's socket, whatever the key length.
- **Receive** (``Direction.RX``): ``payload + key + RX_OVERHEAD_BYTES_PER_MSG``. The router
  forwards each sample with its full key and its own framing, including the timestamp
  it stamps on every sample (``timestamping.enabled.router`` is on by default): payload
  + key + 36 B on loopback, one sample per batch, and + key + 11 B with router
  timestamping off. The router batches samples that arrive together for one
  subscriber, which shares the batch and frame headers.

The two constants are what ``tests/integration/test_netns.py`` measures against the
kernel's TCP byte counts (four hosts as network namespaces, realtime over TCP): the
per-message overhead that makes the meter equal the kernel. They also amortize what is
not a message: the session handshake, the declarations, liveliness and keep-alives.
Implied overhead [B/msg] per agent host, and the meter against the kernel with 13 / 22:

==============================  ==========  ==========  ===============  ===============
run, encoding                   tx implied  rx implied  meter/tcp tx     meter/tcp rx
==============================  ==========  ==========  ===============  ===============
5 drones, 10 s, compact         12.8-13.0   21.8-22.1   -0.0% .. +0.2%   -0.2% .. +0.3%
5 drones, 10 s, float32         12.5-13.1   22.0-22.2   -0.1% .. +0.3%   -0.2% .. +0.0%
forest-8, 26 s, compact         11.6-11.7   21.2-21.5   +0.9% .. +1.0%   +0.7% .. +0.9%
forest-8, 26 s, float32         10.8-11.0   22.3-22.4   +1.1% .. +1.2%   -0.3% .. -0.2%
==============================  ==========  ==========  ===============  ===============

The former model, payload + key + 8 B both ways, read +15.3% / -17.4% (tx / rx) on the
5-drone compact run. The fixed costs weigh less in longer runs (tx 11 B/msg on forest-8,
the loopback figure); the receive constant depends on how much the router batches.

Transmit counts one copy per publication (what one broadcast radio would carry); the
per-subscriber unicast fan-out is not included.
"""

from __future__ import annotations

import enum
import threading
from dataclasses import dataclass

TX_OVERHEAD_BYTES_PER_MSG = 13
"""Zenoh framing of one put by a declared publisher, key id included [B]."""
RX_OVERHEAD_BYTES_PER_MSG = 22
"""Zenoh framing of one sample the router forwards, key string excluded [B]."""
OVERHEAD_BYTES_PER_MSG = TX_OVERHEAD_BYTES_PER_MSG
"""The transmit overhead under its former name (the model had one constant) [B]."""

OVERHEAD_MODEL = {
    "tx_per_message_bytes": TX_OVERHEAD_BYTES_PER_MSG,
    "rx_per_message_bytes": RX_OVERHEAD_BYTES_PER_MSG,
    "description": (
        f"tx bytes = payload + {TX_OVERHEAD_BYTES_PER_MSG} B per message (declared "
        f"publisher: the key travels once, as an id afterwards); rx bytes = payload + key "
        f"+ {RX_OVERHEAD_BYTES_PER_MSG} B (the router forwards the full key with its "
        "framing and timestamp); tx counts one copy per publication (broadcast load), "
        "not the per-subscriber unicast fan-out"
    ),
}


class Direction(enum.Enum):
    """Which side of a link a message is counted on."""

    TX = "tx"
    RX = "rx"


def wire_bytes(key: str, payload_len: int, direction: Direction = Direction.TX) -> int:
    """Estimated bytes a message adds to its link's TCP payload [B].

    TX: payload + :data:`TX_OVERHEAD_BYTES_PER_MSG` (the key is declared once, not sent
    with each put); RX: payload + key + :data:`RX_OVERHEAD_BYTES_PER_MSG`.
    """
    if direction is Direction.TX:
        return payload_len + TX_OVERHEAD_BYTES_PER_MSG
    return payload_len + len(key) + RX_OVERHEAD_BYTES_PER_MSG


@dataclass
class Counter:
    tx_bytes: int = 0
    tx_msgs: int = 0
    rx_bytes: int = 0
    rx_msgs: int = 0

    def as_list(self) -> list[int]:
        return [self.tx_bytes, self.tx_msgs, self.rx_bytes, self.rx_msgs]


class Meter:
    """Thread-safe counters keyed by topic; :meth:`take` returns and resets the deltas.

    A sample received on a key this meter has sent on is the session's own put, which
    Zenoh hands back locally: it crossed no link. It is counted at its transmit size, so
    that taking the transmit totals out of the receive totals (what
    ``agents.agent._wire_totals`` does for the topics an agent both sends and subscribes
    to) leaves exactly what crossed the link.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._delta: dict[str, Counter] = {}
        self._total: dict[str, Counter] = {}
        self._sent_keys: set[str] = set()

    def _add(self, topic: str, tx: bool, nbytes: int) -> None:
        for table in (self._delta, self._total):
            c = table.setdefault(topic, Counter())
            if tx:
                c.tx_bytes += nbytes
                c.tx_msgs += 1
            else:
                c.rx_bytes += nbytes
                c.rx_msgs += 1

    def tx(self, topic: str, key: str, payload_len: int) -> None:
        with self._lock:
            self._sent_keys.add(key)
            self._add(topic, True, wire_bytes(key, payload_len, Direction.TX))

    def rx(self, topic: str, key: str, payload_len: int) -> None:
        with self._lock:
            local = key in self._sent_keys
            direction = Direction.TX if local else Direction.RX
            self._add(topic, False, wire_bytes(key, payload_len, direction))

    def take(self) -> dict[str, list[int]]:
        """Counts since the last call: {topic: [tx_bytes, tx_msgs, rx_bytes, rx_msgs]}."""
        with self._lock:
            out = {k: v.as_list() for k, v in self._delta.items()}
            self._delta = {}
        return out

    def totals(self) -> dict[str, list[int]]:
        with self._lock:
            return {k: v.as_list() for k, v in self._total.items()}
