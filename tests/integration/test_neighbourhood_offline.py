"""A flight whose neighbourhoods change (swarm-pass-16: the lattice breathes, pairs leave
UWB and radio range and come back), offline."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
pytestmark = [pytest.mark.slow]
K = 6


def test_neighbourhoods_change_during_a_flight_and_stay_bounded(tmp_path: Path) -> None:
    out = tmp_path / "pass"
    cmd = [sys.executable, "-m", "swarm_runtime.cli", "run", "scenarios/swarm-pass-16.yaml"]
    cmd += ["--offline", "--out", str(out), "--set", f"estimator.max_neighbours={K}"]
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stderr + res.stdout
    m = json.loads((out / "metrics.json").read_text())
    agents = m["reliability"]["per_agent"]
    assert all(a["failures"] == 0 for a in agents.values())
    assert sum(a["regrouped"] > 0 for a in agents.values()) >= 4, agents
    with (out / "estimates.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    per_frame = Counter((r["frame"], r["observer"]) for r in rows)
    assert max(per_frame.values()) <= K
    assert len(per_frame) == 16 * m["frames"]  # every agent reported every frame
    frames: dict[tuple[str, str], list[int]] = {}
    for r in rows:
        frames.setdefault((r["observer"], r["target"]), []).append(int(r["frame"]))
    gaps = [p for p, fs in frames.items() if max(fs) - min(fs) + 1 > len(fs)]
    assert gaps, "no pair left a neighbourhood and came back"
