"""The drone agent process: Zenoh in, estimator, Zenoh out.

Per frame: on the frame's sensors publish the PVO increment; when every live neighbour's
PVO of the frame has arrived (or the wait ran out) propagate and match, and publish the
front-end poses; when every live neighbour's poses of the frame have arrived (or the wait
ran out) optimize (or, on frames without a PGO, make the Kalman update) and publish
telemetry. Lockstep waits up to the scenario's ``network.lockstep_timeout_s`` per phase;
realtime waits until fixed fractions of the period after the router stamped the frame's
sensors, and skips a PGO that would not end within the period.

Every payload is decoded and validated; a malformed one is dropped and counted. Injected
packet loss is applied on receipt by a seeded draw per (link, topic, frame).
"""

from __future__ import annotations

import gc
import importlib
import json
import logging
import os
import signal
import threading
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from agents.core import AgentCore, AgentCounters, Event, Phase
from agents.neighbours import AMEND_FRAMES
from agents.pacing import PgoPacer
from agents.rehearsal import rehearse
from agents.shares import MAX_SHARE_AGE
from swarm_runtime.errors import MessageError
from swarm_runtime.net.metering import OVERHEAD_BYTES_PER_MSG
from swarm_runtime.net.transport import Bus, Inbound, SessionConfig, open_session
from swarm_runtime.process import ParentWatch, stop_on_signal, tune_allocator
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import Message, SensorsMsg, decode, encode, keys
from swarm_runtime.wire.codec import peek_frame
from swarm_runtime.wire.fields import BoundsError
from swarm_runtime.wire.keys import LOAD_TOPICS, Topic

log = logging.getLogger(__name__)

# realtime: the neighbours' PVO and poses are waited for until these fractions of the
# frame period after the frame's sensors arrived, so the PGO keeps the rest of the period
REALTIME_PVO_WAIT = 0.3
REALTIME_POSES_WAIT = 0.6
# a realtime PGO must be predicted to end by this fraction of the period; the rest is a
# margin for the telemetry's way out and the prediction's error (measured at 16 drones:
# 0.95 left 3-11% of the frames late, 0.85 0.1-2.3%, 0.8 1.2-2.5% and, with the initial
# guess below, 0.2-0.9%; docs/performance-log.md)
REALTIME_PGO_END = 0.8
REALTIME_NARROW_END = 0.7  # a PGO that ended by this fraction narrows the agent's stride
REALTIME_FIRST_PGO = 0.25  # until one is measured, a PGO is assumed to take this fraction
REJOIN_WAIT_S = 3.0  # [s] a rejoining agent waits this long for a neighbour's state


class Agent:
    """One drone's agent bound to a :class:`Bus`: the core's frames on the wall clock."""

    def __init__(
        self, scenario: Scenario, drone: int, bus: Bus, run_id: str, rejoin: bool = False
    ) -> None:
        self.sc = scenario
        self.drone = drone
        self.bus = bus
        self.run = run_id
        self.core = AgentCore(scenario, drone, meter=bus.meter)
        # neighbours expected from the start; late joiners appear through liveliness
        late = {lj.drone for lj in scenario.faults.late_joins}
        self.alive = {j for j in range(scenario.n_drones) if j != drone and j not in late}
        self._alive_lock = threading.Lock()
        self.stop = threading.Event()
        self._deadline = 0.0
        self._t_start = 0.0
        self._t_arrived = 0.0  # when the current frame's sensors arrived [s, monotonic]
        self._cut_short = False  # the current frame was ended by the next one's sensors
        # realtime PGO turns; the first PGOs are cold, and all agents' ran late together
        # when nothing was assumed of them (0 s)
        self.pacer = PgoPacer.start(scenario.pgo.period_frames, REALTIME_FIRST_PGO * scenario.dt_s)
        self.initialized = not rejoin
        self._held: list[Inbound] = []  # what came while rejoining, for after the start
        self._send_state = False
        self._subs: dict[int, list[Any]] = {}  # neighbour -> its swarm keys' subscribers
        self._cpu_sent: float | None = None  # process CPU at the last telemetry [s]

    @property
    def counters(self) -> AgentCounters:
        return self.core.counters

    # -- wiring -----------------------------------------------------------------------
    def declare(self) -> None:
        b, r = self.bus, self.run
        b.subscribe(keys.sensors(r, self.drone), Topic.SENSORS, stamped=True)
        for topic in LOAD_TOPICS:
            own = keys.swarm(r, self.drone, topic)
            if self.core.hood.everyone:
                b.subscribe(keys.swarm_all(r, topic), topic, skip_key=own)  # not our own
            b.declare_publisher(own)  # before the flight, not on frame 0
        self._follow_neighbourhood()
        b.subscribe(keys.control(r), Topic.CONTROL)
        b.declare_publisher(keys.telemetry(r, self.drone))
        b.watch_liveliness(keys.alive_all(r), self._on_liveliness)
        b.declare_token(keys.alive(r, self.drone))

    def _follow_neighbourhood(self) -> None:
        """Subscribe to the swarm keys of the drones that entered the neighbourhood and
        undeclare those of the drones that left it, so what this agent receives is
        bounded by ``estimator.max_neighbours``, not by the swarm (nothing to do when
        every drone is a member: one wildcard subscription per topic)."""
        if self.core.hood.everyone:
            return
        members = self.core.hood.members
        for j in [j for j in self._subs if j not in members]:
            for handle in self._subs.pop(j):
                self.bus.unsubscribe(handle)
        for j in sorted(members - set(self._subs)):
            self._subs[j] = [
                self.bus.subscribe(keys.swarm(self.run, j, topic), topic) for topic in LOAD_TOPICS
            ]

    def _on_liveliness(self, key: str, alive: bool) -> None:
        j = keys.drone_of(key)
        if j is None or j == self.drone or not 0 <= j < self.sc.n_drones:
            return
        with self._alive_lock:
            (self.alive.add if alive else self.alive.discard)(j)
        if alive and self.counters.frames > 0:
            self._send_state = True  # a neighbour (re)joined: help it initialize

    def _alive(self) -> set[int]:
        with self._alive_lock:
            return set(self.alive)

    def _send(self, topic: Topic, msg: Message) -> None:
        """Publish one of this agent's messages on its key (agent messages in the
        scenario's encoding; telemetry is metered under its own topic: not comm load,
        but it crosses the link)."""
        if topic is Topic.TELEMETRY:
            self.bus.put(keys.telemetry(self.run, self.drone), encode(msg), topic)
            return
        key = keys.swarm(self.run, self.drone, topic)
        self.bus.put(key, encode(msg, self.sc.network.encoding), topic)

    # -- main loop --------------------------------------------------------------------
    def run_forever(self) -> None:
        parent = ParentWatch()
        while not self.stop.is_set():
            if parent.gone():
                log.warning("agent %d: the launcher is gone; exiting", self.drone)
                return
            idle = self.core.phase is Phase.IDLE
            now = time.monotonic()
            wait = 0.5 if idle else self._deadline - now
            held = self.core.next_release() if self.core.realtime else None
            if held is not None:
                wait = min(wait, held - now)
            self._take(self.bus.drain(min(max(wait, 0.0), 0.5)))
            if held is not None:
                self.core.release(time.monotonic())  # the emulated network's delivery
            self._advance()
            if self._send_state:
                self._publish_state()
        while self.core.phase is not Phase.IDLE:  # the end came mid-frame: finish it
            self._finish_phase(force=True)

    def _take(self, items: list[Inbound]) -> None:
        """A batch of samples (all that were queued): the neighbours' messages first, then
        the frames' sensors, oldest first. In realtime, a frame whose sensors come with
        a newer frame's is coasted (:meth:`_dispatch`): the agent sheds its detections
        to catch up. Messages too old to be used are counted late, not used
        (:meth:`_useful`)."""
        sensors = []
        for it in items:
            if it.topic != Topic.SENSORS:
                continue
            try:
                sensors.append((it, decode(it.payload)))
            except MessageError as err:
                self.core.reject(it.key, str(err), isinstance(err, BoundsError))
        # the newest frame of this drone's own sensors that decoded and lie within the run:
        # a malformed payload on the sensors key must not make the others look old
        frames = [
            m.frame
            for _, m in sensors
            if isinstance(m, SensorsMsg) and m.drone == self.drone and m.frame < self.sc.n_frames
        ]
        target = max([self.core.frame, *frames])
        for it in self._useful([it for it in items if it.topic != Topic.SENSORS], target):
            self._dispatch(it)
        for k, (it, msg) in enumerate(sensors):
            self._dispatch(it, coast=self.core.realtime and k < len(sensors) - 1, msg=msg)

    def _useful(self, items: list[Inbound], now: int) -> list[Inbound]:
        """``items`` without those that cannot be used any more by frame ``now`` (the
        newest frame whose sensors came): an increment older than the amendments reach
        (``AMEND_FRAMES``), a front end older than ``MAX_SHARE_AGE`` or, of one
        neighbour's front ends of frames before ``now``, all but the newest. Those are
        counted late without being decoded (one peek at their frame): a realtime agent a
        frame behind gets every neighbour's front end twice, and decoding the older ones
        cost a quarter of its main thread (forest-16 on 2 cores, profiled)."""
        if now < 0:
            return items
        newest: dict[str, int] = {}
        frames = []
        for it in items:
            f = peek_frame(it.payload) if it.topic in (Topic.PVO, Topic.POSES) else None
            frames.append(f)
            if f is not None and it.topic == Topic.POSES:
                newest[it.key] = max(f, newest.get(it.key, f))
        keep = []
        for it, f in zip(items, frames, strict=True):
            old = f is not None and (
                f < now - (AMEND_FRAMES if it.topic == Topic.PVO else MAX_SHARE_AGE)
                or (it.topic == Topic.POSES and f < min(now, newest[it.key]))
            )
            if old:
                self.counters.late += 1
            else:
                keep.append(it)
        return keep

    def _dispatch(self, item: Inbound, coast: bool = False, msg: Message | None = None) -> None:
        """Decode (unless ``msg`` is the sample decoded already) and hand one sample to the
        core's door; act on what it asks (``coast``: a frame's sensors that a newer
        frame's follow: start the frame, shed its detections and finish it at once)."""
        if msg is None:
            try:
                msg = decode(item.payload)
            except MessageError as err:
                self.core.reject(item.key, str(err), isinstance(err, BoundsError))
                return
        event = self.core.receive(item.key, msg, len(item.payload), item.arrived or None)
        if event is Event.SENSORS and isinstance(msg, SensorsMsg):
            self._start_frame(msg, item.arrived or time.monotonic())
            if coast and self.core.phase is Phase.PVO:
                self.core.ages.in_frame_s = self._in_frame()
                self.core.skip_share()
                self._publish_estimate(optimize=False)
        elif event is Event.END:
            self.stop.set()

    def _start_frame(self, msg: SensorsMsg, arrived: float) -> None:
        """``arrived``: when the sensors reached this process [s, monotonic]."""
        if self.core.phase is not Phase.IDLE:  # a new frame before this one finished
            self.counters.deadline_misses += 1
            self._cut_short = True
        if self.core.phase is Phase.PVO and self.core.realtime:
            self.core.skip_share()  # behind: the frame's detections are shed
        while self.core.phase is not Phase.IDLE:
            self._finish_phase(force=True, behind=True)
        self._t_start = time.perf_counter()
        self._t_arrived = arrived
        if not self.initialized:
            self._initialize()
        self._send(Topic.PVO, self.core.start(msg))
        self._follow_neighbourhood()
        self._deadline = self._phase_deadline(REALTIME_PVO_WAIT)
        held, self._held = self._held, []
        for item in held:
            self._dispatch(item)

    def _initialize(self) -> None:
        """A restarted or late agent starts from a neighbour's full state (no truth)."""
        deadline = time.monotonic() + REJOIN_WAIT_S
        while time.monotonic() < deadline:
            # wait for every live neighbour's state first: a reproducible choice
            source = self.core.rejoin(self._alive())
            if source is not None:
                log.info("agent %d initialized from drone %d's state", self.drone, source)
                self.initialized = True
                return
            item = self.bus.get(0.05)
            if item is not None and item.topic in (Topic.STATE, Topic.CONTROL):
                self._dispatch(item)
            elif item is not None:
                self._held.append(item)
        log.warning(
            "agent %d: no neighbour state arrived; starting from the take-off plan", self.drone
        )
        self.initialized = True

    def _publish_state(self) -> None:
        self._send(Topic.STATE, self.core.state())
        self._send_state = False

    def _phase_deadline(self, realtime_fraction: float) -> float:
        """When the current phase's wait for neighbours ends [s, monotonic]: lockstep
        waits ``network.lockstep_timeout_s`` from now; realtime until
        ``realtime_fraction`` of the period after the frame's sensors arrived."""
        if self.sc.mode == "lockstep":
            return time.monotonic() + self.sc.network.lockstep_timeout_s
        return self._t_arrived + realtime_fraction * self.sc.dt_s

    def _advance(self) -> None:
        for phase in (Phase.PVO, Phase.POSES):
            if self.core.phase is phase and self.core.complete(self._alive()):
                self._finish_phase()
        if self.core.phase is not Phase.IDLE and time.monotonic() >= self._deadline:
            self._finish_phase(force=True)

    def _finish_phase(self, force: bool = False, behind: bool = False) -> None:
        """Leave the current phase (``force``: the wait ran out or a new frame came;
        ``behind``: the new frame came)."""
        if force:
            self.counters.absent += len(self._alive() - self.core.arrived())
        self.core.ages.in_frame_s = self._in_frame()
        if self.core.phase is Phase.PVO:
            self._send(Topic.POSES, self.core.share())
            self._deadline = self._phase_deadline(REALTIME_POSES_WAIT)
            if force and self.core.complete(self._alive()):
                self._finish_phase()
            return
        if self.core.phase is Phase.POSES:
            self._publish_estimate(optimize=not self._skip_pgo(behind))

    def _skip_pgo(self, behind: bool) -> bool:
        """Realtime, with ``network.realtime_skip_pgo``: never skip when ``STRIDE_MAX``
        frames passed without a PGO (:meth:`PgoPacer.overdue`: an agent that is always
        behind still runs one); else skip this frame's PGO when the agent is behind, the
        next frame's sensors already here (or taken: ``behind``),
        when the frame is not one of its PGO turns (:class:`agents.pacing.PgoPacer`), or
        when the PGO, at its recent wall time, would end after ``REALTIME_PGO_END`` of
        the period since the sensors arrived. The frame then ends with the Kalman update
        of its own matches and ranges. An agent that cannot keep up thus catches up,
        instead of queueing frames and estimating ever older ones (measured at 16 drones
        on 2 cores without it: 6.7 frames/s of 10, and a frame's estimate 5 s old at
        p99)."""
        if not self._paced():
            return False
        if self.pacer.overdue(self.core.frame):
            return False
        if behind or self.bus.pending(Topic.SENSORS) > 0:
            return True
        if not self.pacer.turn(self.core.frame, self.drone):
            return True
        return not self.pacer.fits(time.monotonic(), self._pgo_end())

    def _in_frame(self) -> float:
        """[s] since the current frame's sensors arrived (realtime; lockstep: 0, its ages
        are counted in frames)."""
        return max(time.monotonic() - self._t_arrived, 0.0) if self.core.realtime else 0.0

    def _paced(self) -> bool:
        return self.sc.mode == "realtime" and self.sc.network.realtime_skip_pgo

    def _pgo_end(self) -> float:
        """By when a realtime PGO must end [s, monotonic]."""
        return self._t_arrived + REALTIME_PGO_END * self.sc.dt_s

    def _publish_estimate(self, optimize: bool = True) -> None:
        t0 = time.monotonic()
        out = self.core.finish(optimize)
        now = time.monotonic()
        if out.ran_pgo:
            self.pacer.ran(now - t0, self.core.frame)
        overdue = now > self._t_arrived + self.sc.dt_s
        if self.sc.mode == "realtime" and overdue and not self._cut_short:
            self.counters.deadline_misses += 1  # finished, but more than a period late
        late = self._cut_short or overdue
        if self._paced():
            in_time = now <= self._t_arrived + REALTIME_NARROW_END * self.sc.dt_s
            self.pacer.after_frame(late, out.ran_pgo and in_time)
        self._cut_short = False
        latency_ms = (time.perf_counter() - self._t_start) * 1e3
        # the process's CPU since the last telemetry (its Zenoh threads and receiving
        # too); the first frame's is not measured (0): before it came the solver's import
        # and the rehearsal (docs/performance.md: about 0.5 s)
        cpu, last = time.process_time(), self._cpu_sent
        cpu_ms = 0.0 if last is None else (cpu - last) * 1e3
        self._cpu_sent = cpu
        self._send(Topic.TELEMETRY, self.core.telemetry(out, latency_ms, cpu_ms))
        if self.core.state_due() or self._send_state:
            self._publish_state()


def _wire_totals(bus: Bus, own_looped: bool = True) -> dict[str, list[int]]:
    """Link totals per topic. Zenoh hands a session its own puts on the swarm topics
    locally when the agent subscribes to every drone's key (``own_looped``), so those are
    taken out of rx."""
    out = bus.wire.totals()
    for topic in keys.LOAD_TOPICS if own_looped else ():
        if topic in out:
            tx_b, tx_n, rx_b, rx_n = out[topic]
            out[topic] = [tx_b, tx_n, max(0, rx_b - tx_b), max(0, rx_n - tx_n)]
    return out


def _write_stats(path: Path, agent: Agent, bus: Bus) -> None:
    """The agent's counters and per-topic meter totals as JSON (for tests and tools)."""
    data = {
        "drone": agent.drone,
        **asdict(agent.counters),
        "meter": bus.meter.totals(),  # topic -> [tx_bytes, tx_msgs, rx_bytes, rx_msgs]
        "wire": _wire_totals(
            bus, agent.core.hood.everyone
        ),  # the same for every sample that crossed the link
        "overhead_bytes_per_msg": OVERHEAD_BYTES_PER_MSG,
    }
    path.write_text(json.dumps(data, indent=1), encoding="utf-8")


def pin_to_cpu(cpu: int) -> bool:
    """Pin this process to ``cpu`` if it may run there (call it before any thread starts:
    threads inherit the affinity). False, and nothing changed, otherwise.

    ``swarm run`` pins its agents round-robin over its CPUs (``network.pin_agents``,
    :func:`swarm_runtime.run.launch.pin_agents` has the measurements).
    """
    if cpu not in os.sched_getaffinity(0):
        return False
    os.sched_setaffinity(0, {cpu})
    return True


def load_solver(scenario: Scenario) -> None:
    """Import the PGO solver (scipy.linalg and friends, about 0.3 s; scipy.optimize only
    for the least_squares solvers, another 0.2 s).

    The estimator imports it lazily (:func:`estimator.local.solve`), so tools that only
    build estimators skip scipy. An agent loads it in :func:`join` before it declares its
    liveliness, so the world never starts a flight that the agent's first solve would
    stall: measured, loading it in a background thread after the declaration made 8
    agents on 2 cores miss the deadlines of the first 17 realtime frames.
    """
    importlib.import_module("estimator.pgo.solver")
    if scenario.pgo.solver != "gauss-newton":
        importlib.import_module("scipy.optimize")


def join(scenario: Scenario, drone: int, bus: Bus, run_id: str, rejoin: bool = False) -> Agent:
    """Build the agent on an open bus, load the solver, rehearse one frame
    (:mod:`agents.rehearsal`: the first calls' costs are paid before the flight), declare
    the agent's keys (ready)."""
    agent = Agent(scenario, drone, bus, run_id, rejoin=rejoin)
    load_solver(scenario)
    rehearse(scenario, drone, agent.core.estimator.matcher)
    agent.declare()
    return agent


def run_agent(
    scenario: Scenario,
    drone: int,
    session: SessionConfig,
    run_id: str,
    rejoin: bool = False,
    stats_out: Path | None = None,
) -> AgentCounters:
    """Join the network, run until the world says ``end`` (or SIGTERM/SIGINT), clean up."""
    if not 0 <= drone < scenario.n_drones:
        raise ValueError(f"drone id {drone} outside [0, {scenario.n_drones}) of the scenario")
    tune_allocator()  # numpy's 100 kB - 2 MB temporaries from the heap, not mmap
    if scenario.mode == "realtime" and scenario.network.realtime_nice:
        os.nice(scenario.network.realtime_nice)  # the simulated sensors and radio first
    stop_requested = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, stop_on_signal(stop_requested))
    with open_session(session) as zs:
        bus = Bus(zs)
        agent = join(scenario, drone, bus, run_id, rejoin)
        # the imports' objects (about 60,000) to the permanent generation: the collector
        # then scans only what the flight allocates (a full collection was 20 ms)
        gc.freeze()
        agent.stop = stop_requested
        try:
            agent.run_forever()
        finally:
            bus.close()
            if stats_out is not None:
                _write_stats(stats_out, agent, bus)
    log.info("agent %d done: %s", drone, agent.counters)
    return agent.counters
