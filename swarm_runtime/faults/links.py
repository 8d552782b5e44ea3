"""Seeded fault decisions: reproducible packet loss, bursts and partitions on links.

A loss decision is a pure function of (seed, source, destination, topic, frame), so a
lockstep run with loss is reproducible whatever the order in which messages arrive.
"""

from __future__ import annotations

import hashlib

from swarm_runtime.scenario import BurstLoss, Scenario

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


class GilbertElliott:
    """Bursty loss on each directed link, reproducible: the state chain of link
    (src, dst, topic) is advanced frame by frame with seeded draws, so the decision for a
    frame does not depend on the order in which messages arrive."""

    def __init__(self, seed: int, cfg: BurstLoss) -> None:
        self.seed = seed
        self.cfg = cfg
        self._chains: dict[tuple[int, int, str], list[bool]] = {}  # True = bad state

    def state_bad(self, src: int, dst: int, topic: str, frame: int) -> bool:
        chain = self._chains.setdefault((src, dst, topic), [False])
        while len(chain) <= frame:
            f = len(chain)
            u = uniform_draw(self.seed + 7_777_777, src, dst, topic, f)
            bad = chain[-1]
            chain.append(u >= self.cfg.p_bad_to_good if bad else u < self.cfg.p_good_to_bad)
        return chain[frame]

    def dropped(self, src: int, dst: int, topic: str, frame: int) -> bool:
        bad = self.state_bad(src, dst, topic, frame)
        p = self.cfg.loss_bad if bad else self.cfg.loss_good
        return uniform_draw(self.seed + 3_333_333, src, dst, topic, frame) < p


class NoLoss:
    """A link that loses nothing (a rehearsal's, or a test's)."""

    def dropped(self, src: int, dst: int, topic: str, frame: int) -> bool:
        return False


class LossModel:
    """Every network fault of a scenario, decided per (src, dst, topic, frame).

    Order: a partition in force cuts the link; else a per-link override, else a per-topic
    rate, else ``packet_loss`` gives an independent loss; the Gilbert-Elliott burst model,
    when configured, drops on top of that.
    """

    def __init__(self, scenario: Scenario) -> None:
        f = scenario.faults
        self.dt_s = scenario.dt_s
        self.seed = scenario.seed
        self.faults = f
        self.burst = GilbertElliott(scenario.seed, f.burst) if f.burst is not None else None
        self._links = {(o.src, o.dst, o.topic): o.packet_loss for o in f.link_loss}

    def probability(self, src: int, dst: int, topic: str) -> float:
        for key in ((src, dst, topic), (src, dst, None)):
            if key in self._links:
                return self._links[key]
        return self.faults.topic_loss.get(topic, self.faults.packet_loss)  # type: ignore[call-overload]

    def partitioned(self, src: int, dst: int, frame: int) -> bool:
        t = frame * self.dt_s
        for part in self.faults.partitions:
            if part.start_s <= t <= part.end_s:
                gs = [k for k, g in enumerate(part.groups) if src in g]
                gd = [k for k, g in enumerate(part.groups) if dst in g]
                if gs and gd and gs[0] != gd[0]:
                    return True
        return False

    def dropped(self, src: int, dst: int, topic: str, frame: int) -> bool:
        if self.partitioned(src, dst, frame):
            return True
        if LinkLoss(self.seed, self.probability(src, dst, topic)).dropped(src, dst, topic, frame):
            return True
        return self.burst is not None and self.burst.dropped(src, dst, topic, frame)
