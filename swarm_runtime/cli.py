"""``swarm``: a thin command line over the library functions.

    swarm run SCENARIO [--matcher M] [--no-pgo] [--set k=v]... [--out DIR] [--offline] [--record]
    swarm replay RUN_DIR/recording.mcap [--matcher M] [--no-pgo] [--offline] [--out DIR]
    swarm export-tum RUN_DIR [--out DIR]
    swarm validate SCENARIO [--set k=v]...
    swarm agent --id I --scenario FILE --connect tcp/HOST:PORT --run-id RUN
    swarm world SCENARIO --connect tcp/HOST:PORT --run-id RUN
    swarm report RUN_DIR
    swarm feed RECORDING --connect tcp/HOST:PORT --run-id RUN
    swarm bench paper [--out DIR] [--seeds N] [--quick] [--jobs N]

Exit status: 0 success, 1 run failed, 2 bad input (scenario, arguments, run directory),
3 network or launch failure, 130 interrupted. Errors are one clear message, no traceback.
"""

from __future__ import annotations

from swarm_runtime.process import one_blas_thread

one_blas_thread()  # before numpy is imported (swarm_runtime.process)

import argparse
import logging
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from swarm_runtime.errors import LaunchError, ReportError, ScenarioError, SecurityError
from swarm_runtime.net.transport import SessionConfig
from swarm_runtime.run.recording import RecordingError
from swarm_runtime.scenario import Scenario, dump_scenario, load_scenario

if TYPE_CHECKING:
    from swarm_runtime.run.launch import RunResult
    from swarm_runtime.run.recorder import Recorder

    OnProgress = Callable[[Recorder, int], None]

log = logging.getLogger("swarm")


def _overrides(args: argparse.Namespace) -> list[str]:
    sets = list(getattr(args, "set", []))
    if getattr(args, "matcher", None):
        sets.append(f"matcher={args.matcher}")
    if getattr(args, "no_pgo", False):
        sets.append("pgo.enabled=false")
    if getattr(args, "mode", None):
        sets.append(f"mode={args.mode}")
    return sets


def cmd_validate(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario, args.set)
    print(
        f"{args.scenario}: ok - {sc.name}: {sc.n_drones} drones, {sc.n_frames} frames at "
        f"{sc.rate_hz:g} Hz, matcher {sc.matcher}, mode {sc.mode}"
    )
    if args.print:
        print(dump_scenario(sc), end="")
    return 0


def _progress_run(sc: Scenario, run: object) -> object:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn(f"[bold]{sc.name}[/] {sc.n_drones} drones {sc.matcher}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[info]}"),
        transient=False,
    )


def _fresh_run_dir(run_dir: Path, force: bool) -> bool:
    if run_dir.exists() and any(run_dir.iterdir()) and not force:
        print(
            f"error: {run_dir} exists and is not empty; choose another --out or add --force",
            file=sys.stderr,
        )
        return False
    run_dir.mkdir(parents=True, exist_ok=True)
    return True


def _execute(sc: Scenario, run_dir: Path, go: Callable[[OnProgress], RunResult]) -> int:
    """Run ``go(on_progress)`` under a progress bar, then write and print the report."""
    from rich.progress import Progress

    from swarm_runtime.report import format_summary, write_report

    progress = _progress_run(sc, None)
    assert isinstance(progress, Progress)
    with progress:
        task = progress.add_task("run", total=sc.n_frames, info="starting")

        def on_progress(rec: Recorder, frames: int) -> None:
            rpe = rec.rpe_so_far
            progress.update(task, completed=frames, info=f"RPE {rpe:.3f} m")

        result = go(on_progress)
        progress.update(task, completed=result.frames)
    try:
        report = write_report(run_dir)
    except ReportError as err:
        print(f"error: the run left no report: {err}", file=sys.stderr)
        return 1
    print(format_summary(report))
    print(f"run directory: {run_dir}")
    return 0 if result.finished else 1


def cmd_run(args: argparse.Namespace) -> int:
    from swarm_runtime.run.launch import RunResult, default_run_dir, run_swarm
    from swarm_runtime.run.offline import run_offline

    sc = load_scenario(args.scenario, _overrides(args))
    run_dir = Path(args.out) if args.out else default_run_dir(sc)
    if not _fresh_run_dir(run_dir, args.force):
        return 2
    scenario_file = run_dir / "scenario.yaml"
    scenario_file.write_text(dump_scenario(sc), encoding="utf-8")

    def go(on_progress: OnProgress) -> RunResult:
        if args.offline:

            def on_frame(frame: int, rec: Recorder) -> None:
                on_progress(rec, frame + 1)

            rec = run_offline(sc, run_dir, sc.pgo.enabled, on_frame=on_frame, record=args.record)
            return RunResult(run_dir, True, sc.n_frames, float(rec.info["wall_s"]))
        return run_swarm(sc, scenario_file, run_dir, on_progress=on_progress, record=args.record)

    return _execute(sc, run_dir, go)


def cmd_replay(args: argparse.Namespace) -> int:
    from swarm_runtime.run.recording import read_recording
    from swarm_runtime.run.replay import default_replay_dir, replay, replay_scenario

    recording = read_recording(Path(args.recording))
    sc = replay_scenario(recording, _overrides(args))
    run_dir = Path(args.out) if args.out else default_replay_dir(sc)
    if not _fresh_run_dir(run_dir, args.force):
        return 2
    return _execute(sc, run_dir, lambda on: replay(recording, sc, run_dir, args.offline, on))


def cmd_feed(args: argparse.Namespace) -> int:
    from swarm_runtime.run.recording import read_recording
    from swarm_runtime.run.replay import run_feeder

    recording = read_recording(Path(args.recording))
    sc = load_scenario(args.scenario) if args.scenario else recording.scenario
    stats = run_feeder(sc, recording.frames, session_config(args, args.session_mode), args.run_id)
    log.info("feeder done: %s", stats)
    return 0


def cmd_export_tum(args: argparse.Namespace) -> int:
    from swarm_runtime.report.tum import export_tum

    res = export_tum(Path(args.run_dir), Path(args.out) if args.out else None)
    print(f"{len(res.pairs)} observer-target pairs: est_i_j.txt and gt_i_j.txt in {res.out_dir}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from swarm_runtime.report import format_summary, write_report

    report = write_report(Path(args.run_dir))
    print(format_summary(report))
    return 0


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

    from swarm_runtime.net.transport import open_session

    conf = session_config(args, "router")
    if args.acl_run is not None:
        from swarm_runtime.net.security import access_control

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


def build_parser() -> argparse.ArgumentParser:
    from agents.__main__ import add_agent_arguments

    p = argparse.ArgumentParser(prog="swarm", description="decentralized swarm localization")
    p.add_argument("--log-level", default="WARNING", help="DEBUG, INFO, WARNING, ERROR")
    sub = p.add_subparsers(dest="command", required=True)

    def scenario_args(sp: argparse.ArgumentParser) -> None:
        sp.add_argument("scenario", help="scenario YAML file (see docs/scenarios.md)")
        sp.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="KEY=VALUE",
            help="override a field, e.g. --set seed=7 --set faults.packet_loss=0.1",
        )

    r = sub.add_parser("run", help="launch a swarm on this machine and write a run directory")
    scenario_args(r)
    r.add_argument("--matcher", help="none | simple@T | learned (overrides the scenario)")
    r.add_argument("--no-pgo", action="store_true", help="front end only (the PGO ablation)")
    r.add_argument("--mode", choices=("lockstep", "realtime"))
    r.add_argument("--out", help="run directory (default runs/<name>-<time>)")
    r.add_argument("--force", action="store_true", help="write into a non-empty --out")
    r.add_argument(
        "--offline",
        action="store_true",
        help="run every agent in this process without Zenoh (same code, lockstep)",
    )
    r.add_argument("--record", action="store_true", help="also write recording.mcap")
    r.set_defaults(func=cmd_run)

    rp = sub.add_parser("replay", help="re-estimate a recording.mcap with fresh agents")
    rp.add_argument("recording", help="RUN_DIR/recording.mcap of `swarm run --record`")
    rp.add_argument("--matcher", help="none | simple@T | learned (default: the recorded one)")
    rp.add_argument("--no-pgo", action="store_true", help="front end only (the PGO ablation)")
    rp.add_argument("--offline", action="store_true", help="every agent in this process")
    rp.add_argument("--out", help="run directory (default runs/<name>-replay-<time>)")
    rp.add_argument("--force", action="store_true", help="write into a non-empty --out")
    rp.set_defaults(func=cmd_replay)

    fd = sub.add_parser("feed", help="publish a recording's frames (the world of a replay)")
    fd.add_argument("recording", help="a recording.mcap")
    fd.add_argument("--scenario", help="scenario YAML (default: the recorded one)")
    add_network_arguments(fd, "Zenoh endpoint (the router)")
    fd.add_argument("--session-mode", choices=("client", "peer", "router"), default="client")
    fd.add_argument("--run-id", required=True, help="key namespace of the run")
    fd.set_defaults(func=cmd_feed)

    ex = sub.add_parser("export-tum", help="per-pair trajectories in TUM format (for evo)")
    ex.add_argument("run_dir")
    ex.add_argument("--out", help="folder (default RUN_DIR/tum)")
    ex.set_defaults(func=cmd_export_tum)

    v = sub.add_parser("validate", help="check a scenario file; exit 2 if it is wrong")
    scenario_args(v)
    v.add_argument("--print", action="store_true", help="print the resolved scenario")
    v.set_defaults(func=cmd_validate)

    rep = sub.add_parser("report", help="(re)build metrics.json and plots of a run")
    rep.add_argument("run_dir")
    rep.set_defaults(func=cmd_report)

    w = sub.add_parser("world", help="run the simulator process that feeds the agents")
    scenario_args(w)
    add_network_arguments(w, "Zenoh endpoint (the router)")
    w.add_argument("--session-mode", choices=("client", "peer", "router"), default="client")
    w.add_argument("--mode", choices=("lockstep", "realtime"))
    w.add_argument("--run-id", help="key namespace of the run")
    w.set_defaults(func=cmd_world)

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

    from swarm_runtime.bench.cli import add_parser as add_bench_command
    from swarm_runtime.net.security import add_certs_command
    from swarm_runtime.training.cli import add_parser as add_train_command

    add_certs_command(sub)
    add_train_command(sub)
    add_bench_command(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=str(args.log_level).upper(), format="%(levelname)s %(message)s")
    try:
        code: int = args.func(args)
        return code
    except ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (ReportError, SecurityError, RecordingError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except LaunchError as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
