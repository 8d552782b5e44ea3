"""The figures of docs/results.md, "Real recorded flights" (issue 21): MILUV
cirObstacles_3_random_0 and the TIERS short bag imported, replayed offline with PVO alone,
simple@0.99 and learned, each without and with the PGO, and learned from no take-off plan
(``estimator.init=unknown``); then the tables.

    .venv/bin/python benchmarks/real_flights.py --miluv DATA/cirObstacles_3_random_0 \\
        --tiers DATA/shortbag --tiers-csv DATA/20221011_processed.csv --out runs/real
    .venv/bin/python benchmarks/real_flights.py --out runs/real --tables-only

Every run is an ordinary command (printed as it starts: ``swarm import``, ``swarm replay
RECORDING --offline ...``) into ``OUT/<dataset>-<method>``; ``--tables-only`` reads the
runs' metrics.json and frames.csv again. ``--diagnose`` also imports MILUV with a tenth of
the paper's PVO noise (0.01 m, 0.1 deg per axis per frame), and TIERS with its ranges less
their median error against the motion capture, and replays each with PVO alone and
learned + PGO: checks of what limits the figures, not results.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

RUNS = (  # name, replay arguments, table label
    ("pvo", ["--matcher", "none", "--no-pgo"], "PVO alone"),
    ("simple@0.99-nopgo", ["--matcher", "simple@0.99", "--no-pgo"], "simple@0.99"),
    ("simple@0.99", ["--matcher", "simple@0.99"], "simple@0.99 + PGO"),
    ("learned-nopgo", ["--matcher", "learned", "--no-pgo"], "learned"),
    ("learned", ["--matcher", "learned"], "learned + PGO"),
    (
        "learned-unknown",
        ["--matcher", "learned", "--set", "estimator.init=unknown"],
        "learned + PGO, init unknown",
    ),
)
DATASETS = ("miluv", "tiers")


def _swarm() -> list[str]:
    exe = Path(sys.executable).with_name("swarm")
    return [str(exe)] if exe.is_file() else [shutil.which("swarm") or "swarm"]


def _run(cmd: list[str], log: Path) -> None:
    print("$ " + " ".join(cmd), flush=True)
    with log.open("w") as f:
        subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, check=True)


def run_all(miluv: Path, tiers: Path, tiers_csv: Path | None, out: Path) -> None:
    sw = _swarm()
    for ds, src in (("miluv", miluv), ("tiers", tiers)):
        rec = out / ds / "recording.mcap"
        _run([*sw, "import", ds, str(src), "--out", str(rec)], out / f"{ds}-import.log")
        for name, args, _ in RUNS:
            d = out / f"{ds}-{name}"
            _run([*sw, "replay", str(rec), "--offline", *args, "--out", str(d)], Path(f"{d}.log"))
    _run(
        [*sw, "uwb-errors", "miluv", str(miluv), "--json", str(out / "uwb-miluv.json")],
        out / "uwb-miluv.txt",
    )
    _run(
        [*sw, "uwb-errors", "tiers", str(tiers), "--json", str(out / "uwb-tiers.json")],
        out / "uwb-tiers.txt",
    )
    if tiers_csv is not None:
        _run([*sw, "uwb-errors", "tiers-csv", str(tiers_csv)], out / "uwb-tiers-csv.txt")


def diagnose(miluv: Path, tiers: Path, out: Path) -> None:
    """Checks, not results: MILUV with a tenth of the paper's PVO noise, and TIERS with its
    ranges less their median error against the motion capture; PVO alone and learned +
    PGO on each."""
    from dataclasses import replace

    import numpy as np

    from swarm_runtime.datasets import (
        DatasetFormat,
        ImportSettings,
        read_flight,
        synthesize,
        write_flight,
    )
    from swarm_runtime.datasets.uwb import flight_errors
    from swarm_runtime.scenario import PvoConfig

    low = ImportSettings(pvo=PvoConfig(trans_noise_m=0.01, rot_noise_deg=0.1))
    flight = read_flight(DatasetFormat.MILUV, miluv)
    cases = [("miluv-pvo10", flight, low)]
    flight = read_flight(DatasetFormat.TIERS, tiers)
    bias = float(np.median(flight_errors(flight)[0]))
    print(f"TIERS: ranges less their median error {bias:.3f} m", flush=True)
    unbiased = replace(flight, ranges=replace(flight.ranges, range_m=flight.ranges.range_m - bias))
    cases.append(("tiers-unbiased", unbiased, ImportSettings()))
    for name, f, settings in cases:
        rec = out / name / "recording.mcap"
        print(f"{name}: synthesize and write {rec}", flush=True)
        write_flight(f, synthesize(f, settings), rec)
        for run, args in (("pvo", RUNS[0][1]), ("learned", RUNS[4][1])):
            d = out / f"{name}-{run}"
            _run(
                [*_swarm(), "replay", str(rec), "--offline", *args, "--out", str(d)],
                Path(f"{d}.log"),
            )


def localized_s(run: Path) -> dict[int, float | None]:
    """Per agent: the flight time [s] of its first frame with no neighbour initializing
    (frames.csv ``initializing``), None if never."""
    rate = json.loads((run / "run.json").read_text())["rate_hz"]
    first: dict[int, float | None] = {}
    for r in csv.DictReader((run / "frames.csv").open()):
        a = int(r["agent"])
        first.setdefault(a, None)
        if first[a] is None and int(r["initializing"]) == 0:
            first[a] = int(r["frame"]) / rate
    return first


def tables(out: Path) -> str:
    lines = []
    for ds in DATASETS:
        lines += [f"{ds}:", "| method | RPE [m] | match P | R | F1 |", "|---|---|---|---|---|"]
        for name, _, label in RUNS:
            path = out / f"{ds}-{name}" / "metrics.json"
            if not path.is_file():
                continue
            m = json.loads(path.read_text())
            mt = m.get("match") or {}
            f = " | ".join(
                f"{mt[k]:.3f}" if mt.get(k) is not None else "-"
                for k in ("precision", "recall", "f1")
            )
            lines.append(f"| {label} | {m['rpe_rmse_m']:.3f} | {f} |")
        run = out / f"{ds}-learned-unknown"
        if (run / "frames.csv").is_file():
            loc = localized_s(run)
            lines.append(
                "init unknown: every neighbour localized at "
                + ", ".join(
                    f"agent {a}: {'never' if s is None else f'{s:.1f} s'}" for a, s in loc.items()
                )
            )
        lines.append("")
    for name in (
        "miluv-pvo10-pvo",
        "miluv-pvo10-learned",
        "tiers-unbiased-pvo",
        "tiers-unbiased-learned",
    ):
        path = out / name / "metrics.json"
        if path.is_file():
            m = json.loads(path.read_text())
            lines.append(f"diagnosis {name}: RPE {m['rpe_rmse_m']:.3f} m")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--miluv", type=Path, help="the MILUV experiment folder")
    ap.add_argument("--tiers", type=Path, help="the TIERS bag folder")
    ap.add_argument("--tiers-csv", type=Path, help="TIERS' 20221011_processed.csv (UWB only)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--tables-only", action="store_true")
    ap.add_argument("--diagnose", action="store_true")
    a = ap.parse_args()
    if not a.tables_only:
        if a.miluv is None or a.tiers is None:
            ap.error("--miluv and --tiers are needed unless --tables-only")
        a.out.mkdir(parents=True, exist_ok=True)
        run_all(a.miluv, a.tiers, a.tiers_csv, a.out)
        if a.diagnose:
            diagnose(a.miluv, a.tiers, a.out)
    text = tables(a.out)
    print(text)
    (a.out / "tables.md").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
