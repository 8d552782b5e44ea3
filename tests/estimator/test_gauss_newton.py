"""The "gauss-newton" PGO solver: least_squares' minimum and posterior on recorded graphs.

The graphs are the agents' own, recorded from lockstep flights of 4, 8, 16 and 32 drones
(:mod:`tests.estimator.recorded_graphs`, fixture ``data/pgo_graphs.npz``). The reference
is least_squares run to full convergence (tolerance 1e-12); distances are per coordinate,
in the reference's posterior sigmas (rotations as so3_log of the relative rotation).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np
import pytest

from estimator.geometry import so3_log
from estimator.pgo import PgoConfig, PoseGraph, SolveResult, solve
from estimator.pgo.problem import Problem
from tests.estimator.recorded_graphs import load

GRAPHS = load()
BY_LABEL = {label: (g, c) for label, g, c in GRAPHS}
CONVERGED: dict[str, Any] = {"tol": 1e-12, "max_nfev": 500}
LSQ: dict[str, Any] = {"solver": "preconditioned"}  # least_squares, as the graphs were solved
BAR = 0.05  # the issue's: within 0.05 posterior sigma, covariance sigmas within 5%
# At the agents' tolerance (1e-3) the ftol test stops both solvers short on this graph:
# least_squares 0.59 and gauss-newton 1.03 posterior sigmas from the minimum (the frame's
# prior is far off, 100 of its 1071 rows beyond Huber's delta; docs/performance.md).
SHORT = {"forest-32 f20 d0"}


@functools.cache
def _converged(label: str) -> SolveResult:
    """least_squares to full convergence on the graph ``label``."""
    graph, config = BY_LABEL[label]
    return solve(graph, dataclasses.replace(config, **LSQ, **CONVERGED))


def _sigmas(res: SolveResult) -> np.ndarray:
    """(P, 6) posterior standard deviations [rad x 3, m x 3] of a solution."""
    assert res.cov is not None
    return np.sqrt(np.diagonal(res.cov, axis1=1, axis2=2))


def _distance(a: SolveResult, ref: SolveResult) -> float:
    """The largest |a - ref| over the coordinates in ref's posterior sigmas."""
    dphi = so3_log(np.swapaxes(ref.R, 1, 2) @ a.R)
    return float((np.abs(np.concatenate([dphi, a.t - ref.t], axis=1)) / _sigmas(ref)).max())


def _assert_same_posterior(a: SolveResult, ref: SolveResult, rel: float) -> None:
    """Sigmas within ``rel``; the joint posterior (present exactly when ref has it) within
    ``rel`` sigma_i sigma_j."""
    np.testing.assert_array_less(np.abs(_sigmas(a) / _sigmas(ref) - 1.0), rel)
    assert (a.cov_joint is None) == (ref.cov_joint is None)
    if ref.cov_joint is not None and a.cov_joint is not None:
        s = np.sqrt(np.diagonal(ref.cov_joint))
        np.testing.assert_array_less(np.abs(a.cov_joint - ref.cov_joint), rel * np.outer(s, s))


def _params(short_marked: bool) -> list[object]:
    marks = pytest.mark.xfail(strict=True, reason="tol 1e-3 stops both solvers short")
    return [
        pytest.param(label, id=label, marks=marks if short_marked and label in SHORT else ())
        for label, _, _ in GRAPHS
    ]


def test_the_fixture_covers_4_to_32_drones_at_the_agents_settings() -> None:
    assert sorted({g.n_vars + 1 for _, g, _ in GRAPHS}) == [4, 8, 16, 32]
    assert all(c.tol == 1e-3 and c.huber_curvature == 0.9 for _, _, c in GRAPHS)
    assert all(g.prior_cov_joint is not None and g.ego_sigma is not None for _, g, _ in GRAPHS)
    assert SHORT.issubset(BY_LABEL)


@pytest.mark.parametrize("label", _params(short_marked=False))
def test_run_to_convergence_gauss_newton_reaches_the_least_squares_minimum(label: str) -> None:
    graph, config = BY_LABEL[label]
    ref = _converged(label)
    gn = solve(graph, dataclasses.replace(config, solver="gauss-newton", **CONVERGED))
    assert gn.success
    assert _distance(gn, ref) < 1e-3
    assert gn.cost == pytest.approx(ref.cost, rel=1e-9)
    _assert_same_posterior(gn, ref, 1e-4)


@pytest.mark.parametrize("label", _params(short_marked=True))
def test_at_the_agents_settings_gauss_newton_lands_within_the_bar(label: str) -> None:
    """The issue's bar, at the recorded (agents') settings, against the converged minimum;
    least_squares (preconditioned) meets it too, so the two agree within twice the bar."""
    graph, config = BY_LABEL[label]
    ref = _converged(label)
    gn = solve(graph, dataclasses.replace(config, solver="gauss-newton"))
    default = solve(graph, dataclasses.replace(config, **LSQ))
    assert gn.success and gn.nfev <= config.warm_steps + config.max_nfev
    assert _distance(gn, ref) <= BAR
    _assert_same_posterior(gn, ref, BAR)
    assert _distance(default, ref) <= BAR


@pytest.mark.parametrize("label", sorted(SHORT))
def test_where_the_tolerance_stops_both_short_a_tighter_one_gets_gauss_newton_there(
    label: str,
) -> None:
    graph, config = BY_LABEL[label]
    ref = _converged(label)
    assert _distance(solve(graph, dataclasses.replace(config, **LSQ)), ref) > BAR  # lsq, too
    gn = solve(graph, dataclasses.replace(config, solver="gauss-newton", tol=1e-6))
    assert _distance(gn, ref) <= BAR and gn.nfev <= 12
    _assert_same_posterior(gn, ref, BAR)


GN = PgoConfig(solver="gauss-newton", tol=1e-3)


def test_an_empty_graph_and_a_graph_of_priors() -> None:
    empty = PoseGraph(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    res = solve(empty, GN)
    assert res.t.shape == (0, 3) and res.success and res.cost == 0.0
    rng = np.random.default_rng(0)
    prior_t = rng.normal(size=(3, 3))
    priors = PoseGraph(np.tile(np.eye(3), (3, 1, 1)), prior_t, np.full(3, 0.5), np.full(3, 0.02))
    res = solve(priors, GN)
    assert res.success and res.nfev == 1 and res.cost == 0.0
    np.testing.assert_allclose(res.t, prior_t, atol=1e-12)
    np.testing.assert_allclose(res.var_t, 0.5)
    np.testing.assert_allclose(res.var_r, 0.02)


@pytest.mark.parametrize("huber", [2.0, float("inf")], ids=["huber", "linear"])
def test_without_the_robust_loss_too(huber: float) -> None:
    _, graph, config = GRAPHS[8]  # forest-8
    tight: dict[str, Any] = {"huber_delta": huber, **CONVERGED}
    ref = solve(graph, dataclasses.replace(config, solver="exact", **tight))
    gn = solve(graph, dataclasses.replace(config, solver="gauss-newton", **tight))
    assert _distance(gn, ref) < 1e-3 and gn.cost == pytest.approx(ref.cost, rel=1e-9)
    _assert_same_posterior(gn, ref, 1e-4)


def _failing(monkeypatch: pytest.MonkeyPatch, bad: set[int]) -> None:
    """Make the residual evaluations numbered in ``bad`` (1: the first) non-finite."""
    calls = [0]
    residual = Problem.residual

    def flaky(self: Problem, x: np.ndarray) -> np.ndarray:
        calls[0] += 1
        r = residual(self, x)
        return np.full_like(r, np.nan) if calls[0] in bad else r

    monkeypatch.setattr(Problem, "residual", flaky)


def test_rejected_steps_are_damped_and_the_minimum_is_still_reached(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    label, graph, config = GRAPHS[8]
    ref = _converged(label)
    clean = solve(graph, dataclasses.replace(config, solver="gauss-newton", **CONVERGED))
    _failing(monkeypatch, {2, 3, 4})  # the IRLS step from x0, then two damped ones
    gn = solve(graph, dataclasses.replace(config, solver="gauss-newton", **CONVERGED))
    assert gn.success and gn.nfev >= clean.nfev + 3
    assert _distance(gn, ref) < 1e-3
    _assert_same_posterior(gn, ref, 1e-4)


def test_a_budget_spent_on_rejected_steps_ends_at_the_start(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _, graph, config = GRAPHS[8]
    cfg = dataclasses.replace(config, solver="gauss-newton", warm_steps=1, max_nfev=3)
    _failing(monkeypatch, set(range(2, 100)))
    res = solve(graph, cfg)
    assert not res.success and res.nfev == 4  # warm_steps + max_nfev, the first at x0
    np.testing.assert_allclose(res.t, graph.prior_t, atol=0.0)
    np.testing.assert_allclose(res.R, graph.prior_R, atol=1e-15)
    assert res.cov is not None and np.all(np.isfinite(res.cov))


def test_the_evaluation_budget_holds() -> None:
    for _, graph, config in GRAPHS[::4]:
        for warm, cap in ((0, 1), (1, 2), (3, 3)):
            cfg = dataclasses.replace(config, solver="gauss-newton", warm_steps=warm, max_nfev=cap)
            assert solve(graph, cfg).nfev <= warm + cap
