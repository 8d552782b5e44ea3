"""Relative pose-graph optimization: factors and the robust solver."""

from estimator.pgo.solve import PgoConfig, PoseGraph, SolveResult, solve

__all__ = ["PgoConfig", "PoseGraph", "SolveResult", "solve"]
