"""``swarm monitor``: a live table of a running swarm, from telemetry and liveliness only.

It joins the network like any other process, subscribes to every agent's telemetry
(``tele/<run>/drone/*/frame``), to the liveliness tokens and, when the simulator is
running, to the ground truth (``sim/<run>/truth``) so it can show each drone's RPE.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from swarm_runtime.errors import MessageError
from swarm_runtime.net.transport import Bus
from swarm_runtime.run.recorder import true_relative
from swarm_runtime.wire import TelemetryMsg, TruthMsg, decode, keys
from swarm_runtime.wire.keys import Topic
from swarm_runtime.wire.messages import estimated

WINDOW_S = 2.0  # [s] rates are averaged over this wall-clock window


@dataclass
class DroneRow:
    """What the monitor knows about one agent."""

    alive: bool = False
    frame: int = -1
    stamps: deque[tuple[float, int, int]] = field(default_factory=lambda: deque(maxlen=200))
    latency_ms: float = float("nan")
    rpe_m: float = float("nan")
    rejected: int = 0  # payloads this agent rejected (malformed or out of bounds)
    quarantine: int = 0  # neighbours this agent has quarantined now
    initializing: int = 0  # neighbours this agent has not localized yet (cold start)

    def rates(self, now: float) -> tuple[float, float, float]:
        """(frames/s, tx B/s, rx B/s) over the last WINDOW_S seconds of wall time."""
        recent = [s for s in self.stamps if now - s[0] <= WINDOW_S]
        if len(recent) < 2:
            return 0.0, 0.0, 0.0
        span = max(recent[-1][0] - recent[0][0], 1e-3)
        tx = sum(s[1] for s in recent[1:]) / span
        rx = sum(s[2] for s in recent[1:]) / span
        return (len(recent) - 1) / span, tx, rx


class Monitor:
    """Collects the live state of run ``run_id`` (``*`` = any run) from one Bus."""

    def __init__(self, bus: Bus, run_id: str = "*") -> None:
        self.bus = bus
        self.run = run_id
        self.rows: dict[int, DroneRow] = {}
        self.truth: dict[int, np.ndarray] = {}
        self.lock = threading.Lock()

    def start(self) -> None:
        self.bus.subscribe(keys.telemetry_all(self.run), Topic.TELEMETRY)
        self.bus.subscribe(keys.truth(self.run), Topic.TRUTH)
        self.bus.watch_liveliness(keys.alive_all(self.run), self._on_alive)

    def _on_alive(self, key: str, alive: bool) -> None:
        j = keys.drone_of(key)
        if j is not None:
            with self.lock:
                self.rows.setdefault(j, DroneRow()).alive = alive

    def poll(self, timeout_s: float = 0.1) -> None:
        """Process what arrived (blocking up to timeout_s for the first sample)."""
        item = self.bus.get(timeout_s)
        while item is not None:
            try:
                msg = decode(item.payload)
            except MessageError:
                msg = None
            topic = keys.topic_of(item.key)
            if isinstance(msg, TruthMsg) and topic is Topic.TRUTH:
                self.truth[msg.frame] = true_relative(msg.poses_w)
                for old in [f for f in self.truth if f < msg.frame - 50]:
                    del self.truth[old]
            elif isinstance(msg, TelemetryMsg) and keys.drone_of(item.key) == msg.drone:
                self._on_telemetry(msg)  # identity from the key: no drone speaks for another
            item = self.bus.get(0.0)

    def _on_telemetry(self, msg: TelemetryMsg) -> None:
        tx = sum(v[0] for k, v in msg.comm.items() if k in keys.LOAD_TOPICS)
        rx = sum(v[2] for k, v in msg.comm.items() if k in keys.LOAD_TOPICS)
        with self.lock:
            row = self.rows.setdefault(msg.drone, DroneRow())
            row.frame = max(row.frame, msg.frame)
            row.stamps.append((time.monotonic(), tx, rx))
            row.latency_ms = msg.latency_ms
            row.rejected = msg.rejected + msg.out_of_bounds
            row.quarantine = msg.quarantine
            row.initializing = msg.initializing
            rel = self.truth.get(msg.frame)
            if rel is not None and rel.shape[0] == msg.t_est.shape[0]:
                mine = estimated(msg)
                err = (msg.t_est - rel[msg.drone])[mine]
                row.rpe_m = (
                    float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) if mine.any() else row.rpe_m
                )

    def lines(self) -> list[str]:
        """The table as plain text lines (also what the rich table shows)."""
        now = time.monotonic()
        out = [
            f"{'drone':>5} {'alive':>5} {'frame':>6} {'Hz':>5} {'tx B/s':>8} {'rx B/s':>8}"
            f" {'lat ms':>7} {'RPE m':>6} {'rej':>4} {'quar':>4} {'init':>4}"
        ]
        with self.lock:
            for j in sorted(self.rows):
                r = self.rows[j]
                hz, tx, rx = r.rates(now)
                rpe = "-" if np.isnan(r.rpe_m) else f"{r.rpe_m:.3f}"
                lat = "-" if np.isnan(r.latency_ms) else f"{r.latency_ms:.1f}"
                out.append(
                    f"{j:>5} {'yes' if r.alive else 'no':>5} {r.frame:>6} {hz:>5.1f}"
                    f" {tx:>8.0f} {rx:>8.0f} {lat:>7} {rpe:>6} {r.rejected:>4} {r.quarantine:>4}"
                    f" {r.initializing:>4}"
                )
        return out
