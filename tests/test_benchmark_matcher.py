"""benchmarks/matcher.py stays runnable: its --quick form runs in CI (no timing asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_matcher_benchmark_quick_times_and_calibrates() -> None:
    res = subprocess.run(
        [sys.executable, "benchmarks/matcher.py", "--quick"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert res.returncode == 0, res.stderr
    rows = {x.split()[0]: x.split()[1:] for x in res.stdout.splitlines() if x.split()}
    for name in ("learned-numpy", "learned-torch", "simple@0.99"):
        assert float(rows[name][0]) > 0
    cal = rows["los-5"]
    assert int(cal[0]) > 50 and 0 < int(cal[1]) <= int(cal[0])
    assert float(cal[2]) > 0 and -1.0 <= float(cal[5]) <= 1.0
