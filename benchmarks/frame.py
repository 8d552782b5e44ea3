"""Per-frame cost of one agent, split by stage, for several swarm sizes.

    .venv/bin/python benchmarks/frame.py            # 4, 8, 16, 32 drones
    .venv/bin/python benchmarks/frame.py --quick    # 4 and 8 drones, a few frames (CI)
    .venv/bin/python benchmarks/frame.py --matcher learned --sizes 16
    .venv/bin/python benchmarks/frame.py --matcher learned --sizes 16 --baseline
        # also the former back-end (exact SVD solver, neighbours' pair ranges), side by side

Every drone runs the real agent code in one process (agents.lockstep, the offline
driver's message flow); drone 0's stages are timed: prior propagation + matching
(predict), the PGO (update), and its messages through the wire codec (sensors, PVO,
front end and, when due, state: encode + decode). Prints medians and p99 in
milliseconds. Single BLAS thread and glibc's malloc thresholds tuned
(swarm_runtime.process), as in the agent processes; ``--plain-malloc`` leaves malloc as
it is, for a before/after figure.
"""

from __future__ import annotations

from swarm_runtime.process import one_blas_thread

one_blas_thread()  # before numpy is imported (swarm_runtime.process)

import argparse  # noqa: E402
from collections import defaultdict  # noqa: E402

import numpy as np  # noqa: E402

from agents.core import AgentCore  # noqa: E402
from agents.lockstep import LockstepSwarm, through_wire  # noqa: E402
from swarm_runtime.process import tune_allocator  # noqa: E402
from swarm_runtime.scenario import scenario_from_dict  # noqa: E402
from swarm_runtime.world import World  # noqa: E402
from swarm_runtime.world.feed import sensor_messages  # noqa: E402

BASELINE_PGO = {"solver": "exact", "use_pair_ranges": True}  # the back-end before issue 7


def scenario(
    n: int, frames: int, matcher: str = "simple@0.99", pgo: dict[str, object] | None = None
) -> object:
    return scenario_from_dict(
        {
            "name": f"bench-{n}",
            "matcher": matcher,
            "seed": 11,
            "duration_s": frames / 10.0,
            "world": {"area_m": [70, 30, 3], "forest": {"count": 300, "clearance_m": 0.4}},
            "formation": {"drones": n, "radius_m": 3.0 + 0.25 * n, "spin_rad_s": 0.02},
            "sensors": {"camera": {"slots": max(8, n + 4)}},
            "pgo": pgo or {},
        }
    )


def run(
    n: int, frames: int, matcher: str = "simple@0.99", pgo: dict[str, object] | None = None
) -> dict[str, np.ndarray]:
    sc = scenario(n, frames, matcher, pgo)
    cores = [AgentCore(sc, i) for i in range(n)]  # type: ignore[arg-type]
    wire = through_wire(sc.network.encoding)  # type: ignore[attr-defined]
    swarm = LockstepSwarm(cores, "bench", lambda key, msg: (0, wire(key, msg)[1]))
    t: dict[str, list[float]] = defaultdict(list)
    for wf in World(sc).frames():  # type: ignore[arg-type]
        s = swarm.frame(sensor_messages(wf))[0].seconds  # drone 0's
        t["predict"].append(s["share"])
        t["pgo"].append(s["finish"])
        t["codec"].append(s["post"])
    out = {k: np.array(v[2:]) * 1e3 for k, v in t.items()}  # skip the first (cold) frames
    out["total"] = out["predict"] + out["codec"] + out["pgo"]
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--matcher", default="simple@0.99", help="simple@T | learned | none")
    p.add_argument("--sizes", type=int, nargs="*", help="drone counts (default 4 8 16 32)")
    p.add_argument(
        "--baseline",
        action="store_true",
        help="also time the former back-end (exact solver, pair ranges) on the same frames",
    )
    p.add_argument(
        "--plain-malloc",
        action="store_true",
        help="leave glibc's malloc thresholds as they are (agents tune them at start)",
    )
    args = p.parse_args()
    if not args.plain_malloc:
        tune_allocator()
    sizes, frames = ((4, 8), 12) if args.quick else ((4, 8, 16, 32), 40)
    if args.sizes:
        sizes = tuple(args.sizes)
    configs: list[tuple[str, dict[str, object] | None]] = [("default", None)]
    if args.baseline:
        configs.append(("baseline", BASELINE_PGO))
    print(f"{'drones':>6} {'back-end':>9} {'stage':>8} {'median ms':>10} {'p99 ms':>8}")
    for n in sizes:
        for name, pgo in configs:
            res = run(n, frames if n < 32 else max(12, frames // 2), args.matcher, pgo)
            for stage in ("predict", "pgo", "codec", "total"):
                v = res[stage]
                med, p99 = np.median(v), np.percentile(v, 99)
                print(f"{n:>6} {name:>9} {stage:>8} {med:>10.2f} {p99:>8.2f}")


if __name__ == "__main__":
    main()
