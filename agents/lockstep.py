"""Many agents in one process, their messages passed in memory, frame by frame in lockstep.

The one in-process driver of :class:`~agents.core.AgentCore`: ``swarm run --offline``
(:mod:`swarm_runtime.run.offline`), the training data (``lockstep_front_ends``) and the
benchmarks run the swarm through it. A frame is the agents' protocol with every message
delivered at once: every agent's PVO to every other, then every front end, then each
agent finishes its frame; the full states due after it are delivered last, so they count
towards the next frame, as over the network.

A :class:`Post` hook sees every message an agent sends and returns what the receivers
get: the offline run passes it through the wire codec, meters and records it; by default
it is handed over as it is.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from agents.core import AgentCore, FrameOutput
from swarm_runtime.errors import MessageError
from swarm_runtime.wire import (
    Message,
    PosesMsg,
    PvoMsg,
    SensorsMsg,
    StateMsg,
    TelemetryMsg,
    WireEncoding,
    decode,
    encode,
    keys,
)
from swarm_runtime.wire.fields import BoundsError
from swarm_runtime.wire.keys import Topic

Post = Callable[[str, Message], tuple[int, Message]]
"""(key, message sent) -> (payload bytes, message as the receivers get it)."""


def hand_over(key: str, msg: Message) -> tuple[int, Message]:
    """The default :data:`Post`: the message itself, no payload."""
    return 0, msg


def through_wire(encoding: WireEncoding) -> Callable[[str, Message], tuple[bytes, Message]]:
    """A post through the wire codec (agent messages in ``encoding``): (payload, the
    message as decoded from it)."""

    def post(key: str, msg: Message) -> tuple[bytes, Message]:
        payload = encode(msg, encoding)
        return payload, decode(payload)

    return post


@dataclass
class AgentFrame:
    """One agent's frame: its output, its telemetry, the state it sent (if due), and the
    seconds it spent in each step (``start``, ``share``, ``finish``) and in posting its
    messages (``post``). Its telemetry's ``cpu_ms``: the thread's CPU time in its steps,
    posts and receipts since its previous telemetry (the states it got after a frame
    count towards the next, as over the network)."""

    output: FrameOutput
    telemetry: TelemetryMsg
    state: StateMsg | None
    seconds: dict[str, float] = field(default_factory=dict)


class LockstepSwarm:
    """``cores`` (any drones of one scenario) exchanging messages in memory under
    ``run_id``; lists per agent follow the order of ``cores``."""

    def __init__(self, cores: Sequence[AgentCore], run_id: str, post: Post = hand_over) -> None:
        self.cores = list(cores)
        self.run_id = run_id
        self.post = post
        self._index = {core.drone: k for k, core in enumerate(self.cores)}
        self._cpu = [0.0] * len(self.cores)  # [s] each core's CPU since its last telemetry

    def frame(self, sensors: Sequence[SensorsMsg]) -> list[AgentFrame]:
        """Run one frame; ``sensors``: each agent's, in the order of the cores."""
        secs: list[dict[str, float]] = [{"post": 0.0} for _ in self.cores]
        got = [self._arrive(core, msg, secs) for core, msg in zip(self.cores, sensors, strict=True)]
        self._deliver(self._step("start", lambda c: c.start(got[self._index[c.drone]]), secs))
        self._deliver(self._step("share", lambda c: c.share(), secs))
        outs: list[FrameOutput] = []
        for k, (core, s) in enumerate(zip(self.cores, secs, strict=True)):
            c0, t0 = time.thread_time(), time.perf_counter()
            outs.append(core.finish())
            s["finish"] = time.perf_counter() - t0
            self._cpu[k] += time.thread_time() - c0
        frames = []
        states = []
        for k, (core, out, s) in enumerate(zip(self.cores, outs, secs, strict=True)):
            latency_ms = (s["start"] + s["share"] + s["finish"]) * 1e3
            state = core.state() if core.state_due() else None
            cpu_ms, self._cpu[k] = self._cpu[k] * 1e3, 0.0
            frames.append(AgentFrame(out, core.telemetry(out, latency_ms, cpu_ms), state, s))
            if state is not None:
                key = self._key(core, Topic.STATE)
                states.append((core.drone, key, self._post(core.drone, key, state, secs)))
        self._deliver(states)
        return frames

    def _arrive(self, core: AgentCore, msg: SensorsMsg, secs: list[dict[str, float]]) -> SensorsMsg:
        """``core``'s sensors as they arrive (posted, through its door)."""
        key = keys.sensors(self.run_id, core.drone)
        nbytes, got = self._post(core.drone, key, msg, secs)
        if isinstance(got, MessageError):  # the simulator's own sensors: nothing to fall back to
            raise got
        c0 = time.thread_time()
        core.receive(key, got, nbytes)
        self._cpu[self._index[core.drone]] += time.thread_time() - c0
        assert isinstance(got, SensorsMsg)
        return got

    def _key(self, core: AgentCore, topic: Topic) -> str:
        return keys.swarm(self.run_id, core.drone, topic)

    def _post(
        self, drone: int, key: str, msg: Message, secs: list[dict[str, float]]
    ) -> tuple[int, Message | MessageError]:
        """``post`` the message (timed); a message the post's wire refuses is the error,
        which every receiver counts as a rejected payload."""
        c0, t0 = time.thread_time(), time.perf_counter()
        try:
            out: tuple[int, Message | MessageError] = self.post(key, msg)
        except MessageError as err:
            out = (0, err)
        secs[self._index[drone]]["post"] += time.perf_counter() - t0
        self._cpu[self._index[drone]] += time.thread_time() - c0
        return out

    def _step(
        self,
        name: str,
        step: Callable[[AgentCore], PvoMsg | PosesMsg],
        secs: list[dict[str, float]],
    ) -> list[_Posted]:
        """Every agent's ``step`` (timed), each message posted."""
        out = []
        for k, (core, s) in enumerate(zip(self.cores, secs, strict=True)):
            c0, t0 = time.thread_time(), time.perf_counter()
            msg = step(core)
            s[name] = time.perf_counter() - t0
            self._cpu[k] += time.thread_time() - c0
            key = self._key(core, Topic.PVO if isinstance(msg, PvoMsg) else Topic.POSES)
            out.append((core.drone, key, self._post(core.drone, key, msg, secs)))
        return out

    def _deliver(self, batch: list[_Posted]) -> None:
        """Hand every agent its neighbours' messages (the core's door applies the loss;
        its CPU time counts as the receiver's): with a bounded neighbourhood
        (``estimator.max_neighbours``) only its members' messages, as the networked
        agent subscribes only to their keys."""
        by_src: dict[int, list[_Posted]] = {}
        for item in batch:
            by_src.setdefault(item[0], []).append(item)
        for core in self.cores:
            # a bounded neighbourhood picks its members' messages out (a subscription's
            # filter, not the agent's work: outside its CPU time)
            mine = (
                batch
                if core.hood.everyone
                else [it for src in sorted(core.hood.members) for it in by_src.get(src, ())]
            )
            c0 = time.thread_time()
            for src, key, (nbytes, msg) in mine:
                if src == core.drone:
                    continue
                if isinstance(msg, MessageError):
                    core.reject(key, str(msg), isinstance(msg, BoundsError))
                else:
                    core.receive(key, msg, nbytes)
            self._cpu[self._index[core.drone]] += time.thread_time() - c0


_Posted = tuple[int, str, tuple[int, "Message | MessageError"]]  # (sender, key, post's result)
