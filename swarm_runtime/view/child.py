"""``swarm run --view``: the live view as a child process beside the launcher.

The viewer is ``swarm view --connect ROUTER --run-id RUN`` with its own Zenoh session: a
client of the router the launcher hosts (or of ``network.router_endpoint``), like any
``swarm view`` of a remote swarm. So that it knows where to connect before the launcher
starts, ``swarm run --view`` fixes the run id and the router's port in the scenario
(``network.run_id``, ``network.router_listen``) when the scenario leaves them open. The
child runs at a lower CPU priority (``nice``), is not one of the launcher's supervised
children (the world's lockstep barrier knows nothing of it) and is stopped, by PID, when
the run ends.
"""

from __future__ import annotations

import contextlib
import secrets
import sys
from collections.abc import Iterator
from pathlib import Path

from swarm_runtime.errors import LaunchError
from swarm_runtime.net.transport import free_tcp_port
from swarm_runtime.run.supervisor import Child, spawn, stop_children
from swarm_runtime.scenario import Scenario
from swarm_runtime.view.server import web_url

VIEWER_NICE = 10  # the viewer yields the CPU to the agents


def view_overrides(sc: Scenario) -> list[str]:
    """``--set`` overrides that fix the run id and the router's endpoint, where open."""
    if sc.network.mode == "peer":
        raise LaunchError(
            "--view joins the launcher's router, and network.mode is peer; run the peer mesh "
            "without --view and start `swarm view --connect <an agent's endpoint> --run-id RUN`"
        )
    out = []
    if not sc.network.run_id:
        out.append(f"network.run_id={secrets.token_hex(3)}")
    if sc.network.router_endpoint is None and sc.network.router_listen is None:
        out.append(f"network.router_listen=tcp/127.0.0.1:{free_tcp_port()}")
    return out


def router_of(sc: Scenario) -> str:
    """The endpoint a client of the run connects to (as the launcher's children do)."""
    if sc.network.router_endpoint is not None:
        return sc.network.router_endpoint
    if sc.network.router_listen is None:
        raise LaunchError("the scenario names no router endpoint; apply view_overrides first")
    return sc.network.router_listen.replace("/0.0.0.0:", "/127.0.0.1:")


@contextlib.contextmanager
def viewer_child(
    sc: Scenario, scenario_file: Path, log_dir: Path, web_port: int
) -> Iterator[tuple[Child, str]]:
    """Start the live viewer of ``sc``'s run (logs in ``log_dir/view.log``); yields the
    child and the web URL; stops it, by PID, on exit."""
    grpc_port = free_tcp_port()
    argv = [
        sys.executable, "-m", "swarm_runtime.cli", "view",
        "--connect", router_of(sc), "--run-id", str(sc.network.run_id),
        "--scenario", str(scenario_file),
        "--web-port", str(web_port), "--grpc-port", str(grpc_port),
        "--nice", str(VIEWER_NICE),
    ]  # fmt: skip
    log_dir.mkdir(parents=True, exist_ok=True)
    child = spawn("view", argv, log_dir)
    try:
        yield child, web_url("127.0.0.1", web_port, grpc_port)
    finally:
        stop_children([child], grace_s=0.0)
