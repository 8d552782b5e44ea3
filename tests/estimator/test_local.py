"""LocalEstimator: which factors reach the pose graph."""

from __future__ import annotations

import numpy as np
import pytest

import estimator.local as local
from estimator.local import EstimatorConfig, FrameInput, LocalEstimator, Share
from estimator.matching.simple import SimpleMatcher
from estimator.pgo import PoseGraph, SolveResult


def _graph_of_one_frame(monkeypatch: pytest.MonkeyPatch, config: EstimatorConfig) -> PoseGraph:
    seen: list[PoseGraph] = []
    solve = local.solve

    def spy(graph: PoseGraph, cfg: object = None) -> SolveResult:
        seen.append(graph)
        return solve(graph, cfg)  # type: ignore[arg-type]

    monkeypatch.setattr(local, "solve", spy)
    n = 3
    T = np.tile(np.eye(4), (n, 1, 1))
    T[1, :3, 3], T[2, :3, 3] = [3.0, 0.0, 0.0], [0.0, 4.0, 0.0]
    est = LocalEstimator(config, SimpleMatcher(0.99), T, np.full(n, 0.01), np.full(n, 1e-4))
    inp = FrameInput(
        dT_self=np.eye(4),
        dT_others=np.tile(np.eye(4), (n, 1, 1)),
        fresh=np.ones(n, dtype=bool),
        ranges_m=np.array([np.nan, 3.0, 4.0]),
        bearings=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    )
    est.predict(inp)
    share = Share(
        src=1,
        ids=np.array([0, 2]),
        t=np.array([[-3.0, 0.0, 0.0], [-3.0, 4.0, 0.0]]),
        var=np.full(2, 0.01),
        observed=np.array([True, True]),
        ranges_m=np.array([3.0, 5.0]),
    )
    est.update((share,))
    assert len(seen) == 1
    return seen[0]


def test_pair_ranges_are_off_by_default(monkeypatch: pytest.MonkeyPatch) -> None:
    g = _graph_of_one_frame(monkeypatch, EstimatorConfig(n_drones=3, self_id=0))
    assert g.pair_src.size == 0
    assert g.range_idx.size == 2 and g.share_src.size == 2  # own ranges and shares stay


def test_pair_ranges_when_enabled(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = EstimatorConfig(n_drones=3, self_id=0, use_pair_ranges=True)
    g = _graph_of_one_frame(monkeypatch, cfg)
    # drone 1's ranges to us (-1) and to drone 2 (variable 1), drone 1 being variable 0
    assert sorted(zip(g.pair_src.tolist(), g.pair_dst.tolist(), strict=True)) == [(0, -1), (0, 1)]
    np.testing.assert_allclose(np.sort(g.pair_m), [3.0, 5.0])
