"""``swarm world``, ``feed``, ``agent``, ``router``, ``monitor``: the processes of a swarm
on a network (Zenoh is imported only when one of them runs)."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path
from typing import TYPE_CHECKING

from swarm_runtime.cli.runs import _overrides, scenario_args
from swarm_runtime.errors import LaunchError, SecurityError
from swarm_runtime.scenario import load_scenario

if TYPE_CHECKING:
    from swarm_runtime.net.transport import SessionConfig
    from swarm_runtime.run.result import OnProgress, RunResult

log = logging.getLogger("swarm")


def session_config(args: argparse.Namespace, mode: str) -> SessionConfig:
    """SessionConfig from --connect/--listen and the optional --tls-dir/--identity."""
    from swarm_runtime.net.transport import SessionConfig

    options: dict[str, object] = {}
    if getattr(args, "tls_dir", None):
        from swarm_runtime.net.security import tls_options

        if not args.identity:
            raise LaunchError("--tls-dir needs --identity (e.g. drone-3, world, router)")
        options = tls_options(
            Path(args.tls_dir), args.identity, listen=bool(args.listen), connect=bool(args.connect)
        )
    return SessionConfig(
        mode=mode,  # type: ignore[arg-type]
        listen=tuple(args.listen),
        connect=tuple(args.connect),
        options=options,
    )


def add_network_arguments(p: argparse.ArgumentParser, connect_help: str) -> None:
    p.add_argument("--connect", action="append", default=[], help=connect_help)
    p.add_argument("--listen", action="append", default=[], help="Zenoh endpoint to listen on")
    p.add_argument("--tls-dir", help="certificates made by `swarm certs` (mutual TLS)")
    p.add_argument("--identity", help="certificate name in --tls-dir: drone-K, world, ...")


def cmd_router(args: argparse.Namespace) -> int:
    import signal
    import threading

    from swarm_runtime.net.transport import SessionConfig, open_session

    conf = session_config(args, "router")
    if args.acl_run is not None:
        from swarm_runtime.net.security import access_control

        if not args.tls_dir:
            raise SecurityError(
                "--acl-run needs --tls-dir: the ACL matches the certificate names of the "
                "connecting processes, so without TLS it would refuse every one of them"
            )
        options = dict(conf.options)
        options["access_control"] = access_control(args.acl_run, args.acl_drones)
        conf = SessionConfig(conf.mode, conf.listen, conf.connect, options)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with open_session(conf):
        print(f"router listening on {', '.join(conf.listen)} (Ctrl-C to stop)", flush=True)
        stop.wait(args.duration if args.duration else None)
    return 0


def cmd_monitor(args: argparse.Namespace) -> int:
    import time

    from rich.live import Live
    from rich.text import Text

    from swarm_runtime.net.transport import Bus, open_session
    from swarm_runtime.run.monitor import Monitor

    if args.tls_dir and args.run_id == "*":
        raise SecurityError(
            "with --tls-dir, give the run's --run-id: the router's ACL lets the monitor "
            "read that run's keys only, and a watch on every run would see nothing"
        )
    with open_session(session_config(args, "client")) as zs:
        bus = Bus(zs)
        try:
            mon = Monitor(bus, args.run_id)
            mon.start()
            end = time.monotonic() + args.duration if args.duration else float("inf")
            if args.plain:
                next_print = 0.0
                while time.monotonic() < end:
                    mon.poll(0.1)
                    if time.monotonic() >= next_print:
                        print("\n".join(mon.lines()), flush=True)
                        next_print = time.monotonic() + args.interval
            else:
                with Live(Text(""), refresh_per_second=4) as live:
                    while time.monotonic() < end:
                        mon.poll(0.1)
                        live.update(Text("\n".join(mon.lines())))
        finally:
            bus.close()
    return 0


def cmd_feed(args: argparse.Namespace) -> int:
    from swarm_runtime.run.recording import read_recording
    from swarm_runtime.run.replay import run_feeder

    recording = read_recording(Path(args.recording))
    sc = load_scenario(args.scenario) if args.scenario else recording.scenario
    stats = run_feeder(sc, recording.frames, session_config(args, args.session_mode), args.run_id)
    log.info("feeder done: %s", stats)
    return 0


def cmd_record(args: argparse.Namespace) -> int:
    from swarm_runtime.cli.runs import execute, fresh_run_dir
    from swarm_runtime.run.record import record_swarm
    from swarm_runtime.run.result import default_run_dir

    sc = load_scenario(args.scenario, args.set)
    run_dir = Path(args.out) if args.out else default_run_dir(sc.name, kind="recorded")
    if not fresh_run_dir(run_dir, args.force):
        return 2
    session = session_config(args, "client")

    def go(on_progress: OnProgress) -> RunResult:
        return record_swarm(sc, session, args.run_id, run_dir, args.record, on_progress)

    return execute(sc, run_dir, go)


def cmd_world(args: argparse.Namespace) -> int:
    from swarm_runtime.world.node import run_world

    sc = load_scenario(args.scenario, _overrides(args))
    session = session_config(args, args.session_mode)
    stats = run_world(sc, session, args.run_id or sc.network.run_id or "swarm")
    log.info("world done: %s", stats)
    return 0


def cmd_agent(args: argparse.Namespace) -> int:
    from agents.__main__ import agent_main

    return agent_main(args)


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register world, feed, agent, router and monitor."""
    from agents.__main__ import add_agent_arguments

    w = sub.add_parser("world", help="run the simulator process that feeds the agents")
    scenario_args(w)
    add_network_arguments(w, "Zenoh endpoint (the router)")
    w.add_argument("--session-mode", choices=("client", "peer", "router"), default="client")
    w.add_argument("--mode", choices=("lockstep", "realtime"))
    w.add_argument("--run-id", help="key namespace of the run")
    w.set_defaults(func=cmd_world)

    rc = sub.add_parser("record", help="record a swarm running on a network into a run directory")
    scenario_args(rc)
    add_network_arguments(rc, "Zenoh endpoint (the swarm's router)")
    rc.add_argument("--run-id", required=True, help="key namespace of the run to record")
    rc.add_argument("--out", help="run directory (default runs/<name>-recorded-<time>)")
    rc.add_argument("--force", action="store_true", help="write into a non-empty --out")
    rc.add_argument("--record", action="store_true", help="also write recording.mcap")
    rc.set_defaults(func=cmd_record)

    a = sub.add_parser("agent", help="run one drone agent (same as python -m agents)")
    add_agent_arguments(a)
    a.set_defaults(func=cmd_agent)

    ro = sub.add_parser("router", help="run a Zenoh router (a Python session in router mode)")
    add_network_arguments(ro, "another router to connect to")
    ro.add_argument("--acl-run", help="enforce per-drone access control for this run id")
    ro.add_argument("--acl-drones", type=int, default=64, help="drone count for --acl-run")
    ro.add_argument("--duration", type=float, help="stop after this many seconds")
    ro.set_defaults(func=cmd_router)

    mo = sub.add_parser("monitor", help="live table: alive, frame rate, bytes/s, RPE")
    add_network_arguments(mo, "Zenoh endpoint (the router)")
    mo.add_argument("--run-id", default="*", help="run to watch (default: any)")
    mo.add_argument("--duration", type=float, help="stop after this many seconds")
    mo.add_argument("--plain", action="store_true", help="print plain text tables")
    mo.add_argument("--interval", type=float, default=1.0, help="seconds between tables")
    mo.set_defaults(func=cmd_monitor)

    fd = sub.add_parser("feed", help="publish a recording's frames (the world of a replay)")
    fd.add_argument("recording", help="a recording.mcap")
    fd.add_argument("--scenario", help="scenario YAML (default: the recorded one)")
    add_network_arguments(fd, "Zenoh endpoint (the router)")
    fd.add_argument("--session-mode", choices=("client", "peer", "router"), default="client")
    fd.add_argument("--run-id", required=True, help="key namespace of the run")
    fd.set_defaults(func=cmd_feed)


def add_certs_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``swarm certs --drones N --out DIR [--host H]... [--force]``; returns the parser."""
    p: argparse.ArgumentParser = subparsers.add_parser(
        "certs", help="make a CA and one TLS certificate per drone, world, router, monitor"
    )
    p.add_argument("--drones", type=int, required=True, help="number of drone certificates")
    p.add_argument("--out", required=True, help="directory to write (must be empty or new)")
    p.add_argument(
        "--host",
        action="append",
        default=[],
        help="DNS name or IP the certificates are valid for (repeat; default localhost "
        "and 127.0.0.1): the host part of the tls/HOST:PORT endpoints",
    )
    p.add_argument("--force", action="store_true", help="overwrite a non-empty --out")
    p.set_defaults(func=cmd_certs)
    return p


def cmd_certs(args: argparse.Namespace) -> int:
    """``swarm certs``: write the certificates and print a one-line summary."""
    from swarm_runtime.net.certs import make_certs
    from swarm_runtime.net.security import CA_NAME, DEFAULT_HOSTS

    hosts = tuple(args.host) or DEFAULT_HOSTS
    written = make_certs(Path(args.out), args.drones, hosts=hosts, force=args.force)
    leaves = [n for n in written if n != CA_NAME]
    drones = f"drone-0..drone-{args.drones - 1}, " if args.drones > 0 else ""
    rest = ", ".join(n for n in leaves if not n.startswith("drone-"))
    print(
        f"{args.out}: CA + {len(leaves)} certificates ({drones}{rest}) "
        f"for {', '.join(hosts)}; keep the *-key.pem files private"
    )
    return 0
