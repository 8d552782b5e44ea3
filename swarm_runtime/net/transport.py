"""Zenoh sessions, built in one place, and a metered :class:`Bus` over one session.

Topologies: ``router`` (one session listens, every other process is a client connecting
to it) and ``peer`` (each process listens on its own endpoint and connects to a list).
Multicast scouting is always off: endpoints are explicit (ZENOH.md: scouting delivers
nothing inside fresh network namespaces). Sessions are context managers and are always
closed: an unclosed session hangs the process at exit.
"""

from __future__ import annotations

import json
import logging
import queue
import socket
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Literal, NamedTuple

import zenoh

from swarm_runtime.errors import LaunchError
from swarm_runtime.net.metering import Meter

log = logging.getLogger(__name__)

Mode = Literal["router", "client", "peer"]


@dataclass(frozen=True)
class SessionConfig:
    """How one process joins the Zenoh network.

    mode: router | client | peer. listen / connect: endpoints such as ``tcp/127.0.0.1:7447``.
    """

    mode: Mode = "client"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    options: dict[str, Any] = field(default_factory=dict)

    def to_zenoh(self) -> zenoh.Config:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps(self.mode))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if self.listen:
            conf.insert_json5("listen/endpoints", json.dumps(list(self.listen)))
        if self.connect:
            conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        if self.mode == "peer":
            conf.insert_json5("scouting/gossip/enabled", "true")
        for key, value in self.options.items():
            conf.insert_json5(key, json.dumps(value))
        return conf


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free now on ``host`` (tiny race until it is bound again)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        port: int = s.getsockname()[1]
        return port


_ZENOH_LEVELS = {
    logging.DEBUG: "debug",
    logging.INFO: "info",
    logging.WARNING: "warn",
    logging.ERROR: "error",
}
_zenoh_log = threading.Lock()
_zenoh_log_on = False


def init_zenoh_log() -> None:
    """Let Zenoh log (once per process): at ``RUST_LOG`` if set, else at the level of
    this process's root logger (``--log-level``). Without it a router never says why it
    refused a connection (a TLS UnknownIssuer, a peer without a certificate). Zenoh
    writes its log to standard output."""
    global _zenoh_log_on
    with _zenoh_log:
        if _zenoh_log_on:
            return
        level = logging.getLogger().getEffectiveLevel()
        name = next((v for k, v in sorted(_ZENOH_LEVELS.items()) if level <= k), "error")
        zenoh.init_log_from_env_or(name)
        _zenoh_log_on = True


@contextmanager
def open_session(config: SessionConfig) -> Iterator[zenoh.Session]:
    """Open a Zenoh session (its log on, :func:`init_zenoh_log`) and close it on exit,
    whatever happens."""
    init_zenoh_log()
    try:
        session = zenoh.open(config.to_zenoh())
    except Exception as err:  # zenoh raises ZError with the reason in its text
        where = ", ".join(config.connect or config.listen) or "(no endpoint)"
        raise LaunchError(
            f"cannot open a Zenoh {config.mode} session on {where}: {err}; "
            "check that the router is up and the endpoint is right"
        ) from None
    try:
        yield session
    finally:
        try:
            session.close()
        except Exception as err:  # closing must never mask the real error
            log.warning("closing the Zenoh session failed: %s", err)


class Inbound(NamedTuple):
    """One received sample: key, topic label given at subscription, raw payload, and
    when it reached this process [s, time.monotonic()]. (A tuple: built in Zenoh's
    callback for every sample, 4 x cheaper than a frozen dataclass.)"""

    key: str
    topic: str
    payload: bytes
    arrived: float = 0.0


MAX_STAMP_DELAY_S = 1.0  # a longer delay is taken for a clock offset between hosts


def stamp_delay_s(stamp: zenoh.Timestamp | None) -> float:
    """How long ago [s] the router stamped a sample (the router stamps every sample it
    forwards; its clock is this host's, or one synchronized to it). 0 without a stamp
    (peer mode), or when the delay is negative or over :data:`MAX_STAMP_DELAY_S`: clocks
    that disagree. Measured on an idle machine: 0.2-0.5 ms."""
    if stamp is None:
        return 0.0
    delay = time.time() - stamp.get_time().timestamp()
    return delay if 0.0 <= delay <= MAX_STAMP_DELAY_S else 0.0


class Bus:
    """Metered publish / subscribe over one open session.

    Every put and every received sample is counted in :attr:`meter` under a topic label.
    Received samples go to one thread-safe queue (:attr:`inbox`), so the owner processes
    them on its own thread and a slow consumer never blocks Zenoh's callback threads.
    """

    def __init__(self, session: zenoh.Session, meter: Meter | None = None) -> None:
        self.session = session
        self.meter = meter or Meter()
        # every sample that arrived, counted in Zenoh's callback before any validation,
        # loss injection or lateness check: what really crossed the link
        self.wire = Meter()
        self.inbox: queue.SimpleQueue[Inbound] = queue.SimpleQueue()  # C: 5 x less per sample
        self._pending: dict[str, int] = {}  # topic -> samples queued in inbox, not yet got
        self._pending_lock = threading.Lock()
        self._publishers: dict[str, Any] = {}
        self._handles: list[Any] = []

    def declare_publisher(self, key: str) -> Any:
        """The publisher of ``key``, declared on first use. Declaring the keys a process
        will put on before its first put keeps the declaration out of the first frame."""
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(key)
            self._publishers[key] = pub
        return pub

    def put(self, key: str, payload: bytes, topic: str, metered: bool = True) -> None:
        self.declare_publisher(key).put(payload)
        self.wire.tx(topic, key, len(payload))
        if metered:
            self.meter.tx(topic, key, len(payload))

    def subscribe(
        self, key_expr: str, topic: str, skip_key: str | None = None, stamped: bool = False
    ) -> Any:
        """Queue every sample on ``key_expr`` as an :class:`Inbound` labelled ``topic``.

        skip_key: a key whose samples are counted on :attr:`wire` and not queued (an
        agent's own puts, which Zenoh also hands to the session's own subscribers).
        stamped: date ``Inbound.arrived`` back to the router's timestamp of the sample
        (:func:`stamp_delay_s`), not when this process's callback got it.
        Returns the subscriber, for :meth:`unsubscribe`.
        """

        def on_sample(sample: zenoh.Sample) -> None:
            key, payload = str(sample.key_expr), sample.payload.to_bytes()
            self.wire.rx(topic, key, len(payload))
            if key == skip_key:
                return
            arrived = time.monotonic()
            if stamped:
                arrived -= stamp_delay_s(sample.timestamp)
            with self._pending_lock:
                self._pending[topic] = self._pending.get(topic, 0) + 1
            self.inbox.put(Inbound(key, topic, payload, arrived))

        handle = self.session.declare_subscriber(key_expr, on_sample)
        self._handles.append(handle)
        return handle

    def unsubscribe(self, handle: Any) -> None:
        """Undeclare a subscriber :meth:`subscribe` returned (samples already queued stay)."""
        if handle in self._handles:
            self._handles.remove(handle)
            handle.undeclare()

    def watch_liveliness(self, key_expr: str, on_change: Callable[[str, bool], None]) -> None:
        """Call ``on_change(key, alive)`` for every token on ``key_expr`` (with history)."""

        def on_sample(sample: zenoh.Sample) -> None:
            on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        handle = self.session.liveliness().declare_subscriber(key_expr, on_sample, history=True)
        self._handles.append(handle)

    def declare_token(self, key: str) -> None:
        """Declare a liveliness token, kept alive as long as the bus."""
        self._handles.append(self.session.liveliness().declare_token(key))

    def get(self, timeout_s: float) -> Inbound | None:
        try:
            item = self.inbox.get(timeout=timeout_s) if timeout_s > 0 else self.inbox.get_nowait()
        except queue.Empty:
            return None
        with self._pending_lock:
            self._pending[item.topic] = max(0, self._pending.get(item.topic, 0) - 1)
        return item

    def drain(self, timeout_s: float, most: int = 4096) -> list[Inbound]:
        """Every sample queued now, oldest first (at most ``most``), waiting up to
        ``timeout_s`` for the first: one wake-up for a burst of samples, not one each."""
        first = self.get(timeout_s)
        if first is None:
            return []
        out = [first]
        while len(out) < most:
            try:
                out.append(self.inbox.get_nowait())
            except queue.Empty:
                break
        with self._pending_lock:
            for item in out[1:]:
                self._pending[item.topic] = max(0, self._pending.get(item.topic, 0) - 1)
        return out

    def pending(self, topic: str) -> int:
        """Samples labelled ``topic`` received and not yet taken by :meth:`get`."""
        with self._pending_lock:
            return self._pending.get(topic, 0)

    def close(self) -> None:
        for h in reversed(self._handles):
            try:
                h.undeclare()
            except Exception as err:
                log.debug("undeclare failed: %s", err)
        self._handles.clear()
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except Exception as err:
                log.debug("undeclare failed: %s", err)
        self._publishers.clear()
