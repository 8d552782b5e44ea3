"""The agent process module: what it imports before its first frame."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_estimator_builds_without_scipy_and_the_agent_loads_the_solver() -> None:
    code = """
import sys
from agents.agent import load_solver
from agents.core import AgentCore
from swarm_runtime.scenario import load_scenario
scenario = load_scenario("scenarios/forest-8.yaml", ["matcher=learned"])
core = AgentCore(scenario, 0)
assert not [m for m in sys.modules if m.startswith("scipy")], "scipy imported at start"
load_solver(scenario)  # gauss-newton, the default: scipy.linalg, not scipy.optimize
assert "estimator.pgo.solver" in sys.modules and "scipy.linalg" in sys.modules
assert "scipy.optimize" not in sys.modules
load_solver(load_scenario("scenarios/forest-8.yaml", ["pgo.solver=preconditioned"]))
assert "scipy.optimize" in sys.modules
from estimator.pgo import solve
from estimator.pgo.solver import solve as solver_solve
assert solve is solver_solve  # the package's lazy name is the function, not the module
print("ok")
"""
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"
