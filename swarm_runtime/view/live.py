"""``swarm view --connect``: the live 3D view of a running swarm, from the network.

The viewer joins the swarm like ``swarm monitor``: a Zenoh client of the swarm's router
that subscribes to the truth, every drone's sensors (``sim/<run>/drone/*/sensors``) and
every agent's telemetry. It publishes nothing and declares no liveliness token, so the
world's lockstep barrier never waits for it, and the agents never hear of it.

Drop, don't block: the swarm publishes with Zenoh's default congestion control for puts,
which drops samples for a subscriber that cannot keep up instead of waiting for it.
Samples that do arrive go from Zenoh's callback threads into a :class:`DropInbox`, which
keeps the newest :data:`INBOX_CAPACITY` and drops older ones (Rerun's server can hold the
drawing loop back while a browser is slow: then the inbox drops, it never grows or
blocks); the loop draws only the newest frames
(:class:`~swarm_runtime.view.assemble.FrameAssembler` with ``keep``), counting the rest.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from swarm_runtime.errors import LaunchError, MessageError
from swarm_runtime.net.transport import SessionConfig, open_session
from swarm_runtime.process import ParentWatch
from swarm_runtime.scenario import Scenario
from swarm_runtime.view.assemble import FrameAssembler, FrameParts
from swarm_runtime.view.rerun_sink import RerunSink
from swarm_runtime.view.scene import scene_frame
from swarm_runtime.view.server import DEFAULT_GRPC_PORT, DEFAULT_WEB_PORT, ViewServer, new_stream
from swarm_runtime.view.server import serve as serve_stream
from swarm_runtime.wire import decode, keys
from swarm_runtime.world import World

log = logging.getLogger(__name__)

LIVE_KEEP = 3  # frames drawn per loop turn at most; older ready ones are skipped
INBOX_CAPACITY = 1000  # samples kept waiting (30 frames of 16 drones); older ones dropped
CONNECT_TIMEOUT_S = 60.0  # [s] to wait for the swarm's router to accept the viewer


@dataclass(frozen=True)
class ViewOptions:
    """How the view is served and what it shows.

    observers: the observers whose estimates, rays and ranges are drawn (None: all).
    host: the address printed in the URL, where a browser reaches this machine.
    """

    web_port: int = DEFAULT_WEB_PORT
    grpc_port: int = DEFAULT_GRPC_PORT
    host: str = "127.0.0.1"
    observers: frozenset[int] | None = None
    memory_limit: str = "1GiB"


@dataclass
class LiveStats:
    frames: int = 0  # frames drawn
    dropped: int = 0  # frames skipped (the viewer was behind) or never complete
    rejected: int = 0  # samples that did not decode
    samples_dropped: int = 0  # samples the inbox let go (the viewer was behind)


class DropInbox:
    """Payloads from Zenoh's callback threads, the newest ``capacity`` of them kept."""

    def __init__(self, capacity: int = INBOX_CAPACITY) -> None:
        self._queue: deque[bytes] = deque(maxlen=capacity)
        self._lock = threading.Lock()
        self._arrived = threading.Event()
        self.received = 0
        self.taken = 0

    def put(self, payload: bytes) -> None:
        """Never blocks: a full inbox drops its oldest payload."""
        with self._lock:
            self._queue.append(payload)
            self.received += 1
        self._arrived.set()

    def take(self, timeout_s: float) -> list[bytes]:
        """Everything waiting, after up to ``timeout_s`` [s] for something to arrive."""
        self._arrived.wait(timeout_s)
        with self._lock:
            self._arrived.clear()
            out = list(self._queue)
            self._queue.clear()
            self.taken += len(out)
        return out

    @property
    def dropped(self) -> int:
        with self._lock:
            return self.received - self.taken - len(self._queue)


def rate_of(parts: FrameParts, default: float) -> float:
    """The frame rate [Hz] from a frame's truth (frame / time_s), else ``default``."""
    truth = parts.truth
    if truth is None or truth.frame <= 0 or truth.time_s <= 0:
        return default
    return truth.frame / truth.time_s


def wait_for_router(config: SessionConfig, timeout_s: float, stop: threading.Event) -> None:
    """Return once a session opens on ``config`` (the router is up); LaunchError after
    ``timeout_s`` [s]."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with open_session(config):
                return
        except LaunchError:
            if time.monotonic() > deadline or stop.is_set():
                raise
            time.sleep(0.2)


class LiveView:
    """Draws what arrives on one bus into a served Rerun stream."""

    def __init__(self, run_id: str, scenario: Scenario | None, options: ViewOptions) -> None:
        self.run_id = run_id
        self.options = options
        self.rec = new_stream(f"live-{run_id}")
        self.sink = RerunSink(self.rec)
        self.rate_hz = scenario.rate_hz if scenario is not None else 10.0
        self.assembler = FrameAssembler(keep=LIVE_KEEP)
        self.inbox = DropInbox()
        self.stats = LiveStats()
        if scenario is not None:
            self.sink.world(World(scenario).obstacles)

    def serve(self) -> ViewServer:
        o = self.options
        return serve_stream(self.rec, o.web_port, o.grpc_port, o.host, o.memory_limit)

    def subscribe(self, session: zenoh.Session) -> list[zenoh.Subscriber]:
        """Subscribers to the truth, every drone's sensors and every agent's telemetry."""
        exprs = (
            keys.truth(self.run_id),
            keys.sensors_all(self.run_id),
            keys.telemetry_all(self.run_id),
        )
        inbox = self.inbox
        return [
            session.declare_subscriber(e, lambda s: inbox.put(s.payload.to_bytes())) for e in exprs
        ]

    def poll(self, timeout_s: float) -> None:
        """Take what arrived (waiting up to ``timeout_s`` [s]), draw the ready frames."""
        for payload in self.inbox.take(timeout_s):
            try:
                self.assembler.add(decode(payload))
            except MessageError:
                self.stats.rejected += 1
        for parts in self.assembler.ready():
            self.draw(parts)
        self.stats.dropped = self.assembler.dropped
        self.stats.samples_dropped = self.inbox.dropped

    def draw(self, parts: FrameParts) -> None:
        assert parts.truth is not None
        self.rate_hz = rate_of(parts, self.rate_hz)
        scene = scene_frame(
            parts.truth, parts.sensors, parts.telemetry, self.rate_hz, self.options.observers
        )
        self.sink.frame(scene)
        self.stats.frames += 1


def run_live_view(
    session: SessionConfig,
    run_id: str,
    scenario: Scenario | None,
    options: ViewOptions,
    stop: threading.Event,
    duration_s: float | None = None,
    on_served: Callable[[ViewServer], None] | None = None,
) -> LiveStats:
    """Serve the live view of run ``run_id`` until ``stop`` is set, ``duration_s`` [s]
    passed, or the launcher that started this process is gone."""
    view = LiveView(run_id, scenario, options)
    server = view.serve()
    if on_served is not None:
        on_served(server)
    wait_for_router(session, CONNECT_TIMEOUT_S, stop)
    parent = ParentWatch()
    end = time.monotonic() + duration_s if duration_s else float("inf")
    with open_session(session) as zs:
        subscribers = view.subscribe(zs)
        try:
            while not stop.is_set() and time.monotonic() < end and not parent.gone():
                view.poll(0.1)
        finally:
            for sub in subscribers:
                sub.undeclare()
    log.info("live view: %s", view.stats)
    view.rec.flush()
    return view.stats
