"""The cold start's figures of docs/results.md, "Cold start" (issue 21): forest-8 and los-5,
learned matcher, started from the plan, from the coarse plan (2 m per axis, 45 deg of yaw
off) and from nothing (``estimator.init=unknown``), in lockstep and in realtime mode.

    .venv/bin/python benchmarks/coldstart.py --out runs/coldstart
    .venv/bin/python benchmarks/coldstart.py --out runs/coldstart --modes realtime
    .venv/bin/python benchmarks/coldstart.py --out runs/coldstart --tables-only

Each run is ``swarm run scenarios/SCENE.yaml --matcher learned --set estimator.init=INIT
--set mode=MODE --out OUT/SCENE-INIT-MODE`` (printed as it starts). The table: RPE over
the whole flight and over the frames after 5 s (the issue's bar for ``unknown``: at most
1.2 x plan; for ``coarse``: at most 1.1 x plan), and when the last agent had every
neighbour localized (frames.csv ``initializing``; issue: within 5 s).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

SCENES = ("forest-8", "los-5")
INITS = ("plan", "coarse", "unknown")
LATE_S = 5.0  # [s] the RPE after the cold start


def _swarm() -> list[str]:
    exe = Path(sys.executable).with_name("swarm")
    return [str(exe)] if exe.is_file() else [shutil.which("swarm") or "swarm"]


def run(scene: str, init: str, mode: str, out: Path) -> None:
    d = out / f"{scene}-{init}-{mode}"
    cmd = [
        *_swarm(),
        "run",
        f"scenarios/{scene}.yaml",
        "--matcher",
        "learned",
        "--set",
        f"estimator.init={init}",
        "--set",
        f"mode={mode}",
        "--out",
        str(d),
    ]
    print("$ " + " ".join(cmd), flush=True)
    with Path(f"{d}.log").open("w") as f:
        subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, check=True)


def rpe(d: Path, after_s: float = 0.0) -> float:
    """RPE RMSE [m] over estimates.csv's rows at time_s >= after_s."""
    e = [
        sum((float(r["est_" + a]) - float(r["true_" + a])) ** 2 for a in "xyz")
        for r in csv.DictReader((d / "estimates.csv").open())
        if float(r["time_s"]) >= after_s
    ]
    return math.sqrt(sum(e) / len(e))


def localized_s(d: Path) -> float | None:
    """When the last agent had every neighbour localized [s of flight] (the first frame
    from which its ``initializing`` stays 0); None if some agent never did."""
    rate = json.loads((d / "run.json").read_text())["rate_hz"]
    last: dict[int, int] = {}
    frames: dict[int, int] = {}
    for r in csv.DictReader((d / "frames.csv").open()):
        a, f = int(r["agent"]), int(r["frame"])
        frames[a] = max(frames.get(a, 0), f)
        if int(r["initializing"]) > 0:
            last[a] = max(last.get(a, -1), f)
    done = [last.get(a, -1) + 1 for a in frames]
    if any(f > frames[a] for a, f in zip(frames, done, strict=True)):
        return None
    return max(done) / rate


def tables(out: Path, modes: list[str]) -> str:
    lines = [
        "| scene | mode | init | RPE [m] | RPE after 5 s [m] | / plan (all) | / plan (after 5 s) "
        "| every neighbour localized at | F1 |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for scene in SCENES:
        for mode in modes:
            base = out / f"{scene}-plan-{mode}"
            if not (base / "metrics.json").is_file():
                continue
            p_all, p_late = rpe(base), rpe(base, LATE_S)
            for init in INITS:
                d = out / f"{scene}-{init}-{mode}"
                if not (d / "metrics.json").is_file():
                    continue
                m = json.loads((d / "metrics.json").read_text())
                a, late, loc = rpe(d), rpe(d, LATE_S), localized_s(d)
                f1 = (m.get("match") or {}).get("f1", float("nan"))
                when = "never" if loc is None else f"{loc:.1f} s"
                lines.append(
                    f"| {scene} | {mode} | {init} | {a:.3f} | {late:.3f} | {a / p_all:.2f} "
                    f"| {late / p_late:.2f} | {when} | {f1:.3f} |"
                )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--modes", nargs="+", default=["lockstep", "realtime"])
    ap.add_argument("--inits", nargs="+", default=list(INITS))
    ap.add_argument("--tables-only", action="store_true")
    a = ap.parse_args()
    if not a.tables_only:
        a.out.mkdir(parents=True, exist_ok=True)
        for mode in a.modes:
            for scene in SCENES:
                for init in a.inits:
                    run(scene, init, mode, a.out)
    text = tables(a.out, a.modes)
    print(text)
    (a.out / "tables.md").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
