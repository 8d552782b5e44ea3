"""``swarm``: a thin command line over the library functions.

    swarm run SCENARIO [--matcher M] [--no-pgo] [--set k=v]... [--out DIR] [--offline] [--record]
    swarm replay RUN_DIR/recording.mcap [--matcher M] [--no-pgo] [--offline] [--out DIR]
    swarm export-tum RUN_DIR [--out DIR]
    swarm validate SCENARIO [--set k=v]...
    swarm agent --id I --scenario FILE --connect tcp/HOST:PORT --run-id RUN
    swarm world SCENARIO --connect tcp/HOST:PORT --run-id RUN
    swarm report RUN_DIR
    swarm feed RECORDING --connect tcp/HOST:PORT --run-id RUN
    swarm record SCENARIO --connect tcp/HOST:PORT --run-id RUN --out DIR
    swarm view RECORDING.mcap | --connect tcp/HOST:PORT --run-id RUN   (docs/view.md)
    swarm bridge ros2 --connect tcp/HOST:PORT --run-id RUN
    swarm router | monitor | certs | train | bench ...

Exit status (swarm_runtime.run.result.ExitCode): 0 every agent finished every frame;
1 the run ended but did not (the reason on one line, and in run.json "outcome"); 2 bad
input (scenario, arguments, run directory, recording, certificates); 3 the network or
the launch failed; 130 interrupted. Errors are one clear message, no traceback.
"""

from __future__ import annotations

from swarm_runtime.process import one_blas_thread

one_blas_thread()  # before numpy is imported (swarm_runtime.process)

import argparse  # noqa: E402
import logging  # noqa: E402
import sys  # noqa: E402

from swarm_runtime.errors import (  # noqa: E402
    LaunchError,
    ReportError,
    ScenarioError,
    SecurityError,
)
from swarm_runtime.run.recording import RecordingError  # noqa: E402
from swarm_runtime.run.result import ExitCode  # noqa: E402


def build_parser() -> argparse.ArgumentParser:
    from swarm_runtime.bench.cli import add_parser as add_bench_command
    from swarm_runtime.cli import nodes, runs, view
    from swarm_runtime.training.cli import add_parser as add_train_command

    p = argparse.ArgumentParser(prog="swarm", description="decentralized swarm localization")
    p.add_argument("--log-level", default="WARNING", help="DEBUG, INFO, WARNING, ERROR")
    sub = p.add_subparsers(dest="command", required=True)
    runs.add_parsers(sub)
    nodes.add_parsers(sub)
    nodes.add_certs_parser(sub)
    view.add_parsers(sub)
    __import__("swarm_runtime.cli.datasets", fromlist=["*"]).add_parsers(sub)  # import, uwb-errors
    add_train_command(sub)
    add_bench_command(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=str(args.log_level).upper(), format="%(levelname)s %(message)s")
    try:
        code: int = args.func(args)
        return code
    except (ScenarioError, ReportError, SecurityError, RecordingError) as err:
        print(f"error: {err}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    except LaunchError as err:
        print(f"error: {err}", file=sys.stderr)
        return int(ExitCode.NETWORK)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return int(ExitCode.INTERRUPTED)
