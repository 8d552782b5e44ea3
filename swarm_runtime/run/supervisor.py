"""The launcher's children: starting them (``subprocess``, their own process group, one
BLAS thread, pinned to a CPU), the fault schedule of crashes, restarts and late joins, and
reaping them by PID (SIGTERM, then SIGKILL)."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from swarm_runtime.faults.membership import membership_schedule
from swarm_runtime.process import PARENT_ENV, one_blas_thread
from swarm_runtime.scenario import Scenario

log = logging.getLogger(__name__)

GRACE_S = 3.0  # [s] children get this long to exit by themselves after the end
KILL_AFTER_S = 2.0  # [s] after SIGTERM, SIGKILL


@dataclass
class Child:
    name: str
    proc: subprocess.Popen[bytes]
    log: IO[bytes]


def spawn(name: str, argv: list[str], log_dir: Path) -> Child:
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


class Supervisor:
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
        child = spawn(name, argv, self.log_dir)
        self.agents[i] = child
        self.all.append(child)

    def start(self) -> None:
        for i in range(self.sc.n_drones):
            if i not in self.late:
                self.start_agent(i, rejoin=False)

    def tick(self, frame: int, failures: list[str], reported: dict[int, int]) -> None:
        """Apply the events due by ``frame`` (the newest frame any agent reported) and
        react to agents that died. ``reported``: each drone's newest reported frame; a
        crash waits for the crashing agent's own report of its last frame, so it never
        cuts that frame short (the first report of the frame, from another agent, raced
        it: networked crash-rejoin-8 lost drone 3's frame 199 in one of three runs)."""
        while self.events and self.events[0][0] <= frame:
            at, what, i = self.events[0]
            child = self.agents.get(i)
            running = child is not None and child.proc.poll() is None
            if what == "kill" and running and reported.get(i, -1) < at:
                break  # its frame is still in flight
            self.events.pop(0)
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
