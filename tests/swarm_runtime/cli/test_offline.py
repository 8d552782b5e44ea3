"""``swarm run --offline`` runs the swarm in one process and never imports Zenoh."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]

CHECK = """
import sys
from swarm_runtime.cli import main
argv = ["run", "scenarios/demo.yaml", "--offline", "--set", "duration_s=0.5"]
code = main([*argv, "--out", sys.argv[1]])
loaded = sorted(m for m in sys.modules if m == "zenoh" or m.startswith("zenoh."))
print("zenoh modules:", loaded)
sys.exit(code if not loaded else 99)
"""


def test_offline_run_imports_no_zenoh(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-c", CHECK, str(tmp_path / "run")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
    assert "zenoh modules: []" in out.stdout
    assert (tmp_path / "run" / "metrics.json").is_file()
