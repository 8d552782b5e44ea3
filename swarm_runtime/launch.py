"""``swarm run``: one router session, one world process, one agent process per drone.

The launcher hosts the Zenoh router (a Python session in router mode on a free loopback
port), records truth and telemetry into the run directory, shows progress, and supervises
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
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import IO

from swarm_runtime import keys
from swarm_runtime.errors import LaunchError, MessageError
from swarm_runtime.messages import TelemetryMsg, TruthMsg, decode
from swarm_runtime.recorder import Recorder
from swarm_runtime.scenario import Scenario
from swarm_runtime.supervision import PARENT_ENV
from swarm_runtime.transport import Bus, SessionConfig, free_tcp_port, open_session

log = logging.getLogger(__name__)

GRACE_S = 3.0  # [s] children get this long to exit by themselves after the end
KILL_AFTER_S = 2.0  # [s] after SIGTERM, SIGKILL


@dataclass(frozen=True)
class RunResult:
    """What ``swarm run`` produced."""

    run_dir: Path
    finished: bool
    frames: int
    wall_s: float
    failures: tuple[str, ...] = ()


@dataclass
class Child:
    name: str
    proc: subprocess.Popen[bytes]
    log: IO[bytes]


class _InterruptedError(Exception):
    pass


def default_run_dir(scenario: Scenario, root: Path = Path("runs")) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return root / f"{scenario.name}-{stamp}"


def _spawn(name: str, argv: list[str], log_dir: Path) -> Child:
    f = (log_dir / f"{name}.log").open("wb")
    env = dict(os.environ)
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        env.setdefault(var, "1")  # one BLAS thread per agent process (see cli.py)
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


def run_swarm(
    scenario: Scenario,
    scenario_file: Path,
    run_dir: Path,
    on_progress: Callable[[Recorder, int], None] | None = None,
) -> RunResult:
    """Launch the swarm for ``scenario`` (already resolved and written to scenario_file).

    scenario_file: the YAML every child loads (the run directory's scenario.yaml).
    """
    sc = scenario
    run_id = sc.network.run_id or secrets.token_hex(3)
    log_dir = run_dir / "logs"
    log_dir.mkdir(parents=True, exist_ok=True)
    port = free_tcp_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    connect = sc.network.router_endpoint or endpoint
    router = SessionConfig(mode="router", listen=(endpoint,))
    rec = Recorder(run_dir, sc, pgo=sc.pgo.enabled, network=f"router {connect}")
    children: list[Child] = []
    failures: list[str] = []
    t0 = time.perf_counter()
    finished = False
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    try:
        with open_session(router) as zs:
            bus = Bus(zs)
            try:
                bus.subscribe(keys.truth(run_id), "truth")
                bus.subscribe(keys.telemetry_all(run_id), "telemetry")
                common = ["--scenario", str(scenario_file), "--connect", connect]
                common += ["--run-id", run_id]
                py = sys.executable
                for i in range(sc.n_drones):
                    argv = [py, "-m", "agents", "--id", str(i), *common]
                    children.append(_spawn(f"agent-{i}", argv, log_dir))
                world_argv = [py, "-m", "swarm_runtime.cli", "world", str(scenario_file)]
                world_argv += ["--connect", connect, "--run-id", run_id]
                world = _spawn("world", world_argv, log_dir)
                children.append(world)
                finished = _supervise(bus, rec, world, children, failures, on_progress)
            finally:
                bus.close()
    except (KeyboardInterrupt, _InterruptedError):
        failures.append("interrupted")
        log.warning("interrupted: stopping every child")
    finally:
        signal.signal(signal.SIGTERM, previous)
        stop_children(children, grace_s=GRACE_S if finished else 0.5)
        wall = time.perf_counter() - t0
        frames = sum(1 for v in rec.frames_done.values() if v >= sc.n_drones)
        exit_codes = {c.name: c.proc.returncode for c in children}
        rec.close(wall, finished, {"exit_codes": exit_codes, "failures": failures})
    return RunResult(run_dir, finished, frames, wall, tuple(failures))


def _raise_interrupt(signum: int, _frame: FrameType | None) -> None:
    raise _InterruptedError()


def _supervise(
    bus: Bus,
    rec: Recorder,
    world: Child,
    children: list[Child],
    failures: list[str],
    on_progress: Callable[[Recorder, int], None] | None,
) -> bool:
    """Record until the world exits; True when it finished normally."""
    last_progress = 0.0
    while True:
        item = bus.get(0.1)
        while item is not None:
            _record(rec, item.topic, item.payload)
            item = bus.get(0.0)
        now = time.monotonic()
        if on_progress is not None and now - last_progress > 0.2:
            on_progress(rec, max(rec.frames_done, default=-1) + 1)
            last_progress = now
        code = world.proc.poll()
        for c in children:
            if c is not world and c.proc.poll() not in (None, 0):
                msg = f"{c.name} exited with status {c.proc.returncode} (see logs/{c.name}.log)"
                if msg not in failures:
                    failures.append(msg)
                    log.error(msg)
        if code is not None:
            time.sleep(0.2)
            item = bus.get(0.2)
            while item is not None:
                _record(rec, item.topic, item.payload)
                item = bus.get(0.05)
            if code != 0:
                failures.append(f"world exited with status {code} (see logs/world.log)")
                raise LaunchError(failures[-1])
            return True


def _record(rec: Recorder, topic: str, payload: bytes) -> None:
    try:
        msg = decode(payload)
    except MessageError as err:
        log.warning("recorder dropped a malformed %s message: %s", topic, err)
        return
    if isinstance(msg, TruthMsg):
        rec.on_truth(msg)
    elif isinstance(msg, TelemetryMsg):
        rec.on_telemetry(msg)


__all__ = ["RunResult", "default_run_dir", "run_swarm", "stop_children"]
