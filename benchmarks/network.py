"""forest-16's RPE against the emulated network's delay and rate cap, lockstep and realtime.

    .venv/bin/python benchmarks/network.py                      # both modes, every point
    .venv/bin/python benchmarks/network.py --modes lockstep     # offline lockstep only
    .venv/bin/python benchmarks/network.py --out runs/bench/network --plot-only

One `swarm run scenarios/forest-16.yaml --matcher learned` per point: the one-way delay
``faults.delay.mean_ms`` at 0, 20, 50, 100 and 200 ms (no jitter), and the sending agent's
rate cap ``faults.rate_cap.bytes_per_s`` at 1, 2, 4 and 8 kB/s. Lockstep points run
offline (the delivery schedule is deterministic, so the in-process driver gives the
networked figures); realtime points run networked with ``--set mode=realtime``. A run
directory that already holds a metrics.json is reused, so a sweep can be resumed and the
table reprinted. Printed per point: RPE [m], F1, messages delayed and throttled (all
agents), and drone 0's message age at use p50 / p99 [ms]. The plot (OUT/network.png)
shows RPE against delay and against the cap, one line per mode.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "scenarios/forest-16.yaml"
DELAYS_MS = (0, 20, 50, 100, 200)
CAPS_B_S = (1000, 2000, 4000, 8000)


def points() -> list[tuple[str, str, float]]:
    """(name, --set, x) for every point: delay in ms, cap in kB/s."""
    out = [(f"d{d}", f"faults.delay.mean_ms={d}", float(d)) for d in DELAYS_MS]
    out += [(f"c{c}", f"faults.rate_cap.bytes_per_s={c}", c / 1000) for c in CAPS_B_S]
    return out


def run_point(out: Path, mode: str, name: str, setting: str) -> dict[str, Any] | None:
    """The point's metrics.json, running it first if it has none; None if the run failed."""
    d = out / f"{mode}-{name}"
    metrics = d / "metrics.json"
    if not metrics.exists():
        argv = [str(Path(sys.executable).parent / "swarm"), "run", SCENARIO]
        argv += ["--matcher", "learned", "--set", setting, "--out", str(d), "--force"]
        argv += ["--offline"] if mode == "lockstep" else ["--set", "mode=realtime"]
        log = (out / f"{mode}-{name}.log").open("wb")
        subprocess.run(argv, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, check=False)
    if not metrics.exists():
        print(f"{mode} {name}: the run failed, see {out}/{mode}-{name}.log", file=sys.stderr)
        return None
    data: dict[str, Any] = json.loads(metrics.read_text())
    return data


def row(m: dict[str, Any]) -> tuple[float, float, int, int, Any, Any]:
    agents = m["reliability"]["per_agent"]

    def total(key: str) -> int:
        return sum(int(a.get(key) or 0) for a in agents.values())

    a0 = agents["0"]
    return (
        m["rpe_rmse_m"],
        m["match"]["f1"],
        total("delayed"),
        total("throttled"),
        a0.get("age_p50_ms"),
        a0.get("age_p99_ms"),
    )


def plot(table: dict[tuple[str, str], tuple[float, ...]], modes: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_d, ax_c) = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for mode in modes:
        for ax, prefix, xs in ((ax_d, "d", DELAYS_MS), (ax_c, "c", CAPS_B_S)):
            pts = [
                (x / 1000 if prefix == "c" else x, table[(mode, f"{prefix}{x}")][0])
                for x in xs
                if (mode, f"{prefix}{x}") in table
            ]
            if pts:
                ax.plot(*zip(*pts, strict=True), marker="o", label=mode)
    ax_d.set_xlabel("one-way delay [ms]")
    ax_c.set_xlabel("rate cap per sending agent [kB/s]")
    ax_d.set_ylabel("RPE RMSE [m]")
    ax_d.set_yscale("log")
    for ax in (ax_d, ax_c):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    fig.suptitle("forest-16, learned matcher: RPE against the emulated network")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--modes", nargs="*", default=["lockstep", "realtime"])
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "bench" / "network")
    p.add_argument("--plot-only", action="store_true", help="only the runs already there")
    args = p.parse_args()
    bad = set(args.modes) - {"lockstep", "realtime"}
    if bad:
        p.error(f"unknown mode(s) {sorted(bad)}: use lockstep and/or realtime")
    args.out.mkdir(parents=True, exist_ok=True)
    table: dict[tuple[str, str], tuple[float, ...]] = {}
    print("mode      point        RPE m     F1  delayed throttled  age p50/p99 ms")
    for mode in args.modes:
        for name, setting, _ in points():
            have = (args.out / f"{mode}-{name}" / "metrics.json").exists()
            m = run_point(args.out, mode, name, setting) if have or not args.plot_only else None
            if m is None:
                continue
            r = row(m)
            table[(mode, name)] = r[:2]
            print(
                f"{mode:9s} {setting.split('.')[1].split('=')[0]:6s} {name[1:]:>5s} "
                f"{r[0]:8.4f} {r[1]:6.3f} {r[2]:8d} {r[3]:9d}  {r[4]}/{r[5]}"
            )
    if table:
        plot(table, args.modes, args.out / "network.png")
        print(f"plot: {args.out / 'network.png'}")


if __name__ == "__main__":
    main()
