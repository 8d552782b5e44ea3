"""Network emulation: one-way delay with jitter, and a rate cap per sending agent.

Applied at the receiving agent's door (``AgentCore.receive``), after the injected loss:
each receiver decides, for every message of a neighbour, when it is delivered, or that
the sender's rate cap dropped it. Decisions are seeded and, in lockstep, made in
simulated time, so a delayed lockstep run is reproducible: a message sent at frame k with
delay d is delivered at the first frame at or after k + d. In realtime they are made on
the receiver's clock from when the sample arrived.

- **Delay**: ``mean_ms`` plus a normal jitter of ``jitter_ms`` (never below 0), drawn
  per (seed, src, dst, topic, frame) like the loss; the delay of a link is its
  ``link_delay`` override, else its topic's ``topic_delay``, else ``delay``.
- **Rate cap**: every receiver runs the sender's token bucket over the sender's
  publications in order (they are the same for every receiver: the cap acts before the
  loss); a message that finds no token waits, queued behind the earlier ones; one that
  does not fit in the queue is dropped.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass, field
from statistics import NormalDist
from typing import Generic, TypeVar

from swarm_runtime.faults.links import uniform_draw
from swarm_runtime.net.metering import TX_OVERHEAD_BYTES_PER_MSG
from swarm_runtime.scenario import DelayModel, RateCap, Scenario

T = TypeVar("T")
_NORMAL = NormalDist()
_DELAY_SALT = 9_191_919  # keeps the delay draws apart from the loss draws of one message


@dataclass
class _Bucket:
    """One sender's token bucket, seen by one receiver (times in the receiver's clock)."""

    cap: RateCap
    tokens: float = -1.0  # [B]; -1: not started (full at the first message)
    t: float = 0.0  # [s] when ``tokens`` was last brought up to date
    busy_until: float = 0.0  # [s] when the last queued message leaves
    queue: list[tuple[float, float]] = field(default_factory=list)  # (leaves_s, bytes)

    def depart(self, t_s: float, nbytes: float) -> float | None:
        """When a message of ``nbytes`` [B] handed over at ``t_s`` [s] leaves, or None if
        it does not fit in the queue (dropped)."""
        cap = self.cap
        if self.tokens < 0:
            self.tokens, self.t = cap.burst_bytes, t_s
        self.queue = [(leave, b) for leave, b in self.queue if leave > t_s]
        if sum(b for _, b in self.queue) + nbytes > cap.queue_bytes and self.queue:
            return None
        start = max(t_s, self.busy_until)
        self.tokens = min(cap.burst_bytes, self.tokens + (start - self.t) * cap.bytes_per_s)
        self.t = start
        wait = max(0.0, (nbytes - self.tokens) / cap.bytes_per_s)
        leave = start + wait
        self.tokens += wait * cap.bytes_per_s - nbytes
        self.t = leave
        if leave > t_s:
            self.busy_until = leave
            self.queue.append((leave, nbytes))
        return leave


class NetworkEmulator:
    """The emulated network of one receiver (``dst``) in one scenario."""

    def __init__(self, scenario: Scenario, dst: int) -> None:
        f = scenario.faults
        self.seed = scenario.seed
        self.dst = dst
        self.default = f.delay
        self.topics = dict(f.topic_delay)
        self.links = {(o.src, o.dst, o.topic): DelayModel(mean_ms=o.mean_ms, jitter_ms=o.jitter_ms)
                      for o in f.link_delay}  # fmt: skip
        self.cap = f.rate_cap
        self._buckets: dict[int, _Bucket] = {}

    @property
    def active(self) -> bool:
        """Whether anything is emulated (otherwise every message is delivered at once)."""
        models = [self.default, *self.topics.values(), *self.links.values()]
        return self.cap is not None or any(m.mean_ms > 0 or m.jitter_ms > 0 for m in models)

    def model(self, src: int, topic: str) -> DelayModel:
        for key in ((src, self.dst, topic), (src, self.dst, None)):
            if key in self.links:
                return self.links[key]
        return self.topics.get(topic, self.default)  # type: ignore[call-overload]

    def delay_s(self, src: int, topic: str, frame: int) -> float:
        """The one-way delay [s] of ``src``'s ``topic`` message of ``frame`` to us."""
        m = self.model(src, topic)
        if m.jitter_ms <= 0.0:
            return m.mean_ms / 1e3
        u = uniform_draw(self.seed + _DELAY_SALT, src, self.dst, topic, frame)
        z = _NORMAL.inv_cdf(min(max(u, 1e-12), 1.0 - 1e-12))
        return max(0.0, m.mean_ms + m.jitter_ms * z) / 1e3

    def deliver_at(
        self, src: int, topic: str, frame: int, payload: int, sent_s: float
    ) -> float | None:
        """When [s, the clock of ``sent_s``] a message sent at ``sent_s`` arrives here, or
        None if the sender's rate cap dropped it. ``payload``: its payload bytes."""
        leave = sent_s
        if self.cap is not None:
            bucket = self._buckets.setdefault(src, _Bucket(self.cap))
            departed = bucket.depart(sent_s, payload + TX_OVERHEAD_BYTES_PER_MSG)
            if departed is None:
                return None
            leave = departed
        return leave + self.delay_s(src, topic, frame)


def delivery_frame(at_s: float, dt_s: float) -> int:
    """The first frame at or after the simulated time ``at_s`` [s] (frame k at k dt)."""
    return int(math.ceil(at_s / dt_s - 1e-9))


class DelayLine(Generic[T]):
    """Messages held until their delivery time, released in the order of that time (ties
    in the order they were held)."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, T]] = []
        self._seq = itertools.count()

    def __len__(self) -> int:
        return len(self._heap)

    def hold(self, at_s: float, item: T) -> None:
        heapq.heappush(self._heap, (at_s, next(self._seq), item))

    def due(self, now_s: float) -> list[T]:
        """The items whose time is at or before ``now_s``, in order (taken out)."""
        out = []
        while self._heap and self._heap[0][0] <= now_s:
            out.append(heapq.heappop(self._heap)[2])
        return out

    def next_at(self) -> float | None:
        """When the next item is due, None if none is held."""
        return self._heap[0][0] if self._heap else None
