"""LocalEstimator: which factors reach the pose graph."""

from __future__ import annotations

import numpy as np
import pytest

import estimator.local as local
from estimator.frame import FrameInput, Share
from estimator.local import EstimatorConfig, LocalEstimator
from estimator.matching.simple import SimpleMatcher
from estimator.pgo import (
    DetectionFactors,
    PairRangeFactors,
    PoseGraph,
    RangeFactors,
    ShareFactors,
    SolveResult,
)
from tests.helpers import factors_of


def _spy_graphs(monkeypatch: pytest.MonkeyPatch) -> list[PoseGraph]:
    """The pose graphs every solve gets, in order (the solve itself runs)."""
    seen: list[PoseGraph] = []
    solve = local.solve

    def spy(graph: PoseGraph, cfg: object = None) -> SolveResult:
        seen.append(graph)
        return solve(graph, cfg)  # type: ignore[arg-type]

    monkeypatch.setattr(local, "solve", spy)
    return seen


def _graph_of_one_frame(monkeypatch: pytest.MonkeyPatch, config: EstimatorConfig) -> PoseGraph:
    seen = _spy_graphs(monkeypatch)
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
    assert [type(b) for b in g.factors] == [DetectionFactors, RangeFactors, ShareFactors]
    assert [b.size for b in g.factors[1:]] == [2, 2]  # own ranges and shares stay


def test_pair_ranges_when_enabled(monkeypatch: pytest.MonkeyPatch) -> None:
    cfg = EstimatorConfig(n_drones=3, self_id=0, use_pair_ranges=True)
    g = _graph_of_one_frame(monkeypatch, cfg)
    assert isinstance(g.factors[-1], PairRangeFactors)  # the last rows, before ego's
    (pairs,) = factors_of(g, PairRangeFactors)
    # drone 1's ranges to us (-1) and to drone 2 (variable 1), drone 1 being variable 0
    assert sorted(zip(pairs.src.tolist(), pairs.dst.tolist(), strict=True)) == [(0, -1), (0, 1)]
    np.testing.assert_allclose(np.sort(pairs.d), [3.0, 5.0])


def _two_neighbours(joint: bool) -> LocalEstimator:
    n = 3
    T = np.tile(np.eye(4), (n, 1, 1))
    T[1, :3, 3], T[2, :3, 3] = [3.0, 0.0, 0.0], [0.0, 4.0, 0.0]
    cfg = EstimatorConfig(n_drones=n, self_id=0, joint_prior=joint, use_ranges=False)
    return LocalEstimator(cfg, SimpleMatcher(0.99), T, np.full(n, 1.0), np.full(n, 1e-4))


def _blind_frame(n: int = 3) -> FrameInput:
    return FrameInput(
        dT_self=np.eye(4),
        dT_others=np.tile(np.eye(4), (n, 1, 1)),
        fresh=np.ones(n, dtype=bool),
        ranges_m=np.full(n, np.nan),
        bearings=np.zeros((0, 3)),
    )


def _relative_var(est: LocalEstimator) -> float:
    """Variance of t_2 - t_1 along x from the joint (or block-diagonal) covariance [m^2]."""
    assert est.cov_joint is not None
    e = np.zeros(12)
    e[3], e[9] = -1.0, 1.0
    return float(e @ est.cov_joint @ e)


def test_the_joint_prior_remembers_what_a_share_said_about_two_neighbours() -> None:
    """Drone 1 sees drone 2 precisely once; neither is seen by us. With the joint prior the
    relative position t_2 - t_1 stays known in the next frames, with the per-neighbour
    blocks it is forgotten at once (its variance is the sum of the two marginals)."""
    share = Share(
        src=1,
        ids=np.array([0, 2]),
        t=np.array([[-3.0, 0.0, 0.0], [-3.0, 4.0, 0.0]]),
        var=np.full(2, 1e-4),
        observed=np.array([False, True]),
    )
    out = {}
    for joint in (True, False):
        est = _two_neighbours(joint)
        est.predict(_blind_frame())
        est.update((share,))
        est.predict(_blind_frame())
        est.update(())
        if joint:
            assert est.cov_joint is not None
            blk = est.cov_joint.reshape(2, 6, 2, 6)[[0, 1], :, [0, 1], :]
            np.testing.assert_allclose(est.cov, blk, atol=1e-12)
            out[joint] = _relative_var(est)
        else:
            assert est.cov_joint is None
            out[joint] = float(est.cov[0, 3, 3] + est.cov[1, 3, 3])
    assert out[True] < 0.2 * out[False]


def _seen_frame(n: int = 3) -> FrameInput:
    """Drone 1 detected straight ahead, ranges to both."""
    inp = _blind_frame(n)
    return FrameInput(
        dT_self=inp.dT_self,
        dT_others=inp.dT_others,
        fresh=inp.fresh,
        ranges_m=np.array([np.nan, 3.0, 4.0]),
        bearings=np.array([[1.0, 0.0, 0.0]]),
    )


@pytest.mark.parametrize("joint", [True, False])
def test_a_frame_without_its_pgo_is_a_kalman_update_of_its_front_end(joint: bool) -> None:
    """update(optimize=False) (the PGO's off-period frames, or an agent behind in
    realtime) fuses the frame's own match and ranges with the prior, to which the
    observer's own noise, left to the ego variable at predict, is added back; with the PGO
    off the match replaces its prior instead."""
    n = 3
    T = np.tile(np.eye(4), (n, 1, 1))
    T[1, :3, 3], T[2, :3, 3] = [3.0, 0.0, 0.0], [0.0, 4.0, 0.0]
    states = {}
    for pgo in (True, False):
        cfg = EstimatorConfig(n_drones=n, self_id=0, joint_prior=joint, pgo_enabled=pgo)
        est = LocalEstimator(cfg, SimpleMatcher(0.99), T, np.full(n, 1.0), np.full(n, 1e-4))
        fe = est.predict(_seen_frame())
        out = est.update((), optimize=False)
        assert est._ego_on == pgo
        assert out.assignment[1] == 0  # the match is kept
        states[pgo] = (fe, est.T.copy(), est.cov.copy())
    fe, T_k, cov_k = states[True]
    extra = local.observer_noise(fe.T_prior, EstimatorConfig(n, 0).noise)
    if joint:
        prior = fe.cov_joint + extra
    else:  # the per-neighbour blocks only
        prior = local.block_diagonal(fe.cov + local.diagonal_blocks(extra))
    m = np.flatnonzero(fe.match.matched)
    r = np.flatnonzero(np.isfinite(fe.ranges_m))
    want_T, want_cov = local.kalman_update(
        fe.T_prior,
        prior,
        DetectionFactors(m, fe.match.position[m], np.maximum(fe.match.variance[m], 1e-4)),
        RangeFactors(r, fe.ranges_m[r], np.full(r.size, 0.15**2)),
    )
    np.testing.assert_allclose(T_k, want_T, atol=1e-12)
    np.testing.assert_allclose(cov_k, local.diagonal_blocks(want_cov), rtol=1e-9, atol=1e-12)
    # fused: below both the match's and the prior's variance, where the match replaced it
    _, T_off, cov_off = states[False]
    var_k, var_off = np.trace(cov_k[0, 3:, 3:]) / 3, np.trace(cov_off[0, 3:, 3:]) / 3
    assert var_k < var_off and var_k < np.trace(fe.cov[0, 3:, 3:]) / 3
    np.testing.assert_allclose(T_off[0, :3, 3], fe.match.position[0], atol=1e-12)


def _four(neighbours: list[int] | None = None) -> LocalEstimator:
    n = 4
    T = np.tile(np.eye(4), (n, 1, 1))
    T[1:, :3, 3] = [[3.0, 0.0, 0.0], [0.0, 4.0, 0.0], [0.0, -5.0, 0.0]]
    cfg = EstimatorConfig(n_drones=n, self_id=0, use_ranges=False)
    return LocalEstimator(
        cfg, SimpleMatcher(0.99), T, np.full(n, 1.0), np.full(n, 1e-4), neighbours
    )


def test_a_neighbourhood_estimates_only_its_members() -> None:
    est = _four([3, 1])
    assert est.others.tolist() == [1, 3]
    assert est.tracked.tolist() == [False, True, False, True]
    assert est.slot(2) is None and est.slot(3) == 1
    np.testing.assert_allclose(est.T[:, :3, 3], [[3.0, 0.0, 0.0], [0.0, -5.0, 0.0]])
    assert est.cov_joint is not None and est.cov_joint.shape == (12, 12)
    with pytest.raises(ValueError, match="other than 0"):
        _four([0, 1])


def test_set_neighbours_keeps_those_that_stay_with_their_correlations() -> None:
    """Drone 1 shares a precise view of drone 2: the joint prior correlates them. When 3
    enters and 1 stays, 1's block and its correlation with 2 are kept; 3 starts from the
    given pose, uncorrelated; when 2 leaves, its rows go."""
    est = _four([1, 2])
    est.predict(_blind_frame(4))
    share = Share(
        src=1, ids=np.array([2]), t=np.array([[-3.0, 4.0, 0.0]]), var=np.full(1, 1e-4),
        observed=np.array([True]),
    )  # fmt: skip
    est.update((share,))
    assert est.cov_joint is not None
    before_12 = est.cov_joint[3:6, 9:12].copy()
    before_1 = est.cov_joint[:6, :6].copy()
    assert np.abs(before_12).max() > 1e-3  # the share correlated 1 and 2
    T_new = np.tile(np.eye(4), (4, 1, 1))
    T_new[3, :3, 3] = [0.0, -6.0, 0.0]
    est.set_neighbours([1, 2, 3], T_new, np.full(4, 2.0), np.full(4, 0.01))
    assert est.others.tolist() == [1, 2, 3]
    np.testing.assert_allclose(est.cov_joint[:6, :6], before_1)
    np.testing.assert_allclose(est.cov_joint[3:6, 9:12], before_12)
    np.testing.assert_allclose(est.cov_joint[12:, 12:], np.diag([0.01] * 3 + [2.0] * 3))
    assert np.all(est.cov_joint[:12, 12:] == 0.0)
    np.testing.assert_allclose(est.T[2, :3, 3], [0.0, -6.0, 0.0])
    est.set_neighbours([1, 3], T_new, np.full(4, 2.0), np.full(4, 0.01))
    assert est.cov_joint.shape == (12, 12) and est.slot(2) is None
    np.testing.assert_allclose(est.cov_joint[:6, :6], before_1)
    np.testing.assert_allclose(est.T[1, :3, 3], [0.0, -6.0, 0.0])
    est.predict(_blind_frame(4))
    with pytest.raises(RuntimeError, match="between predict"):
        est.set_neighbours([1], T_new, np.ones(4), np.ones(4))


def test_shares_about_drones_outside_the_neighbourhood_make_no_factors(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    seen = _spy_graphs(monkeypatch)
    est = _four([1, 3])
    est.predict(_blind_frame(4))
    shares = (
        Share(src=1, ids=np.array([0, 2, 3]),
              t=np.array([[-3.0, 0, 0], [-3.0, 4, 0], [-3.0, -5, 0]]),
              var=np.full(3, 0.01), observed=np.ones(3, dtype=bool)),
        Share(src=2, ids=np.array([1]), t=np.array([[3.0, -4, 0]]), var=np.full(1, 0.01),
              observed=np.ones(1, dtype=bool)),
    )  # fmt: skip
    est.update(shares)
    (sh,) = factors_of(seen[0], ShareFactors)
    # only drone 1's views of us (-1) and of drone 3 (variable 1); 2 is no variable
    assert sorted(zip(sh.src.tolist(), sh.dst.tolist(), strict=True)) == [(0, -1), (0, 1)]
