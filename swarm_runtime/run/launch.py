"""``swarm run``: one router session, one world process, one agent process per drone.

The launcher hosts the Zenoh router (a Python session in router mode on a free loopback
port), records truth and telemetry into the run directory (with ``record``, also every
sensor frame and inter-agent message into ``recording.mcap``), shows progress, and supervises
its children: they are started with ``subprocess`` (never fork after a session is open),
in their own process group, and always reaped: on success after the world's ``end``
message, otherwise (Ctrl-C, SIGTERM, a child failing) by SIGTERM then SIGKILL, by PID.
"""

from __future__ import annotations

import logging
import secrets
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from swarm_runtime.errors import LaunchError
from swarm_runtime.net.transport import Bus, SessionConfig, free_tcp_port, open_session
from swarm_runtime.process import stop_on_signal
from swarm_runtime.run.record import RunTap
from swarm_runtime.run.recorder import Recorder
from swarm_runtime.run.recording import RECORDING_NAME, McapRecorder
from swarm_runtime.run.result import OnProgress, RunResult, outcome
from swarm_runtime.run.supervisor import GRACE_S, Child, Supervisor, spawn, stop_children
from swarm_runtime.scenario import Scenario

log = logging.getLogger(__name__)


class _InterruptedError(Exception):
    pass


@dataclass(frozen=True)
class _Topology:
    """How the run's processes meet: the launcher's own session, a name for run.json,
    and the network arguments of the world and of each agent."""

    launcher: SessionConfig
    name: str
    world: list[str]
    agents: dict[int, list[str]]


def _topology(sc: Scenario) -> _Topology:
    """``network.mode``: a router the launcher hosts (or, with ``router_endpoint``, one
    that everyone joins, the launcher as a client), or a
    full peer mesh on loopback: process k listens on its own port and connects to all
    earlier ones (launcher, world, agents); gossip completes the picture."""
    if sc.network.mode == "peer":
        ports = [f"tcp/127.0.0.1:{free_tcp_port()}" for _ in range(sc.n_drones + 2)]
        return _Topology(
            SessionConfig(mode="peer", listen=(ports[0],)),
            f"peer mesh {ports[0]}",
            ["--session-mode", "peer", "--listen", ports[1], "--connect", ports[0]],
            {
                i: ["--mode", "peer", "--listen", ports[i + 2]]
                + [a for ep in ports[: i + 2] for a in ("--connect", ep)]
                for i in range(sc.n_drones)
            },
        )
    if sc.network.router_endpoint is not None:  # a router of the user's: everyone joins it
        connect = sc.network.router_endpoint
        launcher = SessionConfig(mode="client", connect=(connect,))
    else:
        endpoint = sc.network.router_listen or f"tcp/127.0.0.1:{free_tcp_port()}"
        connect = endpoint.replace("/0.0.0.0:", "/127.0.0.1:")
        launcher = SessionConfig(mode="router", listen=(endpoint,))
    return _Topology(
        launcher,
        f"router {connect}",
        ["--connect", connect],
        {i: ["--connect", connect] for i in range(sc.n_drones)},
    )


def run_swarm(
    scenario: Scenario,
    scenario_file: Path,
    run_dir: Path,
    on_progress: OnProgress | None = None,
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
    net = _topology(sc)
    rec = Recorder(run_dir, sc, pgo=sc.pgo.enabled, network=net.name)
    tap = McapRecorder(run_dir / RECORDING_NAME, sc, run_id, net.name) if record else None
    run = RunTap(rec, tap)
    common = ["--scenario", str(scenario_file), "--run-id", run_id]
    feeder = feeder_argv or [sys.executable, "-m", "swarm_runtime.cli", "world", str(scenario_file)]
    sup = Supervisor(sc, common, net.agents, log_dir)
    failures: list[str] = []
    t0, finished = time.perf_counter(), False
    stop = threading.Event()
    previous = {s: signal.signal(s, stop_on_signal(stop)) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        with open_session(net.launcher) as zs:
            bus = Bus(zs)
            try:
                run.subscribe(bus, run_id)
                sup.start()
                world_argv = [*feeder, "--run-id", run_id, *net.world]
                world = spawn("world", world_argv, log_dir)
                sup.all.append(world)
                finished = _supervise(bus, run, world, sup, failures, on_progress, stop)
            finally:
                bus.close()
    except (KeyboardInterrupt, _InterruptedError):
        failures.append("interrupted")
        log.warning("interrupted: stopping every child")
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        stop_children(sup.all, grace_s=GRACE_S if finished else 0.5)
        result = _close(run, sup, finished, time.perf_counter() - t0, failures)
    return result


def _close(
    run: RunTap, sup: Supervisor, finished: bool, wall_s: float, failures: list[str]
) -> RunResult:
    """Finalize the run directory (run.json, the recording) once every child is reaped.
    ``finished``: the world ended normally; the run finished if every agent finished
    every frame it should have (:func:`~swarm_runtime.run.result.outcome`)."""
    rec = run.rec
    done, reason = outcome(rec, rec.scenario.n_frames, failures, finished)
    exit_codes = {c.name: c.proc.returncode for c in sup.all}
    extra = {"exit_codes": exit_codes, "failures": failures, "restarts": sup.restarts}
    if run.tap is not None:
        run.tap.close()
        extra["recording"] = RECORDING_NAME
    interrupted = "interrupted" in failures
    result = RunResult(
        rec.run_dir, done, rec.finished_frames(), wall_s, tuple(failures), reason, interrupted
    )
    rec.close(wall_s, done, extra | result.run_json())
    return result


def _supervise(
    bus: Bus,
    run: RunTap,
    world: Child,
    sup: Supervisor,
    failures: list[str],
    on_progress: OnProgress | None,
    stop: threading.Event,
) -> bool:
    """Record until the world exits; True when it finished normally. Raises
    _InterruptedError once ``stop`` is set (Ctrl-C, SIGTERM)."""
    last_progress, rec = 0.0, run.rec
    while True:
        if stop.is_set():
            raise _InterruptedError()
        run.drain(bus, 0.05)
        frame = max(rec.frames_done, default=-1)
        sup.tick(frame, failures, rec.last_frames)
        now = time.monotonic()
        if on_progress is not None and now - last_progress > 0.2:
            on_progress(rec, rec.finished_frames())
            last_progress = now
        code = world.proc.poll()
        if code is not None:
            time.sleep(0.2)
            run.drain(bus, 0.2)
            if code != 0:
                failures.append(f"world exited with status {code} (see logs/world.log)")
                raise LaunchError(failures[-1])
            return True


__all__ = ["run_swarm"]
