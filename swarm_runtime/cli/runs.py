"""``swarm run``, ``replay``, ``validate``, ``report``, ``export-tum``: runs and their
directories."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from swarm_runtime.errors import ReportError
from swarm_runtime.run.result import ExitCode, OnProgress, RunResult, default_run_dir
from swarm_runtime.scenario import Scenario, dump_scenario, load_scenario

if TYPE_CHECKING:
    from collections.abc import Callable

    from swarm_runtime.run.recorder import Recorder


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


def fresh_run_dir(run_dir: Path, force: bool) -> bool:
    if run_dir.exists() and any(run_dir.iterdir()) and not force:
        print(
            f"error: {run_dir} exists and is not empty; choose another --out or add --force",
            file=sys.stderr,
        )
        return False
    run_dir.mkdir(parents=True, exist_ok=True)
    return True


def execute(sc: Scenario, run_dir: Path, go: Callable[[OnProgress], RunResult]) -> int:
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
        return int(ExitCode.INCOMPLETE)
    print(format_summary(report))
    print(f"run directory: {run_dir}")
    if not result.finished:
        print(f"error: {result.reason} (run.json: outcome)", file=sys.stderr)
    return int(result.code)


def cmd_run(args: argparse.Namespace) -> int:
    sc = load_scenario(args.scenario, _overrides(args))
    if args.view:  # the live view joins the launcher's router: fix its run id and port now
        from swarm_runtime.view.child import view_overrides

        if args.offline:
            print("error: --view needs the networked run; with --offline use --record and "
                  "then swarm view RUN_DIR/recording.mcap", file=sys.stderr)  # fmt: skip
            return 2
        sc = load_scenario(args.scenario, _overrides(args) + view_overrides(sc))
    run_dir = Path(args.out) if args.out else default_run_dir(sc.name)
    if not fresh_run_dir(run_dir, args.force):
        return 2
    scenario_file = run_dir / "scenario.yaml"
    scenario_file.write_text(dump_scenario(sc), encoding="utf-8")

    def go(on_progress: OnProgress) -> RunResult:
        if args.offline:  # no Zenoh: the launcher is not even imported
            from swarm_runtime.run.offline import run_offline

            return run_offline(
                sc, run_dir, sc.pgo.enabled, on_progress=on_progress, record=args.record
            )
        from swarm_runtime.run.launch import run_swarm

        if args.view:
            from swarm_runtime.view.child import viewer_child

            with viewer_child(sc, scenario_file, run_dir / "logs", args.view_port) as (_, url):
                print(f"live view: {url}", flush=True)
                return run_swarm(sc, scenario_file, run_dir, on_progress, record=args.record)
        return run_swarm(sc, scenario_file, run_dir, on_progress=on_progress, record=args.record)

    return execute(sc, run_dir, go)


def cmd_replay(args: argparse.Namespace) -> int:
    from swarm_runtime.run.recording import read_recording
    from swarm_runtime.run.replay import replay, replay_scenario

    recording = read_recording(Path(args.recording))
    sc = replay_scenario(recording, _overrides(args))
    run_dir = Path(args.out) if args.out else default_run_dir(sc.name, kind="replay")
    if not fresh_run_dir(run_dir, args.force):
        return 2
    return execute(sc, run_dir, lambda on: replay(recording, sc, run_dir, args.offline, on))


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


def scenario_args(sp: argparse.ArgumentParser) -> None:
    """The scenario file argument and ``--set`` overrides."""
    sp.add_argument("scenario", help="scenario YAML file (see docs/scenarios.md)")
    sp.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a field, e.g. --set seed=7 --set faults.packet_loss=0.1",
    )


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register run, replay, export-tum, validate and report."""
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
    r.add_argument("--view", action="store_true", help="live 3D view in the browser (docs/view.md)")
    r.add_argument("--view-port", type=int, default=9090, help="port of --view's web page")
    r.set_defaults(func=cmd_run)

    rp = sub.add_parser("replay", help="re-estimate a recording.mcap with fresh agents")
    rp.add_argument("recording", help="RUN_DIR/recording.mcap of `swarm run --record`")
    rp.add_argument("--matcher", help="none | simple@T | learned (default: the recorded one)")
    rp.add_argument("--no-pgo", action="store_true", help="front end only (the PGO ablation)")
    rp.add_argument("--offline", action="store_true", help="every agent in this process")
    rp.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a field of the recorded scenario, e.g. --set estimator.init=unknown",
    )
    rp.add_argument("--out", help="run directory (default runs/<name>-replay-<time>)")
    rp.add_argument("--force", action="store_true", help="write into a non-empty --out")
    rp.set_defaults(func=cmd_replay)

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
