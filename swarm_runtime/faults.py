"""Seeded fault decisions: reproducible packet loss on directed agent links.

A loss decision is a pure function of (seed, source, destination, topic, frame), so a
lockstep run with loss is reproducible whatever the order in which messages arrive.
"""

from __future__ import annotations

import hashlib

_TOPIC_IDS = {"pvo": 1, "poses": 2}


def uniform_draw(seed: int, src: int, dst: int, topic: str, frame: int) -> float:
    """A deterministic draw in [0, 1) for one message on one directed link."""
    tid = _TOPIC_IDS.get(topic, 0)
    data = f"{seed}:{src}:{dst}:{tid}:{frame}".encode()
    h = hashlib.blake2b(data, digest_size=8).digest()
    return int.from_bytes(h, "little") / 2.0**64


class LinkLoss:
    """Drops a message on link src -> dst with probability ``p`` (independent per message)."""

    def __init__(self, seed: int, p: float) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"packet loss probability must be in [0, 1], got {p}")
        self.seed = seed
        self.p = p

    def dropped(self, src: int, dst: int, topic: str, frame: int) -> bool:
        if self.p <= 0.0:
            return False
        return uniform_draw(self.seed, src, dst, topic, frame) < self.p
