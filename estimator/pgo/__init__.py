"""Relative pose-graph optimization: the graph, its factor blocks and the robust solver.

``solve`` lives in :mod:`estimator.pgo.solver`, which imports scipy.optimize; it is loaded
when first asked for, so that the graph and factor types import without scipy. A factor
kind is a :class:`FactorBlock` (:mod:`estimator.pgo.block`); the estimator's kinds are in
:mod:`estimator.pgo.factors`.
"""

from typing import Any

from estimator.pgo.block import PHI, POS, FactorBlock, FactorEval, Variables, WhiteningRows
from estimator.pgo.factors import (
    DetectionFactors,
    PairRangeFactors,
    RangeFactors,
    ShareFactors,
)
from estimator.pgo.graph import PgoConfig, PoseGraph, SolveResult

__all__ = [
    "PHI",
    "POS",
    "DetectionFactors",
    "FactorBlock",
    "FactorEval",
    "PairRangeFactors",
    "PgoConfig",
    "PoseGraph",
    "RangeFactors",
    "ShareFactors",
    "SolveResult",
    "Variables",
    "WhiteningRows",
    "solve",
]


def __getattr__(name: str) -> Any:
    if name == "solve":
        from estimator.pgo.solver import solve

        globals()["solve"] = solve
        return solve
    raise AttributeError(f"module 'estimator.pgo' has no attribute {name!r}")
