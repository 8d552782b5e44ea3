"""``swarm import`` and ``swarm uwb-errors``: public multi-robot datasets (docs/datasets.md).

    swarm import {miluv,tiers} SRC --out recording.mcap [--rate-hz HZ] [--seed S]
                 [--odometry own|mocap]
    swarm uwb-errors {miluv,tiers,tiers-csv} SRC [--json FILE]

Bad input (a missing file, a wrong column, an empty file, a clock that runs backwards or
stops) is one line naming the file and what is wrong, and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from swarm_runtime.errors import DatasetError
from swarm_runtime.run.result import ExitCode

CSV_FORMAT = "tiers-csv"  # uwb-errors only: the TIERS repository's processed range CSV


def cmd_import(args: argparse.Namespace) -> int:
    from swarm_runtime.datasets import DatasetFormat, ImportSettings, OdometrySource, import_dataset

    odometry = OdometrySource(args.odometry) if args.odometry else None
    settings = ImportSettings(rate_hz=args.rate_hz, seed=args.seed, odometry=odometry)
    try:
        res = import_dataset(DatasetFormat(args.format), Path(args.src), Path(args.out), settings)
    except DatasetError as err:
        print(f"error: {err}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    sc = res.imported.scenario
    print(f"{res.path}: {sc.name}, {sc.n_drones} robots, {sc.n_frames} frames at {sc.rate_hz:g} Hz")
    print("  kept: " + "; ".join(res.imported.kept))
    print("  synthesized: " + "; ".join(res.imported.synthesized))
    print(f"replay it: swarm replay {res.path} --offline --matcher learned")
    return 0


def cmd_uwb_errors(args: argparse.Namespace) -> int:
    from swarm_runtime.datasets import DatasetFormat, read_flight
    from swarm_runtime.datasets.uwb import csv_errors, flight_errors, report, table

    src = Path(args.src)
    try:
        if args.format == CSV_FORMAT:
            errors, truth = csv_errors(src)
            rep = report(src.name, errors, truth, {})
        else:
            flight = read_flight(DatasetFormat(args.format), src)
            rep = report(flight.name, *flight_errors(flight))
    except DatasetError as err:
        print(f"error: {err}", file=sys.stderr)
        return int(ExitCode.BAD_INPUT)
    print(f"UWB range errors of {rep.dataset} (measured minus true) [m]:")
    print("\n".join(table(rep)))
    if args.json:
        Path(args.json).write_text(json.dumps(rep.to_json(), indent=2) + "\n", encoding="utf-8")
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register import and uwb-errors."""
    formats = ("miluv", "tiers")
    im = sub.add_parser("import", help="a public multi-robot dataset as a recording.mcap")
    im.add_argument(
        "format", choices=formats, help="miluv: an experiment folder; tiers: a ROS 2 bag folder"
    )
    im.add_argument("src", help="the dataset's experiment folder or bag folder")
    im.add_argument("--out", required=True, help="the recording to write (recording.mcap)")
    im.add_argument("--rate-hz", type=float, default=10.0, help="frame rate of the recording")
    im.add_argument("--seed", type=int, default=0, help="seed of the synthesized sensors")
    im.add_argument("--odometry", choices=("own", "mocap"),
                    help="own: the robots' odometry; mocap: the motion capture with PVO noise "
                    "(default: own where the dataset has it)")  # fmt: skip
    im.set_defaults(func=cmd_import)

    ue = sub.add_parser("uwb-errors", help="the real UWB ranges' errors beside the simulator's")
    ue.add_argument("format", choices=(*formats, CSV_FORMAT))
    ue.add_argument("src", help="experiment folder, bag folder, or the processed CSV file")
    ue.add_argument("--json", help="also write the statistics as JSON")
    ue.set_defaults(func=cmd_uwb_errors)
