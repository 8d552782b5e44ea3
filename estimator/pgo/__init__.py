"""Relative pose-graph optimization: factors and the robust solver.

``solve`` lives in :mod:`estimator.pgo.solver`, which imports scipy.optimize; it is loaded
when first asked for, so that the graph types import without scipy.
"""

from typing import Any

from estimator.pgo.graph import PgoConfig, PoseGraph, SolveResult

__all__ = ["PgoConfig", "PoseGraph", "SolveResult", "solve"]


def __getattr__(name: str) -> Any:
    if name == "solve":
        from estimator.pgo.solver import solve

        globals()["solve"] = solve
        return solve
    raise AttributeError(f"module 'estimator.pgo' has no attribute {name!r}")
