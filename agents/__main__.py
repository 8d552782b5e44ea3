"""``python -m agents --id 3 --scenario FILE --connect tcp/HOST:PORT --run-id RUN``.

The same thing ``swarm agent`` runs. Exit status: 0 done, 2 bad scenario or arguments,
3 cannot join the network.
"""

from __future__ import annotations

from swarm_runtime.process import one_blas_thread

one_blas_thread()  # before numpy is imported (swarm_runtime.process)

import argparse
import contextlib
import logging
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from swarm_runtime.errors import LaunchError, ScenarioError
from swarm_runtime.scenario import load_scenario


def add_agent_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--id", type=int, required=True, help="this drone's id (0 .. drones-1)")
    p.add_argument("--scenario", required=True, help="scenario YAML (the run's scenario.yaml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--connect", action="append", default=[], help="Zenoh endpoint to connect")
    p.add_argument("--listen", action="append", default=[], help="Zenoh endpoint to listen on")
    p.add_argument("--tls-dir", help="certificates made by `swarm certs` (mutual TLS)")
    p.add_argument("--identity", help="certificate name in --tls-dir (default drone-<id>)")
    p.add_argument("--mode", choices=("client", "peer"), default="client")
    p.add_argument("--run-id", required=True, help="key namespace of the run")
    p.add_argument("--log-level", default="WARNING")
    p.add_argument("--stats-out", help="write the agent's counters and byte totals (JSON) at exit")
    p.add_argument(
        "--cpu",
        type=int,
        help="pin the process (and the threads it starts) to this CPU, one of its allowed ones",
    )
    p.add_argument(
        "--rejoin",
        action="store_true",
        help="start mid-run: initialize from a neighbour's shared state (restart, late join)",
    )


def agent_main(args: argparse.Namespace) -> int:
    from agents.agent import pin_to_cpu, run_agent  # Zenoh: only when an agent runs
    from swarm_runtime.net.transport import SessionConfig

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s agent %(message)s")
    try:
        scenario = load_scenario(args.scenario, args.set)
    except ScenarioError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    if not 0 <= args.id < scenario.n_drones:
        print(f"error: --id {args.id} outside 0..{scenario.n_drones - 1}", file=sys.stderr)
        return 2
    options: dict[str, object] = {}
    if args.tls_dir:
        from swarm_runtime.net.security import tls_options

        name = args.identity or f"drone-{args.id}"
        options = tls_options(
            Path(args.tls_dir), name, listen=bool(args.listen), connect=bool(args.connect)
        )
    if args.cpu is not None and not pin_to_cpu(args.cpu):
        print(
            f"warning: --cpu {args.cpu} is not one this process may run on; not pinned",
            file=sys.stderr,
        )
    session = SessionConfig(
        mode=args.mode, listen=tuple(args.listen), connect=tuple(args.connect), options=options
    )
    try:
        stats = Path(args.stats_out) if args.stats_out else None
        with _profiled(args.id):
            run_agent(scenario, args.id, session, args.run_id, args.rejoin, stats)
    except LaunchError as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    return 0


@contextlib.contextmanager
def _profiled(drone: int) -> Iterator[None]:
    """With ``SWARM_PROFILE=DIR`` in the environment: profile the agent's main thread by
    its CPU time (``time.thread_time``: waits cost nothing) into DIR/agent-<id>.prof, for
    ``python -m pstats``. A developer's tool; off otherwise."""
    out = os.environ.get("SWARM_PROFILE")
    if not out:
        yield
        return
    import cProfile

    prof = cProfile.Profile(time.thread_time)
    prof.enable()
    try:
        yield
    finally:
        prof.disable()
        Path(out).mkdir(parents=True, exist_ok=True)
        prof.dump_stats(str(Path(out) / f"agent-{drone}.prof"))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agents", description="one drone agent")
    add_agent_arguments(p)
    return agent_main(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
