"""The PGO's cost against the number of factors (issue 7, target 5), with a plot.

    .venv/bin/python benchmarks/pgo.py            # 4, 8, 12, 16, 24, 32 drones
    .venv/bin/python benchmarks/pgo.py --quick    # 4 and 8 drones, a few frames (CI)

The swarm of `benchmarks/frame.py` flies with the real agent code in one process; drone 0's
pose graphs are recorded as the agents build them, then each graph is solved again on its
own (single BLAS thread) with the default solver and with ``--solver`` exact for
comparison. Printed per drone count: unknowns, factors (priors, detections, ranges,
shares and the ego variable) and residuals, evaluations per solve, the median solve time,
and the time per residual per evaluation. The plot (runs/bench/pgo.png) shows the solve
time against the residual count on log-log axes, with a line of slope 1 (cost
proportional to the factors) through the smallest graph.
"""

from __future__ import annotations

from swarm_runtime.process import one_blas_thread

one_blas_thread()  # before numpy is imported (swarm_runtime.process)

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from frame import run  # noqa: E402

import estimator.local as local  # noqa: E402
from estimator.pgo import PgoConfig, PoseGraph, SolveResult  # noqa: E402
from estimator.pgo.problem import Problem  # noqa: E402
from swarm_runtime.process import tune_allocator  # noqa: E402

Recorded = list[tuple[PoseGraph, PgoConfig]]


def record_graphs(n: int, frames: int) -> Recorded:
    """Drone 0's pose graphs of one `benchmarks/frame.py` flight, first two skipped."""
    seen: Recorded = []
    solve = local.solve

    def spy(graph: PoseGraph, config: PgoConfig | None = None) -> SolveResult:
        seen.append((graph, config or PgoConfig()))
        return solve(graph, config)

    local.solve = spy  # type: ignore[assignment]
    try:
        run(n, frames, "learned")
    finally:
        local.solve = solve
    return seen[0::n][2:]  # drone 0 solves first in each frame


def time_solves(graphs: Recorded, solver: str) -> tuple[float, float]:
    """Median solve time [ms] and mean evaluations of the graphs with ``solver``."""
    ts, nfev = [], []
    for g, c in graphs:
        cfg = dataclasses.replace(c, solver=solver)
        a = time.perf_counter()
        res = local.solve(g, cfg)
        ts.append(time.perf_counter() - a)
        nfev.append(res.nfev)
    return float(np.median(ts) * 1e3), float(np.mean(nfev))


def sizes_of(g: PoseGraph) -> dict[str, int]:
    prob = Problem(g)
    factors = g.n_vars + sum(b.size for b in g.factors) + (1 if g.ego_sigma is not None else 0)
    return {"unknowns": prob.n_x, "factors": factors, "residuals": prob.n_res}


def plot(rows: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.2))
    res = np.array([r["residuals"] for r in rows])
    for key, label, marker in (("ms", "whitened (default)", "o"), ("ms_exact", "exact", "s")):
        ms = np.array([r[key] for r in rows])
        ax.loglog(res, ms, marker=marker, label=label)
        for r, m, d in zip(res, ms, (r["drones"] for r in rows), strict=True):
            ax.annotate(f"{int(d)}", (r, m), textcoords="offset points", xytext=(4, -10))
    ms0 = rows[0]["ms"]
    ax.loglog(res, ms0 * res / res[0], "k--", lw=1, label="slope 1 (cost ~ factors)")
    ax.set_xlabel("residuals in drone 0's graph (labels: drones)")
    ax.set_ylabel("solve time, median [ms]")
    ax.set_title("PGO cost against graph size (one thread)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--sizes", type=int, nargs="*", help="drone counts (default 4 8 12 16 24 32)")
    p.add_argument("--plot", default="runs/bench/pgo.png", help="where the plot goes")
    args = p.parse_args()
    tune_allocator()  # as the agents do
    sizes, frames = ((4, 8), 8) if args.quick else ((4, 8, 12, 16, 24, 32), 24)
    if args.sizes:
        sizes = tuple(args.sizes)
    rows: list[dict[str, float]] = []
    print(
        f"{'drones':>6} {'unknowns':>8} {'factors':>7} {'residuals':>9} {'nfev':>5} "
        f"{'ms':>7} {'us/res/eval':>11} {'exact ms':>8} {'exact nfev':>10}"
    )
    for n in sizes:
        graphs = record_graphs(n, frames if n < 24 else max(8, frames // 2))
        per_graph = [sizes_of(g) for g, _ in graphs]
        size = {k: float(np.median([d[k] for d in per_graph])) for k in per_graph[0]}
        ms, nfev = time_solves(graphs, "preconditioned")
        ms_x, nfev_x = time_solves(graphs, "exact")
        per = ms * 1e3 / (size["residuals"] * nfev)
        rows.append({"drones": n, **size, "ms": ms, "nfev": nfev, "ms_exact": ms_x})
        print(
            f"{n:>6} {size['unknowns']:>8.0f} {size['factors']:>7.0f} {size['residuals']:>9.0f} "
            f"{nfev:>5.1f} {ms:>7.2f} {per:>11.2f} {ms_x:>8.2f} {nfev_x:>10.1f}"
        )
    if len(rows) > 1:
        a, b = rows[0], rows[-1]
        growth = np.log(b["ms"] / a["ms"]) / np.log(b["residuals"] / a["residuals"])
        print(
            f"log-log slope of solve time against residuals, {a['drones']:.0f} to "
            f"{b['drones']:.0f} drones: {growth:.2f} (1 = proportional to the factors)"
        )
    plot(rows, Path(args.plot))
    print(f"plot: {args.plot}")


if __name__ == "__main__":
    main()
