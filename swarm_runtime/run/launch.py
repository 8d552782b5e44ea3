"""``swarm run``: one router session, one world process, one agent process per drone.

The launcher hosts the Zenoh router (a Python session in router mode on a free loopback
port), records truth and telemetry into the run directory (with ``record``, also every
sensor frame and inter-agent message into ``recording.mcap``), shows progress, and supervises
its children: they are started with ``subprocess`` (never fork after a session is open),
in their own process group, and always reaped: on success after the world's ``end``
message, otherwise (Ctrl-C, SIGTERM, a child failing) by SIGTERM then SIGKILL, by PID.
"""

from __future__ import annotations

import contextlib
import logging
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import IO

from swarm_runtime.errors import LaunchError, MessageError
from swarm_runtime.net.transport import Bus, Inbound, SessionConfig, free_tcp_port, open_session
from swarm_runtime.process import PARENT_ENV, one_blas_thread
from swarm_runtime.run.recorder import Recorder
from swarm_runtime.run.recording import RECORDING_NAME, McapRecorder, recorded_key_exprs
from swarm_runtime.run.result import RunResult
from swarm_runtime.scenario import Scenario
from swarm_runtime.wire import TelemetryMsg, TruthMsg, decode, keys
from swarm_runtime.wire.keys import Topic
from swarm_runtime.world.node import membership_schedule

log = logging.getLogger(__name__)

GRACE_S = 3.0  # [s] children get this long to exit by themselves after the end
KILL_AFTER_S = 2.0  # [s] after SIGTERM, SIGKILL


@dataclass
class Child:
    name: str
    proc: subprocess.Popen[bytes]
    log: IO[bytes]


class _InterruptedError(Exception):
    pass


def _spawn(name: str, argv: list[str], log_dir: Path) -> Child:
    f = (log_dir / f"{name}.log").open("wb")
    env = dict(one_blas_thread(dict(os.environ)))  # one BLAS thread per child
    env[PARENT_ENV] = str(os.getpid())
    proc = subprocess.Popen(
        argv,
        stdout=f,
        stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
        start_new_session=True,
        env=env,
    )
    return Child(name, proc, f)


PIN_MAX_AGENTS_PER_CPU = 8  # pin_agents "auto": measured on 2 cores, a gain up to 16 drones


def pin_agents(setting: str, n_agents: int, allowed: set[int] | None = None) -> bool:
    """Whether ``swarm run`` pins its agents (``network.pin_agents``). On 2 cores, pinned
    against not: 4, 8 and 16 drones in realtime took 6-10% less CPU per agent, and 16
    drones 26-29% late frames instead of 36-40%; 32 drones had a lag p50 of 1.5-2.3 s
    instead of 0.56-0.77 s (no core can take over the other's backlog)."""
    if setting != "auto":
        return setting == "always"
    cpus = os.sched_getaffinity(0) if allowed is None else allowed
    return n_agents <= PIN_MAX_AGENTS_PER_CPU * len(cpus)


def agent_cpu(drone: int, allowed: set[int] | None = None) -> int:
    """The CPU ``swarm run`` pins drone ``drone``'s agent to: round-robin over the CPUs
    the launcher may use (``allowed``, default its own affinity)."""
    cpus = sorted(os.sched_getaffinity(0) if allowed is None else allowed)
    return cpus[drone % len(cpus)]


def stop_children(children: list[Child], grace_s: float = GRACE_S) -> None:
    """Wait ``grace_s`` for every child, then SIGTERM, then SIGKILL; always reap."""
    deadline = time.monotonic() + grace_s
    for c in children:
        with contextlib.suppress(subprocess.TimeoutExpired):
            c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
    for sig, wait_s in ((signal.SIGTERM, KILL_AFTER_S), (signal.SIGKILL, 5.0)):
        alive = [c for c in children if c.proc.poll() is None]
        for c in alive:
            log.info("sending %s to %s (pid %d)", sig.name, c.name, c.proc.pid)
            c.proc.send_signal(sig)
        for c in alive:
            with contextlib.suppress(subprocess.TimeoutExpired):
                c.proc.wait(timeout=wait_s)
    for c in children:
        c.log.close()


class _Supervisor:
    """Children of one run, the fault schedule (crashes, restarts, late joins) and the
    restart-on-failure policy, driven by the simulated time the recorder has reached."""

    def __init__(
        self, sc: Scenario, argv_common: list[str], net: dict[int, list[str]], log_dir: Path
    ) -> None:
        self.sc = sc
        self.common = argv_common
        self.net = net
        self.log_dir = log_dir
        self.agents: dict[int, Child] = {}
        self.all: list[Child] = []
        self.restarts: dict[str, int] = {}
        self.events: list[tuple[int, str, int]] = []  # (frame, "kill" | "start", drone)
        self.planned_kills: set[int] = set()
        for frame, changes in membership_schedule(sc).items():
            for drone, present in changes:
                # one frame early: the world waits at ``frame`` for the change
                self.events.append((frame - 1, "start" if present else "kill", drone))
        self.events.sort()
        self.late = {lj.drone for lj in sc.faults.late_joins}

    def start_agent(self, i: int, rejoin: bool) -> None:
        """Start (or restart) drone i's agent; ``rejoin``: initialize from neighbours."""
        again = i in self.agents
        n = self.restarts.get(str(i), 0) + 1 if again else 0
        name = f"agent-{i}.r{n}" if again else f"agent-{i}"
        if again:
            self.restarts[str(i)] = n
        argv = [sys.executable, "-m", "agents", "--id", str(i), *self.common, *self.net[i]]
        if pin_agents(self.sc.network.pin_agents, self.sc.n_drones):
            argv += ["--cpu", str(agent_cpu(i))]
        if rejoin:
            argv.append("--rejoin")
        child = _spawn(name, argv, self.log_dir)
        self.agents[i] = child
        self.all.append(child)

    def start(self) -> None:
        for i in range(self.sc.n_drones):
            if i not in self.late:
                self.start_agent(i, rejoin=False)

    def tick(self, frame: int, failures: list[str]) -> None:
        """Apply the events due by ``frame`` and react to agents that died."""
        while self.events and self.events[0][0] <= frame:
            _, what, i = self.events.pop(0)
            child = self.agents.get(i)
            if what == "kill" and child is not None and child.proc.poll() is None:
                log.warning(
                    "fault: SIGKILL agent %d (pid %d) at frame %d", i, child.proc.pid, frame
                )
                self.planned_kills.add(child.proc.pid)
                child.proc.kill()
                child.proc.wait()
            elif what == "start" and (child is None or child.proc.poll() is not None):
                log.warning("fault: starting agent %d at frame %d", i, frame)
                self.start_agent(i, rejoin=True)
        for i, child in list(self.agents.items()):
            code = child.proc.poll()
            if code in (None, 0) or child.proc.pid in self.planned_kills:
                continue
            msg = f"{child.name} exited with status {code} (see logs/{child.name}.log)"
            if msg not in failures:
                failures.append(msg)
                log.error(msg)
                if self.sc.faults.restart_on_failure:
                    self.start_agent(i, rejoin=True)


def run_swarm(
    scenario: Scenario,
    scenario_file: Path,
    run_dir: Path,
    on_progress: Callable[[Recorder, int], None] | None = None,
    record: bool = False,
    feeder_argv: list[str] | None = None,
) -> RunResult:
    """Launch the swarm for ``scenario`` (already resolved and written to scenario_file).

    scenario_file: the YAML every child loads (the run directory's scenario.yaml).
    record: also write every sensor frame, swarm message, truth and telemetry to
        ``run_dir / recording.mcap``.
    feeder_argv: the command of the process that publishes the frames, to which the run
        id and network arguments are appended (default ``swarm world scenario_file``;
        ``swarm replay`` passes its recording feeder).
    """
    sc = scenario
    run_id = sc.network.run_id or secrets.token_hex(3)
    log_dir = run_dir / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    if sc.network.mode == "peer":
        # full mesh on loopback: process k listens on its own port and connects to all
        # earlier ones (launcher, world, agents); gossip completes the picture
        ports = [f"tcp/127.0.0.1:{free_tcp_port()}" for _ in range(sc.n_drones + 2)]
        router = SessionConfig(mode="peer", listen=(ports[0],))
        network = f"peer mesh {ports[0]}"
        world_net = ["--session-mode", "peer", "--listen", ports[1], "--connect", ports[0]]
        agent_net = {
            i: ["--mode", "peer", "--listen", ports[i + 2]]
            + [a for ep in ports[: i + 2] for a in ("--connect", ep)]
            for i in range(sc.n_drones)
        }
    else:
        endpoint = sc.network.router_listen or f"tcp/127.0.0.1:{free_tcp_port()}"
        connect = sc.network.router_endpoint or endpoint.replace("/0.0.0.0:", "/127.0.0.1:")
        router = SessionConfig(mode="router", listen=(endpoint,))
        network = f"router {connect}"
        world_net = ["--connect", connect]
        agent_net = {i: ["--connect", connect] for i in range(sc.n_drones)}
    rec = Recorder(run_dir, sc, pgo=sc.pgo.enabled, network=network)
    tap = McapRecorder(run_dir / RECORDING_NAME, sc, run_id, network) if record else None
    common = ["--scenario", str(scenario_file), "--run-id", run_id]
    feeder = feeder_argv or [sys.executable, "-m", "swarm_runtime.cli", "world", str(scenario_file)]
    sup = _Supervisor(sc, common, agent_net, log_dir)
    failures: list[str] = []
    t0 = time.perf_counter()
    finished = False
    # Ctrl-C and SIGTERM only set a flag that the supervision loop checks: an exception
    # raised at an arbitrary bytecode can leave the inbox queue's lock held (inside
    # Queue.get), and Zenoh's callback threads then block on it, so undeclaring the
    # subscribers hangs (seen in CI: the launcher outlived a SIGINT by 15-30 s).
    stop = threading.Event()
    previous = {sig: signal.signal(sig, _flag(stop)) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        with open_session(router) as zs:
            bus = Bus(zs)
            try:
                bus.subscribe(keys.truth(run_id), Topic.TRUTH)
                bus.subscribe(keys.telemetry_all(run_id), Topic.TELEMETRY)
                for key_expr in recorded_key_exprs(run_id) if tap is not None else ():
                    bus.subscribe(key_expr, "recorded")
                sup.start()
                world_argv = [*feeder, "--run-id", run_id, *world_net]
                world = _spawn("world", world_argv, log_dir)
                sup.all.append(world)
                finished = _supervise(bus, rec, tap, world, sup, failures, on_progress, stop)
            finally:
                bus.close()
    except (KeyboardInterrupt, _InterruptedError):
        failures.append("interrupted")
        log.warning("interrupted: stopping every child")
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        stop_children(sup.all, grace_s=GRACE_S if finished else 0.5)
        wall = time.perf_counter() - t0
        frames = sum(1 for v in rec.frames_done.values() if v >= sc.n_drones)
        exit_codes = {c.name: c.proc.returncode for c in sup.all}
        extra = {"exit_codes": exit_codes, "failures": failures, "restarts": sup.restarts}
        if tap is not None:
            tap.close()
            extra["recording"] = RECORDING_NAME
        rec.close(wall, finished, extra)
    return RunResult(run_dir, finished, frames, wall, tuple(failures))


def _flag(stop: threading.Event) -> Callable[[int, FrameType | None], None]:
    """A signal handler that sets ``stop`` (the loop raises _InterruptedError there)."""

    def handler(_signum: int, _frame: FrameType | None) -> None:
        stop.set()

    return handler


def _supervise(
    bus: Bus,
    rec: Recorder,
    tap: McapRecorder | None,
    world: Child,
    sup: _Supervisor,
    failures: list[str],
    on_progress: Callable[[Recorder, int], None] | None,
    stop: threading.Event,
) -> bool:
    """Record until the world exits; True when it finished normally. Raises
    _InterruptedError once ``stop`` is set (Ctrl-C, SIGTERM)."""
    last_progress = 0.0
    while True:
        if stop.is_set():
            raise _InterruptedError()
        item = bus.get(0.05)
        while item is not None:
            _record(rec, tap, item)
            item = bus.get(0.0)
        frame = max(rec.frames_done, default=-1)
        sup.tick(frame, failures)
        now = time.monotonic()
        if on_progress is not None and now - last_progress > 0.2:
            on_progress(rec, frame + 1)
            last_progress = now
        code = world.proc.poll()
        if code is not None:
            time.sleep(0.2)
            item = bus.get(0.2)
            while item is not None:
                _record(rec, tap, item)
                item = bus.get(0.05)
            if code != 0:
                failures.append(f"world exited with status {code} (see logs/world.log)")
                raise LaunchError(failures[-1])
            return True


def _record(rec: Recorder, tap: McapRecorder | None, item: Inbound) -> None:
    try:
        msg = decode(item.payload)
    except MessageError as err:
        log.warning("recorder dropped a malformed %s message: %s", item.topic, err)
        return
    if isinstance(msg, TruthMsg):
        rec.on_truth(msg)
    elif isinstance(msg, TelemetryMsg):
        rec.on_telemetry(msg)
    if tap is not None:
        tap.write(item.key, item.payload, msg)


__all__ = ["run_swarm", "stop_children"]
