"""``swarm view`` (the live or recorded 3D view in the browser) and ``swarm bridge ros2``.

    swarm view --connect tcp/HOST:7447 --run-id RUN [--scenario FILE]   # a running swarm
    swarm view runs/<run>/recording.mcap [--save FILE.rrd]              # a finished run
    swarm bridge ros2 --connect tcp/HOST:7447 --run-id RUN [--namespace swarm]

The viewer and the bridge only read: see docs/view.md. Rerun, the Foxglove schemas and
rosbags come with the ``view`` extra; they are imported only when one of these runs.
"""

from __future__ import annotations

import argparse
import os
import signal
import threading
import time
from pathlib import Path

from swarm_runtime.cli.nodes import add_network_arguments, session_config
from swarm_runtime.errors import LaunchError
from swarm_runtime.scenario import load_scenario


def _observers(value: str) -> frozenset[int] | None:
    """``all`` or a comma-separated list of drone ids."""
    if value == "all":
        return None
    try:
        return frozenset(int(v) for v in value.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--observer {value!r}: give all or ids like 0,3"
        ) from None


def _stop_event() -> threading.Event:
    from swarm_runtime.run.record import stop_on_signal

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop_on_signal(stop))
    return stop


def _screenshot(url: str, out: Path, wait_s: float) -> None:
    from swarm_runtime.view.browser import browser

    with browser() as b:
        b.open(url)
        time.sleep(wait_s)
        b.screenshot(out)
    print(f"screenshot: {out}", flush=True)


def cmd_view(args: argparse.Namespace) -> int:
    from swarm_runtime.view.live import ViewOptions

    if args.nice:
        os.nice(args.nice)
    options = ViewOptions(args.web_port, args.grpc_port, args.host, args.observer)
    stop = _stop_event()
    if args.recording:
        return _view_recording(args, options, stop)
    if not args.connect or not args.run_id:
        raise LaunchError("swarm view: give RECORDING.mcap, or --connect ENDPOINT and --run-id RUN")
    from swarm_runtime.view.live import run_live_view

    sc = load_scenario(args.scenario) if args.scenario else None
    session = session_config(args, "client")
    run_live_view(
        session, args.run_id, sc, options, stop, args.duration,
        on_served=lambda s: print(f"live view: {s.web_url}", flush=True),
    )  # fmt: skip
    return 0


def _view_recording(args: argparse.Namespace, options: object, stop: threading.Event) -> int:
    from swarm_runtime.view.live import ViewOptions
    from swarm_runtime.view.recorded import view_recording

    assert isinstance(options, ViewOptions)
    save = Path(args.save) if args.save else None
    view = view_recording(Path(args.recording), options, save)  # served while view lives
    if view.server is None:
        print(f"{view.frames} frames written to {save} (open it with `rerun {save}`)")
        return 0
    print(f"{view.frames} frames; view: {view.server.web_url} (Ctrl-C to stop)", flush=True)
    if args.screenshot:
        _screenshot(view.server.web_url, Path(args.screenshot), args.wait)
    else:
        stop.wait(args.duration if args.duration else None)
    view.stream.flush()
    return 0


def cmd_bridge_ros2(args: argparse.Namespace) -> int:
    from swarm_runtime.view.ros2 import run_ros2_bridge

    rate = load_scenario(args.scenario).rate_hz if args.scenario else args.rate
    stop = _stop_event()
    print(f"bridging run {args.run_id} to ROS 2 keys {args.namespace}/drone_*/neighbour_*/pose")
    stats = run_ros2_bridge(
        session_config(args, "client"), args.run_id, rate, stop, args.namespace, args.duration
    )
    print(f"{stats.messages} telemetry messages, {stats.published} poses published")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``view`` and ``bridge ros2``."""
    v = sub.add_parser("view", help="3D view in the browser: a running swarm or a recording")
    v.add_argument("recording", nargs="?", help="a recording.mcap (else --connect, --run-id)")
    add_network_arguments(v, "Zenoh endpoint (the swarm's router)")
    v.add_argument("--run-id", help="run to view (live)")
    v.add_argument("--scenario", help="the run's scenario YAML, for the trees (live)")
    v.add_argument("--observer", type=_observers, default=None, help="all (default) or ids: 0,3")
    v.add_argument("--web-port", type=int, default=9090, help="port of the web viewer page")
    v.add_argument("--grpc-port", type=int, default=9876, help="port of Rerun's data server")
    v.add_argument("--host", default="127.0.0.1", help="this machine's address, for the URL")
    v.add_argument("--duration", type=float, help="stop after this many seconds")
    v.add_argument("--save", help="recording: write an .rrd file instead of serving")
    v.add_argument("--screenshot", help="recording: write a PNG of the page (headless Chromium)")
    v.add_argument("--wait", type=float, default=25.0, help="seconds before the screenshot")
    v.add_argument("--nice", type=int, default=0, help="lower this process's CPU priority")
    v.set_defaults(func=cmd_view)

    b = sub.add_parser("bridge", help="republish the swarm's estimates for other systems")
    bsub = b.add_subparsers(dest="bridge", required=True)
    r = bsub.add_parser("ros2", help="PoseWithCovarianceStamped (CDR) per agent and neighbour")
    add_network_arguments(r, "Zenoh endpoint (the swarm's router)")
    r.add_argument("--run-id", required=True, help="run to bridge")
    r.add_argument("--namespace", default="swarm", help="first part of every key (ROS 2 topic)")
    r.add_argument("--scenario", help="the run's scenario YAML (for its frame rate)")
    r.add_argument("--rate", type=float, default=10.0, help="frame rate [Hz] without --scenario")
    r.add_argument("--duration", type=float, help="stop after this many seconds")
    r.set_defaults(func=cmd_bridge_ros2)
