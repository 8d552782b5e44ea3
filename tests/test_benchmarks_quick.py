"""The benchmarks stay runnable: their --quick forms run in CI (no timing is asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_frame_benchmark_quick_runs_and_prints_every_stage() -> None:
    res = subprocess.run(
        [sys.executable, "benchmarks/frame.py", "--quick"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    lines = [x.split() for x in res.stdout.splitlines()[1:]]
    assert {(int(x[0]), x[1]) for x in lines} == {
        (n, s) for n in (4, 8) for s in ("predict", "pgo", "codec", "total")
    }
    assert all(float(x[2]) > 0 for x in lines)
