"""Per-topic, per-direction byte and message counters.

Bytes are wire estimates: payload + key string + :data:`OVERHEAD_BYTES_PER_MSG` (Zenoh's
framing per message, measured in ZENOH.md: a 200 B payload on a 12-character key is about
220 B of TCP payload). Transmit counts one copy per publication (what one broadcast radio
would carry); the per-subscriber unicast fan-out is not included.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

OVERHEAD_BYTES_PER_MSG = 8
OVERHEAD_MODEL = {
    "per_message_bytes": OVERHEAD_BYTES_PER_MSG,
    "description": (
        "bytes = payload + key string + 8 B Zenoh framing per message; tx counts one copy "
        "per publication (broadcast load), not the per-subscriber unicast fan-out"
    ),
}


def wire_bytes(key: str, payload_len: int) -> int:
    """Estimated bytes a message occupies on the link [B]."""
    return payload_len + len(key) + OVERHEAD_BYTES_PER_MSG


@dataclass
class Counter:
    tx_bytes: int = 0
    tx_msgs: int = 0
    rx_bytes: int = 0
    rx_msgs: int = 0

    def as_list(self) -> list[int]:
        return [self.tx_bytes, self.tx_msgs, self.rx_bytes, self.rx_msgs]


class Meter:
    """Thread-safe counters keyed by topic; :meth:`take` returns and resets the deltas."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._delta: dict[str, Counter] = {}
        self._total: dict[str, Counter] = {}

    def _add(self, topic: str, tx: bool, nbytes: int) -> None:
        with self._lock:
            for table in (self._delta, self._total):
                c = table.setdefault(topic, Counter())
                if tx:
                    c.tx_bytes += nbytes
                    c.tx_msgs += 1
                else:
                    c.rx_bytes += nbytes
                    c.rx_msgs += 1

    def tx(self, topic: str, key: str, payload_len: int) -> None:
        self._add(topic, True, wire_bytes(key, payload_len))

    def rx(self, topic: str, key: str, payload_len: int) -> None:
        self._add(topic, False, wire_bytes(key, payload_len))

    def take(self) -> dict[str, list[int]]:
        """Counts since the last call: {topic: [tx_bytes, tx_msgs, rx_bytes, rx_msgs]}."""
        with self._lock:
            out = {k: v.as_list() for k, v in self._delta.items()}
            self._delta = {}
        return out

    def totals(self) -> dict[str, list[int]]:
        with self._lock:
            return {k: v.as_list() for k, v in self._total.items()}
