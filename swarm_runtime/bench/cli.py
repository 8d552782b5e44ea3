"""The ``swarm bench`` subcommand (argument parsing and progress only; the work is in
:func:`swarm_runtime.bench.suite.run_bench`).

Exit status: 0 every run finished, 1 some run failed (the tables and plots are still
written from the others), 2 bad arguments (one line on stderr).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from swarm_runtime.bench.plan import BenchConfig, Suite

DEFAULT_SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"  # the repository's


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``swarm bench`` on the CLI's subparsers."""
    b = sub.add_parser(
        "bench",
        help="run the paper's benchmark suite (methods x scenes x seeds), tables and plots",
        description="Run none / simple@0.9 / simple@0.99 / learned, each without and with "
        "the PGO, on los-5, nlos-5, forest-4/8/12/16 and several seeds (offline lockstep "
        "runs in worker processes), then write tables (Markdown, CSV) and plots into --out. "
        "A rerun skips every run already done. See docs/results.md.",
    )
    b.add_argument("suite", help=f"benchmark suite: {', '.join(s.value for s in Suite)}")
    b.add_argument("--out", help="output folder (default results/<suite>)")
    b.add_argument("--seeds", help="seeds per scene and method (default 3; 1 with --quick)")
    b.add_argument("--jobs", default="2", help="worker processes (default 2)")
    b.add_argument(
        "--quick", action="store_true", help="one seed, 4 s flights, los-5 and forest-8 (CI)"
    )
    b.add_argument(
        "--scenario-dir",
        default=str(DEFAULT_SCENARIO_DIR),
        help="folder with the shipped scenario files (default: the repository's scenarios/)",
    )
    b.add_argument(
        "--count-model",
        help="weights (.npz from `swarm train --drones N`) of a model trained on one drone "
        "count, also run with the PGO on the robot-count scenes (forest-4/8/12/16)",
    )
    b.set_defaults(func=cmd_bench)


def _positive_int(name: str, text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"{name} must be a whole number >= 1, got {text!r}") from None
    if value < 1:
        raise ValueError(f"{name} must be >= 1, got {value}")
    return value


def _fail(message: str) -> int:
    sys.stderr.write(f"swarm bench: error: {message}\n")
    return 2


def _config(args: argparse.Namespace) -> BenchConfig:
    """The bench's settings from the command line; ValueError with one line if bad."""

    suites = [s.value for s in Suite]
    if args.suite not in suites:
        raise ValueError(f"unknown suite {args.suite!r}; choose one of: {', '.join(suites)}")
    seeds = _positive_int("--seeds", args.seeds) if args.seeds else (1 if args.quick else 3)
    jobs = _positive_int("--jobs", args.jobs)
    out = Path(args.out) if args.out else Path("results") / args.suite
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    count_model = Path(args.count_model) if args.count_model else None
    if count_model is not None:
        if not count_model.is_file():
            raise ValueError(f"--count-model {count_model}: no such file (swarm train writes it)")
        from estimator.matching.learned import load_weights

        try:  # before any run: a bad file would otherwise fail every job of that model
            load_weights(count_model)
        except ValueError as exc:
            raise ValueError(
                f"--count-model: {exc}; give the learned-v1.npz that swarm train wrote"
            ) from None
    return BenchConfig(
        out, Path(args.scenario_dir), seeds, bool(args.quick), jobs, Suite(args.suite), count_model
    )


def cmd_bench(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from swarm_runtime.bench.suite import BenchError, run_bench
    from swarm_runtime.errors import ScenarioError

    try:
        config = _config(args)
    except ValueError as exc:
        return _fail(str(exc))
    out = config.out
    console = Console()
    progress = Progress(
        TextColumn(f"[bold]bench {args.suite}[/]"),
        BarColumn(),
        TextColumn("{task.fields[runs]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[last]}"),
        console=console,
    )
    with progress:
        bar = progress.add_task("bench", total=1.0, runs="planning", last="")

        def on_progress(last: str, done: int, planned: int, fraction: float) -> None:
            progress.update(bar, completed=fraction, runs=f"{done}/{planned} tasks", last=last)

        try:
            result = run_bench(config, on_progress)
        except (BenchError, ScenarioError) as exc:
            progress.stop()
            return _fail(str(exc).splitlines()[0])
    console.print(
        f"{result.ran} runs executed, {result.skipped} already done, "
        f"{len(result.failures)} failed, in {result.wall_s:.0f} s"
    )
    for name, err in result.failures:
        console.print(f"  FAILED {name}: {err}")
    console.print(f"tables: {out / 'tables.md'} (+ CSV); plots: {out / 'plots'}")
    return 0 if not result.failures else 1
