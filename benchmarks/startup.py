"""An agent's start-up: wall time from process start to ready, and its peak RSS (target 3).

    .venv/bin/python benchmarks/startup.py            # 10 starts per matcher
    .venv/bin/python benchmarks/startup.py --quick    # 2 starts, learned only (CI)

Each start is a fresh interpreter that does what `python -m agents` does before its first
frame: import the agent, load a scenario (forest-16 with the matcher; for `learned` the
weights), open a Zenoh peer session on a free loopback port, build the agent, load the
PGO solver (scipy.optimize) and declare the agent's subscribers and liveliness token
(`agents.agent.join`, what `run_agent` does after tuning malloc; from then on the world
may start). It then prints a line; the parent times the interval from its spawn to that
line (ready). The child also reports its peak RSS when ready, and once one 16-drone PGO
solve has run.
Printed: medians over the starts [s, MiB].
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import os, sys, time, json
from swarm_runtime.process import one_blas_thread
one_blas_thread()
from agents.agent import join
from swarm_runtime.process import tune_allocator
from swarm_runtime.scenario import load_scenario
from swarm_runtime.net.transport import Bus, SessionConfig, open_session

def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM"):
            return int(line.split()[1]) / 1024.0

sc = load_scenario(sys.argv[1], ["matcher=" + sys.argv[2]])
tune_allocator()  # as run_agent does
with open_session(SessionConfig(mode="peer", listen=("tcp/127.0.0.1:" + sys.argv[3],))) as zs:
    bus = Bus(zs)
    agent = join(sc, 0, bus, "startup")
    rss_ready = hwm()
    print("READY", flush=True)
    import numpy as np
    from estimator.pgo import PoseGraph, solve
    p = sc.n_drones - 1
    g = PoseGraph(np.tile(np.eye(3), (p, 1, 1)), np.ones((p, 3)), np.ones(p), np.ones(p))
    solve(g)
    bus.close()
print(json.dumps({"rss_ready": rss_ready, "rss": hwm()}))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_once(matcher: str, scenario: Path) -> dict[str, float]:
    """One fresh agent start: ``ready`` [s] from spawn, ``rss_ready`` and ``rss`` [MiB]."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(scenario), matcher, str(free_port())],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    try:
        first = proc.stdout.readline()
        ready = time.perf_counter() - t0
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if not first.startswith("READY") or proc.returncode != 0:
        raise RuntimeError(f"agent start failed (exit {proc.returncode}): {first}{rest}")
    out: dict[str, float] = json.loads(rest.strip().splitlines()[-1])
    out["ready"] = ready
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--starts", type=int, default=10)
    p.add_argument("--scenario", default=str(ROOT / "scenarios" / "forest-16.yaml"))
    args = p.parse_args()
    starts, matchers = (
        (2, ("learned",)) if args.quick else (args.starts, ("learned", "simple@0.99"))
    )
    print(
        f"{'matcher':>12} {'starts':>6} {'ready_s':>8} {'p90_s':>6} {'rss_ready':>9} {'rss_MiB':>8}"
    )
    for m in matchers:
        runs = [start_once(m, Path(args.scenario)) for _ in range(starts)]
        ready = [r["ready"] for r in runs]

        def med(key: str, runs: list[dict[str, float]] = runs) -> float:
            return float(np.median([r[key] for r in runs]))

        print(
            f"{m:>12} {starts:>6} {np.median(ready):>8.3f} {np.percentile(ready, 90):>6.3f} "
            f"{med('rss_ready'):>9.1f} {med('rss'):>8.1f}"
        )
    print(f"load average: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
