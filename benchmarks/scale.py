"""Per-agent cost against swarm size with bounded neighbourhoods (issue "Scale").

    .venv/bin/python benchmarks/scale.py --out runs/scale                 # 4 .. 128, K = 8
    .venv/bin/python benchmarks/scale.py --out runs/scale --k 6 8 12 --sizes 16 64
    .venv/bin/python benchmarks/scale.py --out runs/scale --tables-only   # re-read the runs

Each run is ``swarm run scenarios/swarm-N.yaml --offline --set estimator.max_neighbours=K
--out OUT/swarm-N-kK`` (printed as it starts; N = 4 and 8 are swarm-16 with
``formation.drones`` set, the same lattice spacing in the same forest). Offline lockstep,
so the figures are the agents' own work, not the machine's load: ``comm.mean_rx_bytes_per_s``
(what one agent receives), ``cpu_ms_per_agent_frame.p50`` (its CPU per frame: the steps,
the posts and the receipts, :mod:`agents.lockstep`), the RPE over the pairs each agent
estimates, and the ratios of each against N = 16 at the same K (the issue's bars: at most
1.25 x for bytes and CPU at 64 and 128 drones, 1.3 x for RPE at 64).

Writes OUT/scale.csv, prints the table in Markdown, and plots OUT/scale.png (bytes and CPU
per agent against N, one line per K).
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

SIZES = (4, 8, 16, 32, 64, 128)
REFERENCE_N = 16
COLUMNS = ("n", "k", "rx_bytes_per_s", "cpu_ms_p50", "cpu_ms_p99", "rpe_m", "f1", "wall_s")


def _swarm() -> list[str]:
    exe = Path(sys.executable).with_name("swarm")
    return [str(exe)] if exe.is_file() else [shutil.which("swarm") or "swarm"]


def scene(n: int) -> tuple[str, list[str]]:
    """The scenario file of ``n`` drones and its overrides."""
    if n in (16, 32, 64, 128):
        return f"scenarios/swarm-{n}.yaml", []
    return "scenarios/swarm-16.yaml", [f"formation.drones={n}", f"name=swarm-{n}"]


def run(n: int, k: int, out: Path, extra: list[str]) -> Path:
    path, sets = scene(n)
    d = out / f"swarm-{n}-k{k}"
    cmd = [*_swarm(), "run", path, "--offline", "--force", "--out", str(d)]
    for s in [*sets, f"estimator.max_neighbours={k}", *extra]:
        cmd += ["--set", s]
    print("$ " + " ".join(cmd), flush=True)
    with Path(f"{d}.log").open("w") as f:
        subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, check=True)
    return d


def row(d: Path, n: int, k: int) -> dict[str, float]:
    m = json.loads((d / "metrics.json").read_text())
    info = json.loads((d / "run.json").read_text())
    cpu = m.get("cpu_ms_per_agent_frame") or {}
    return {
        "n": n,
        "k": k,
        "rx_bytes_per_s": m["comm"]["mean_rx_bytes_per_s"],
        "cpu_ms_p50": cpu.get("p50", float("nan")),
        "cpu_ms_p99": cpu.get("p99", float("nan")),
        "rpe_m": m["rpe_rmse_m"],
        "f1": (m.get("match") or {}).get("f1", float("nan")),
        "wall_s": info.get("wall_s", float("nan")),
    }


def table(rows: list[dict[str, float]]) -> str:
    ref = {r["k"]: r for r in rows if r["n"] == REFERENCE_N}
    lines = [
        "| N | K | rx bytes/s per agent | x N=16 | CPU ms per agent-frame p50 (p99) | x N=16 "
        "| RPE m | x N=16 | F1 | wall s |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: (r["k"], r["n"])):
        b = ref.get(r["k"])

        def x(key: str, r: dict[str, float] = r, b: dict[str, float] | None = b) -> str:
            return f"{r[key] / b[key]:.2f}" if b else "-"

        lines.append(
            f"| {r['n']:.0f} | {r['k']:.0f} | {r['rx_bytes_per_s']:.0f} | {x('rx_bytes_per_s')} "
            f"| {r['cpu_ms_p50']:.2f} ({r['cpu_ms_p99']:.1f}) | {x('cpu_ms_p50')} "
            f"| {r['rpe_m']:.3f} | {x('rpe_m')} | {r['f1']:.3f} | {r['wall_s']:.0f} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict[str, float]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for k in sorted({r["k"] for r in rows}):
        rs = sorted((r for r in rows if r["k"] == k), key=lambda r: r["n"])
        ns = [r["n"] for r in rs]
        axes[0].plot(ns, [r["rx_bytes_per_s"] / 1e3 for r in rs], "o-", label=f"K = {k:.0f}")
        axes[1].plot(ns, [r["cpu_ms_p50"] for r in rs], "o-", label=f"K = {k:.0f}")
        axes[2].plot(ns, [r["rpe_m"] for r in rs], "o-", label=f"K = {k:.0f}")
    titles = ("received per agent [kB/s]", "CPU per agent-frame, p50 [ms]", "RPE [m]")
    for ax, title in zip(axes, titles, strict=True):
        ax.set_xscale("log", base=2)
        ax.set_xlabel("drones N")
        ax.set_title(title)
        ax.set_ylim(bottom=0)
        ax.grid(alpha=0.3)
        ax.legend()
    fig.suptitle("swarm-N lattices, offline lockstep, bounded neighbourhoods (benchmarks/scale.py)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/scale"))
    ap.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    ap.add_argument("--k", type=int, nargs="+", default=[8], help="estimator.max_neighbours")
    ap.add_argument("--set", action="append", default=[], help="more overrides for every run")
    ap.add_argument("--tables-only", action="store_true", help="re-read the runs in --out")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for k in args.k:
        for n in args.sizes:
            d = args.out / f"swarm-{n}-k{k}"
            if not args.tables_only:
                run(n, k, args.out, args.set)
            if (d / "metrics.json").is_file():
                rows.append(row(d, n, k))
    with (args.out / "scale.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    print(table(rows))
    if rows:
        plot(rows, args.out / "scale.png")
        print(f"wrote {args.out / 'scale.csv'} and {args.out / 'scale.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
