"""An agent's start-up: wall time from process start to ready, and its peak RSS (target 3).

    .venv/bin/python benchmarks/startup.py            # 10 starts per matcher
    .venv/bin/python benchmarks/startup.py --quick    # 2 starts, learned only (CI)
    .venv/bin/python benchmarks/startup.py --baseline # also the former start, interleaved

Each start is a fresh interpreter that does what `python -m agents` does before its first
frame: import the agent, load a scenario (forest-16 with the matcher, the learned weights
loaded), open a Zenoh peer session on a free loopback port, build the agent, start the
solver import in the background and declare the agent's subscribers and token
(`agents.agent.join`, what `run_agent` does). It then prints a line; the parent times
the interval from its spawn to that line (ready). The child also reports when the
background solver import finished (solver, from the same start), its peak RSS when ready
and its peak RSS once one 16-drone PGO solve has run (the whole agent loaded).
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
t0 = float(sys.argv[1])
for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(v, "1")
eager = sys.argv[5] == "eager"
if eager:  # the former start: scipy's solver and spatial modules on the main path
    import scipy.spatial
    import estimator.pgo.solver
from agents.agent import Agent, join
from swarm_runtime.scenario import load_scenario
from swarm_runtime.transport import Bus, SessionConfig, open_session

def hwm():
    for line in open("/proc/self/status"):
        if line.startswith("VmHWM"):
            return int(line.split()[1]) / 1024.0

sc = load_scenario(sys.argv[2], ["matcher=" + sys.argv[3]])
with open_session(SessionConfig(mode="peer", listen=("tcp/127.0.0.1:" + sys.argv[4],))) as zs:
    bus = Bus(zs)
    if eager:
        agent = Agent(sc, 0, bus, "startup")
        agent.declare()
    else:
        agent = join(sc, 0, bus, "startup")
    ready = time.time() - t0
    rss_ready = hwm()
    print("READY", flush=True)
    import threading
    for t in threading.enumerate():
        if t.name == "solver-import":
            t.join()
    solver = time.time() - t0
    import numpy as np
    from estimator.pgo import PoseGraph, solve
    p = sc.n_drones - 1
    g = PoseGraph.from_priors(np.tile(np.eye(3), (p, 1, 1)), np.ones((p, 3)),
                              np.ones(p), np.ones(p))
    solve(g)
    bus.close()
print(json.dumps({"ready": ready, "solver": solver, "rss_ready": rss_ready, "rss": hwm()}))
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_once(matcher: str, scenario: Path, eager: bool = False) -> dict[str, float]:
    """One fresh agent start; the child's figures plus ``spawn_to_ready`` [s].

    eager: import the solver (scipy.optimize) and scipy.spatial before the agent, on the
    main path, as agents did before the background import (the baseline).
    """
    t0 = time.time()
    mode = "eager" if eager else "lazy"
    proc = subprocess.Popen(
        [sys.executable, "-c", CHILD, repr(t0), str(scenario), matcher, str(free_port()), mode],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    try:
        first = proc.stdout.readline()
        spawn_to_ready = time.time() - t0
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    if not first.startswith("READY") or proc.returncode != 0:
        raise RuntimeError(f"agent start failed (exit {proc.returncode}): {first}{rest}")
    out: dict[str, float] = json.loads(rest.strip().splitlines()[-1])
    out["spawn_to_ready"] = spawn_to_ready
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--starts", type=int, default=10)
    p.add_argument("--scenario", default=str(ROOT / "scenarios" / "forest-16.yaml"))
    p.add_argument(
        "--baseline",
        action="store_true",
        help="also start agents the former way (scipy imported before ready), interleaved",
    )
    args = p.parse_args()
    starts, matchers = (
        (2, ("learned",)) if args.quick else (args.starts, ("learned", "simple@0.99"))
    )
    modes = (False, True) if args.baseline else (False,)
    head = ("matcher", "starts", "ready_s", "solver_s", "rss_ready", "rss_MiB")
    print(" ".join(f"{h:>{w}}" for h, w in zip(head, (22, 6, 8, 8, 9, 8), strict=True)))
    for m in matchers:
        runs: dict[bool, list[dict[str, float]]] = {e: [] for e in modes}
        for _ in range(starts):  # interleaved, so both modes see the same machine
            for e in modes:
                runs[e].append(start_once(m, Path(args.scenario), e))
        for e in modes:

            def med(key: str, rs: list[dict[str, float]] = runs[e]) -> float:
                return float(np.median([r[key] for r in rs]))

            name = m + (" (former)" if e else "")
            print(
                f"{name:>22} {starts:>6} {med('spawn_to_ready'):>8.3f} {med('solver'):>8.3f} "
                f"{med('rss_ready'):>9.1f} {med('rss'):>8.1f}"
            )
    print(f"load average: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
