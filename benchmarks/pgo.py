"""The PGO's cost against the number of factors (issue 7, target 5), its three solvers side by
side (issue "Realtime is the product", item 3), with a plot.

    .venv/bin/python benchmarks/pgo.py            # 4, 8, 12, 16, 24, 32 drones
    .venv/bin/python benchmarks/pgo.py --sizes 4 8 16 32 --repeats 5
    .venv/bin/python benchmarks/pgo.py --quick    # 4 and 8 drones, a few frames (CI)

The swarm of `benchmarks/frame.py` flies with the real agent code in one process; drone 0's
pose graphs are recorded as the agents build them, then each graph is solved again on its
own (single BLAS thread) by each solver, in turn graph by graph (``--repeats`` rounds), so
that a busy machine slows them alike: "preconditioned" (least_squares in whitened
coordinates), "exact" (least_squares' SVD trust region) and "gauss-newton" (dense robust
Gauss-Newton, no scipy.optimize). Printed per drone count: unknowns, factors (priors,
detections, ranges, shares and the ego variable) and residuals; per solver the median solve
time, the evaluations per solve (scipy's nfev, warm steps not counted, as SolveResult.nfev
has them; ``evals``: every residual evaluation, warm steps included), the time per residual
per evaluation; and how far each solution is from the converged minimum (least_squares to
tolerance 1e-12), as the median / largest over the graphs of its largest coordinate
distance in posterior sigmas. The plot (runs/bench/pgo.png) shows the solve times against
the residual count on log-log axes, with a line of slope 1 (cost proportional to the
factors) through the smallest graph.
"""

from __future__ import annotations

from swarm_runtime.process import one_blas_thread

one_blas_thread()  # before numpy is imported (swarm_runtime.process)

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from frame import run  # noqa: E402

import estimator.local as local  # noqa: E402
from estimator.geometry import so3_log  # noqa: E402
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


SOLVERS = ("preconditioned", "exact", "gauss-newton")
CONVERGED: dict[str, Any] = {"solver": "preconditioned", "tol": 1e-12, "max_nfev": 500}


def time_solves(graphs: Recorded, repeats: int) -> dict[str, dict[str, float]]:
    """Per solver: the median solve time [ms] ("ms"), the mean nfev and residual
    evaluations ("nfev", "evals") and the median and largest distance from the converged
    minimum ("dist", "dist_max") [posterior sigmas]."""
    ts: dict[str, list[float]] = {s: [] for s in SOLVERS}
    for _ in range(repeats):
        for g, c in graphs:
            for solver in SOLVERS:  # in turn, so that the machine's load falls on all alike
                cfg = dataclasses.replace(c, solver=solver)
                a = time.perf_counter()
                local.solve(g, cfg)
                ts[solver].append(time.perf_counter() - a)
    seen: dict[str, list[tuple[int, int, float]]] = {s: [] for s in SOLVERS}
    for g, c in graphs:
        ref = local.solve(g, dataclasses.replace(c, **CONVERGED))
        for solver in SOLVERS:
            res, evals = counted_solve(g, dataclasses.replace(c, solver=solver))
            seen[solver].append((res.nfev, evals, distance(res, ref)))
    out = {}
    for solver, rows in seen.items():
        table = np.array(rows, dtype=float)  # (graphs, 3): nfev, evals, distance
        out[solver] = {
            "ms": float(np.median(ts[solver]) * 1e3),
            "nfev": float(table[:, 0].mean()),
            "evals": float(table[:, 1].mean()),
            "dist": float(np.median(table[:, 2])),
            "dist_max": float(table[:, 2].max()),
        }
    return out


def counted_solve(g: PoseGraph, config: PgoConfig) -> tuple[SolveResult, int]:
    """The solution and how many residual evaluations it took (warm steps included)."""
    calls = 0
    residual = Problem.residual

    def counting(self: Problem, x: np.ndarray) -> np.ndarray:
        nonlocal calls
        calls += 1
        return residual(self, x)

    Problem.residual = counting  # type: ignore[method-assign]
    try:
        return local.solve(g, config), calls
    finally:
        Problem.residual = residual  # type: ignore[method-assign]


def distance(res: SolveResult, ref: SolveResult) -> float:
    """The largest coordinate distance of res from ref [ref's posterior sigmas]."""
    assert ref.cov is not None
    sigma = np.sqrt(np.diagonal(ref.cov, axis1=1, axis2=2))
    dphi = so3_log(np.swapaxes(ref.R, 1, 2) @ res.R)
    return float((np.abs(np.concatenate([dphi, res.t - ref.t], axis=1)) / sigma).max())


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
    for solver, marker in zip(SOLVERS, "osd", strict=True):
        ms = np.array([r[f"{solver} ms"] for r in rows])
        ax.loglog(res, ms, marker=marker, label=solver)
        for r, m, d in zip(res, ms, (r["drones"] for r in rows), strict=True):
            ax.annotate(f"{int(d)}", (r, m), textcoords="offset points", xytext=(4, -10))
    ms0 = rows[0]["preconditioned ms"]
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


HEADER = (
    f"{'drones':>6} {'unknowns':>8} {'factors':>7} {'residuals':>9} {'nfev':>5} {'ms':>7} "
    f"{'us/res/eval':>11} {'exact ms':>8} {'exact nfev':>10} {'gn ms':>7} {'gn nfev':>7} "
    f"{'evals':>5} {'sigmas med/max':>14} {'gn sigmas':>11} {'x':>5}"
)
"""nfev, ms, us/res/eval, evals and sigmas: the preconditioned solver's; gn: gauss-newton's
(its nfev counts every evaluation); x: preconditioned ms / gauss-newton ms."""


def row_line(n: int, size: dict[str, float], by: dict[str, dict[str, float]]) -> str:
    pre, ex, gn = by["preconditioned"], by["exact"], by["gauss-newton"]
    per = pre["ms"] * 1e3 / (size["residuals"] * pre["nfev"])
    return (
        f"{n:>6} {size['unknowns']:>8.0f} {size['factors']:>7.0f} {size['residuals']:>9.0f} "
        f"{pre['nfev']:>5.1f} {pre['ms']:>7.2f} {per:>11.2f} {ex['ms']:>8.2f} "
        f"{ex['nfev']:>10.1f} {gn['ms']:>7.2f} {gn['nfev']:>7.1f} {pre['evals']:>5.1f} "
        f"{pre['dist']:>7.3f}/{pre['dist_max']:<6.3f} {gn['dist']:>5.3f}/{gn['dist_max']:<5.3f} "
        f"{pre['ms'] / gn['ms']:>5.2f}"
    )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--sizes", type=int, nargs="*", help="drone counts (default 4 8 12 16 24 32)")
    p.add_argument("--repeats", type=int, default=3, help="timed rounds over the graphs")
    p.add_argument("--plot", default="runs/bench/pgo.png", help="where the plot goes")
    args = p.parse_args()
    tune_allocator()  # as the agents do
    sizes, frames = ((4, 8), 8) if args.quick else ((4, 8, 12, 16, 24, 32), 24)
    if args.sizes:
        sizes = tuple(args.sizes)
    rows: list[dict[str, float]] = []
    print(HEADER)
    for n in sizes:
        graphs = record_graphs(n, frames if n < 24 else max(8, frames // 2))
        per_graph = [sizes_of(g) for g, _ in graphs]
        size = {k: float(np.median([d[k] for d in per_graph])) for k in per_graph[0]}
        by = time_solves(graphs, 1 if args.quick else args.repeats)
        rows.append({"drones": n, **size, **{f"{s} ms": by[s]["ms"] for s in SOLVERS}})
        print(row_line(n, size, by))
    if len(rows) > 1:
        a, b = rows[0], rows[-1]
        for solver in ("preconditioned", "gauss-newton"):
            ms = f"{solver} ms"
            growth = np.log(b[ms] / a[ms]) / np.log(b["residuals"] / a["residuals"])
            print(
                f"log-log slope of solve time against residuals, {a['drones']:.0f} to "
                f"{b['drones']:.0f} drones, {solver}: {growth:.2f} (1 = proportional to the "
                "factors)"
            )
    plot(rows, Path(args.plot))
    print(f"plot: {args.plot}")


if __name__ == "__main__":
    main()
