"""Robust relative pose-graph solver: Jacobian assembly, convergence, robustness, edges."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimator.geometry import so3_exp, so3_log
from estimator.pgo import (
    DetectionFactors,
    FactorBlock,
    PairRangeFactors,
    PgoConfig,
    PoseGraph,
    RangeFactors,
    ShareFactors,
    solve,
)
from estimator.pgo.linalg import whitening
from estimator.pgo.problem import Problem
from estimator.pgo.robust import masked_huber
from tests.helpers import (
    assert_jacobian_close,
    factors_of,
    numeric_jacobian,
    random_rotations,
    truth_graph,
)

LINEAR = PgoConfig(huber_delta=float("inf"), max_nfev=100)


def _priors_only(p: int, var_t: float = 1.0, var_r: float = 0.1, seed: int = 0) -> PoseGraph:
    rng = np.random.default_rng(seed)
    return PoseGraph(
        random_rotations(rng, p),
        rng.normal(scale=3.0, size=(p, 3)),
        np.full(p, var_t),
        np.full(p, var_r),
    )


def _with_detections(g: PoseGraph, idx: list[int], t: np.ndarray, var: float) -> PoseGraph:
    return g.with_factors(DetectionFactors(np.array(idx), t, np.full(len(idx), var)))


def test_assembled_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    g, _, _ = truth_graph(rng, 4, prior_rot_noise=0.3, prior_pos_noise=0.5, meas_noise=0.2)
    # extra detections and ranges on the same variable, in second blocks of their kinds
    g = g.with_factors(
        DetectionFactors(np.array([2, 2]), rng.normal(size=(2, 3)), np.array([0.5, 2.0])),
        RangeFactors(np.array([1]), np.array([3.0]), np.array([0.3])),
    )
    assert np.any(factors_of(g, ShareFactors)[0].dst == -1)
    prob = Problem(g)
    x = np.concatenate(
        [rng.normal(scale=0.5, size=(4, 3)), g.prior_t + rng.normal(size=(4, 3))], axis=1
    ).ravel()
    J = prob.jacobian(x)
    assert J.shape == (prob.n_res, x.size) == (prob.residual(x).size, 24)
    assert_jacobian_close(J, numeric_jacobian(prob.residual, x))


def test_noiseless_graph_converges_to_truth() -> None:
    rng = np.random.default_rng(1)
    g, R, t = truth_graph(
        rng,
        5,
        prior_rot_noise=0.3,
        prior_pos_noise=1.0,
        prior_var_t=1e4,
        prior_var_r=1e4,
        meas_var=1e-2,
    )
    for config in (PgoConfig(max_nfev=100), LINEAR):
        res = solve(g, config)
        assert res.success
        np.testing.assert_allclose(res.t, t, atol=1e-6)
        rot_err = np.linalg.norm(so3_log(np.swapaxes(R, 1, 2) @ res.R), axis=1)
        assert np.all(rot_err < 1e-6)
        # only the (weak) priors are left unexplained
        assert res.cost < 1e-3


def test_noisy_graph_beats_the_priors() -> None:
    rng = np.random.default_rng(2)
    g, _, t = truth_graph(
        rng, 6, prior_rot_noise=0.2, prior_pos_noise=1.0, meas_noise=0.05, meas_var=0.05**2
    )
    res = solve(g)
    err_prior = np.linalg.norm(g.prior_t - t, axis=1).mean()
    err = np.linalg.norm(res.t - t, axis=1).mean()
    assert err < 0.2 * err_prior
    assert np.all(res.var_t < g.prior_var_t) and np.all(res.var_r < g.prior_var_r)


def test_huber_reduces_an_outlier_effect() -> None:
    truth = np.array([[3.0, 1.0, 0.5]])
    g = PoseGraph(np.eye(3)[None], truth + 0.3, np.array([100.0]), np.array([0.1]))
    z = np.concatenate([np.repeat(truth, 5, axis=0), truth + [[5.0, -3.0, 2.0]]])
    g = _with_detections(g, [0] * 6, z, var=0.01)
    err_linear = np.linalg.norm(solve(g, LINEAR).t[0] - truth[0])
    err_huber = np.linalg.norm(solve(g, PgoConfig(huber_delta=2.0, max_nfev=100)).t[0] - truth[0])
    assert err_linear > 0.5  # the outlier drags the least-squares mean by ~1/6 of 6.2 m
    assert err_huber < 0.1 * err_linear


def test_huber_is_not_applied_to_priors() -> None:
    g, _, _ = truth_graph(np.random.default_rng(4), 3)
    prob = Problem(g)
    assert not prob.robust_mask[: 6 * g.n_vars].any()
    assert prob.robust_mask[6 * g.n_vars :].all()


def test_huber_converges_from_a_far_prior_within_the_default_budget() -> None:
    rng = np.random.default_rng(5)
    g, _, t = truth_graph(
        rng, 6, prior_rot_noise=0.2, prior_pos_noise=1.0, meas_noise=0.05, meas_var=0.05**2
    )
    res = solve(g)  # default config: Huber delta 2, max_nfev 20
    assert res.success
    np.testing.assert_allclose(res.t, solve(g, LINEAR).t, atol=0.05)


def _two_symmetric_detections(offset_sigma: float) -> PoseGraph:
    """One neighbour, weak prior at the origin, detections at +-offset along x (var 1)."""
    g = PoseGraph(np.eye(3)[None], np.zeros((1, 3)), np.array([100.0]), np.array([0.1]))
    z = np.array([[offset_sigma, 0.0, 0.0], [-offset_sigma, 0.0, 0.0]])
    return _with_detections(g, [0, 0], z, var=1.0)


def test_posterior_variance_is_continuous_across_the_huber_threshold() -> None:
    """Residuals just beyond delta are down-weighted (IRLS), not dropped from the covariance."""
    below = solve(_two_symmetric_detections(1.99)).var_t[0]
    above = solve(_two_symmetric_detections(2.01)).var_t[0]
    far = solve(_two_symmetric_detections(20.0)).var_t[0]
    np.testing.assert_allclose(solve(_two_symmetric_detections(1.99)).t, 0.0, atol=1e-9)

    # x-axis information: 1/100 + 2 * w, with w = 1 inside delta and delta / |r| beyond it
    def expected(w: float) -> float:
        return (1.0 / (0.01 + 2.0 * w) + 2.0 / (0.01 + 2.0)) / 3.0

    assert below == pytest.approx(expected(1.0), rel=1e-6)
    assert above == pytest.approx(expected(2.0 / 2.01), rel=1e-6)
    assert far == pytest.approx(expected(2.0 / 20.0), rel=1e-6)
    assert below < above < far


def test_empty_graph() -> None:
    g = PoseGraph(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0))
    assert g.n_vars == 0
    res = solve(g)
    assert res.R.shape == (0, 3, 3) and res.t.shape == (0, 3)
    assert res.var_t.shape == (0,) and res.var_r.shape == (0,)
    assert res.cost == 0.0 and res.success


@pytest.mark.parametrize("config", [PgoConfig(), LINEAR], ids=["huber", "linear"])
def test_priors_only_graph_returns_the_priors(config: PgoConfig) -> None:
    g = _priors_only(4, var_t=0.5, var_r=0.02)
    res = solve(g, config)
    assert res.success and res.cost == pytest.approx(0.0, abs=1e-20)
    np.testing.assert_allclose(res.R, g.prior_R, atol=1e-12)
    np.testing.assert_allclose(res.t, g.prior_t, atol=1e-12)
    np.testing.assert_allclose(res.var_t, 0.5)
    np.testing.assert_allclose(res.var_r, 0.02)
    assert res.R.shape == (4, 3, 3) and res.var_t.shape == (4,)


def test_variance_decreases_when_a_detection_is_added() -> None:
    g = _priors_only(3, var_t=1.0)
    base = solve(g)
    # a detection at the prior (zero residual, so the robust loss is inactive), var 1 m^2
    g1 = _with_detections(g, [1], g.prior_t[1], var=1.0)
    res = solve(g1)
    np.testing.assert_allclose(res.var_t, [1.0, 0.5, 1.0])
    assert res.var_t[1] < base.var_t[1]
    np.testing.assert_allclose(res.var_r, base.var_r)
    # a second, more precise detection shrinks it further
    g2 = _with_detections(g, [1, 1], np.repeat(g.prior_t[1:2], 2, axis=0), var=1.0)
    assert solve(g2).var_t[1] == pytest.approx(1.0 / 3.0)


def test_range_constrains_only_the_radial_direction() -> None:
    g = _priors_only(1, var_t=1.0)
    d = float(np.linalg.norm(g.prior_t[0]))
    g = g.with_factors(RangeFactors(np.array([0]), np.array([d]), np.array([1.0])))
    res = solve(g)
    # information adds 1 along the radial axis only: mean of (0.5, 1, 1)
    assert res.var_t[0] == pytest.approx((0.5 + 1.0 + 1.0) / 3.0)


def test_share_to_reference_drone_moves_the_source() -> None:
    """A share of t_i_k (dst = -1) pins neighbour i's position through R_i."""
    R_i = so3_exp(np.array([0.0, 0.0, 0.5]))
    t_true = np.array([2.0, -1.0, 0.5])
    g = PoseGraph(R_i[None], (t_true + 1.0)[None], np.array([100.0]), np.array([1e-8]))
    z = (R_i.T @ (0.0 - t_true))[None]
    g = g.with_factors(ShareFactors(np.array([0]), np.array([-1]), z, np.array([1e-4])))
    res = solve(g, LINEAR)
    np.testing.assert_allclose(res.t[0], t_true, atol=1e-4)


@pytest.mark.parametrize("solver", ["preconditioned", "exact", "gauss-newton"])
def test_max_nfev_is_respected(solver: str) -> None:
    """least_squares' nfev leaves the warm steps out; gauss-newton's budget counts them."""
    g, _, _ = truth_graph(np.random.default_rng(3), 4, prior_rot_noise=0.5, prior_pos_noise=2.0)
    cfg = PgoConfig(max_nfev=1, solver=solver)
    budget = cfg.warm_steps + 1 if solver == "gauss-newton" else 1
    assert solve(g, cfg).nfev <= budget


def test_masked_huber_values_and_derivatives() -> None:
    delta = 1.5
    z = np.array([0.25, 1.0, 4.0, 9.0, 0.25, 9.0])
    mask = np.array([True, True, True, True, False, False])
    loss = masked_huber(mask, delta)
    rho = loss(z)
    assert rho.shape == (3, 6)
    r = np.sqrt(z)
    expected = np.where(mask & (r > delta), 2 * delta * r - delta**2, z)
    np.testing.assert_allclose(rho[0], expected)
    h = 1e-6
    np.testing.assert_allclose(rho[1], (loss(z + h)[0] - loss(z - h)[0]) / (2 * h), rtol=1e-6)
    # second derivative deliberately reported as 0 (IRLS weighting, see masked_huber)
    np.testing.assert_array_equal(rho[2], 0.0)
    # with a curvature, that fraction of Huber's exact second derivative beyond delta
    part = masked_huber(mask, delta, curvature=0.9)(z)
    np.testing.assert_array_equal(part[:2], rho[:2])
    d2 = (loss(z + h)[1] - loss(z - h)[1]) / (2 * h)
    np.testing.assert_allclose(part[2], 0.9 * d2, rtol=1e-5, atol=1e-12)
    assert np.all(part[2][~(mask & (r > delta))] == 0.0)
    with pytest.raises(ValueError, match="curvature"):
        masked_huber(mask, delta, curvature=1.0)


@pytest.mark.parametrize("solver", ["preconditioned", "exact"])
def test_huber_curvature_changes_the_path_not_the_minimum_or_the_covariance(
    solver: str,
) -> None:
    g = _rich_graph()  # has an outlier, so some residuals are beyond delta
    tight = {"solver": solver, "tol": 1e-12, "max_nfev": 300}
    irls = solve(g, PgoConfig(huber_curvature=0.0, **tight))
    newton = solve(g, PgoConfig(huber_curvature=0.9, **tight))
    np.testing.assert_allclose(newton.t, irls.t, atol=2e-5)
    assert newton.cost == pytest.approx(irls.cost, rel=1e-9)
    assert newton.cov is not None and irls.cov is not None
    # the posterior takes the IRLS weights whatever the step model
    np.testing.assert_allclose(newton.cov, irls.cov, rtol=1e-4, atol=1e-9)
    with pytest.raises(ValueError, match="huber_curvature"):
        PgoConfig(huber_curvature=-0.1)


def _small_graph(p: int = 3) -> PoseGraph:
    """Priors with one detection, one range and two shares (one of the reference)."""
    return _priors_only(p).with_factors(
        DetectionFactors(np.array([0]), np.zeros((1, 3)), np.ones(1)),
        RangeFactors(np.array([1]), np.ones(1), np.ones(1)),
        ShareFactors(np.array([0, 1]), np.array([1, -1]), np.zeros((2, 3)), np.ones(2)),
    )


def test_valid_graph_builds() -> None:
    g = _small_graph()
    assert g.n_vars == 3 and factors_of(g, ShareFactors)[0].dst.dtype == np.int64
    assert [b.size for b in g.factors] == [1, 1, 2]


def _ones(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros((n, 3)), np.ones(n)


@pytest.mark.parametrize(
    ("block", "match"),
    [
        (DetectionFactors(np.array([3]), *_ones(1)), r"Detection\w+ variable 0 .* \[0, 3\)"),
        (DetectionFactors(np.array([-1]), *_ones(1)), "out of range"),
        (RangeFactors(np.array([7]), np.ones(1), np.ones(1)), "out of range"),
        (ShareFactors(np.array([0, 3]), np.array([1, -1]), *_ones(2)), "variable 0 index out"),
        (ShareFactors(np.array([0, 1]), np.array([1, -2]), *_ones(2)), r"1 .* \[-1, 3\)"),
        (ShareFactors(np.array([0, 1]), np.array([3, -1]), *_ones(2)), "variable 1 index out"),
        (ShareFactors(np.array([0, 1]), np.array([0, -1]), *_ones(2)), "must differ"),
        (PairRangeFactors(np.array([0]), np.array([-2]), np.ones(1), np.ones(1)), "variable 1"),
        (PairRangeFactors(np.array([1]), np.array([1]), np.ones(1), np.ones(1)), "must differ"),
    ],
)
def test_bad_indices_are_rejected(block: FactorBlock, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        _priors_only(3).with_factors(block)


def test_mismatched_sizes_are_rejected() -> None:
    with pytest.raises(ValueError):
        DetectionFactors(np.array([0]), np.zeros((1, 3)), np.ones(2))
    with pytest.raises(ValueError):
        ShareFactors(np.array([0, 1]), np.array([1]), *_ones(2))
    with pytest.raises(ValueError):
        PairRangeFactors(np.array([0, 1]), np.array([1, 0]), np.ones(2), np.ones(3))


def test_robust_loss_needs_a_robust_method() -> None:
    """least_squares' method (gauss-newton has none of its own)."""
    g = _small_graph()
    lsq = PgoConfig(solver="preconditioned")
    with pytest.raises(ValueError, match="trf or dogbox"):
        solve(g, dataclasses.replace(lsq, method="lm"))
    linear = dataclasses.replace(lsq, method="lm", huber_delta=float("inf"))
    assert solve(g, linear).t.shape == (3, 3)
    assert solve(g, dataclasses.replace(lsq, method="dogbox")).t.shape == (3, 3)


def _rich_graph(seed: int = 5, p: int = 5) -> PoseGraph:
    """Every factor type, full priors, the ego variable, pair ranges and one outlier."""
    rng = np.random.default_rng(seed)
    g, _, t = truth_graph(rng, p, prior_rot_noise=0.2, prior_pos_noise=0.8, meas_noise=0.05)
    a = rng.normal(size=(p, 6, 6))
    cov = a @ np.swapaxes(a, 1, 2) * 0.05 + np.eye(6) * 0.2
    src = np.repeat(np.arange(p), p)
    dst = np.tile(np.arange(-1, p - 1), p)
    dst = np.where(dst == src, p - 1, dst)
    t_b = np.where((dst >= 0)[:, None], t[np.maximum(dst, 0)], 0.0)
    d = np.linalg.norm(t_b - t[src], axis=1) + rng.normal(scale=0.05, size=src.size)
    d[3] += 4.0  # an NLOS-like outlier: Huber territory
    return dataclasses.replace(
        g,
        prior_sqrt_info=np.linalg.cholesky(np.linalg.inv(cov)).transpose(0, 2, 1),
        ego_sigma=np.array([0.02] * 3 + [0.1] * 3),
    ).with_factors(PairRangeFactors(src, dst, d, np.full(src.size, 0.05**2)))


@pytest.mark.parametrize("huber", [2.0, float("inf")], ids=["huber", "linear"])
def test_preconditioned_and_exact_solvers_reach_the_same_minimum(huber: float) -> None:
    g = _rich_graph()
    tight = {"huber_delta": huber, "tol": 1e-12, "max_nfev": 300}
    exact = solve(g, PgoConfig(solver="exact", **tight))
    pre = solve(g, PgoConfig(solver="preconditioned", **tight))
    np.testing.assert_allclose(pre.t, exact.t, atol=2e-5)
    np.testing.assert_allclose(pre.R, exact.R, atol=2e-5)
    assert pre.cost == pytest.approx(exact.cost, rel=1e-9)
    assert pre.cov is not None and exact.cov is not None
    np.testing.assert_allclose(pre.cov, exact.cov, rtol=1e-4, atol=1e-9)
    # and the scenario's default tolerance lands near that minimum with fewer evaluations
    fast = solve(g, PgoConfig(huber_delta=huber, tol=1e-3))
    np.testing.assert_allclose(fast.t, exact.t, atol=5e-3)
    assert fast.nfev <= pre.nfev


def test_whitening_makes_the_information_the_identity() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=(40, 12))
    H = a.T @ a
    M = whitening(H)
    np.testing.assert_allclose(M.T @ H @ M, np.eye(12), atol=1e-9)
    assert np.allclose(np.tril(M, -1), 0.0)  # upper triangular: x = x0 + M y is cheap
    singular = np.zeros((3, 3))
    singular[0, 0] = 1.0
    Ms = whitening(singular)  # a ridge, or the identity: never an exception
    assert np.all(np.isfinite(Ms)) and Ms.shape == (3, 3)


def test_unknown_solver_is_rejected() -> None:
    with pytest.raises(ValueError, match="solver"):
        PgoConfig(solver="cholesky")


def test_whitened_varying_rows_equal_the_dense_jacobian_times_m() -> None:
    g = _rich_graph()
    prob = Problem(g)
    rng = np.random.default_rng(2)
    x = rng.normal(scale=0.3, size=prob.n_x)
    M = np.triu(rng.normal(size=(prob.n_x, prob.n_x)))
    dense = prob.jacobian(x)
    out = np.empty((prob.varying.stop - prob.varying.start, prob.n_x))
    prob.varying_times(x, prob.gather(M), out)
    np.testing.assert_allclose(out, dense[prob.varying] @ M, rtol=0, atol=1e-12)
    rows = np.arange(prob.n_res)[prob.varying]
    fixed = np.delete(dense, rows, axis=0)
    np.testing.assert_array_equal(fixed, np.delete(prob.J_prior, rows, axis=0))


def test_a_block_diagonal_joint_prior_is_the_per_variable_prior() -> None:
    g = _rich_graph()
    assert g.prior_sqrt_info is not None
    W = g.prior_sqrt_info
    cov = np.linalg.inv(np.swapaxes(W, 1, 2) @ W)
    p = g.n_vars
    blk = 6 * np.arange(p)[:, None] + np.arange(6)
    C = np.zeros((6 * p, 6 * p))
    C[blk[:, :, None], blk[:, None, :]] = cov
    joint = dataclasses.replace(g, prior_sqrt_info=None, prior_cov_joint=C)
    tight = PgoConfig(tol=1e-12, max_nfev=300)
    a, b = solve(g, tight), solve(joint, tight)
    np.testing.assert_allclose(b.t, a.t, atol=2e-6)
    assert b.cost == pytest.approx(a.cost, rel=1e-9)
    assert a.cov is not None and b.cov is not None and b.cov_joint is not None
    np.testing.assert_allclose(b.cov, a.cov, rtol=1e-6, atol=1e-12)
    # the joint posterior: its blocks are the marginals, symmetric, positive definite
    np.testing.assert_allclose(b.cov_joint[blk[:, :, None], blk[:, None, :]], b.cov, atol=1e-12)
    np.testing.assert_allclose(b.cov_joint, b.cov_joint.T, atol=1e-12)
    assert np.linalg.eigvalsh(b.cov_joint).min() > 0
    assert a.cov_joint is None


def test_a_correlated_joint_prior_changes_the_solution_and_both_solvers_agree() -> None:
    g = _rich_graph()
    p = g.n_vars
    a = np.random.default_rng(8).normal(size=(6 * p, 6 * p))
    C = a @ a.T * 0.02 + np.eye(6 * p) * 0.1
    joint = dataclasses.replace(g, prior_sqrt_info=None, prior_cov_joint=C)
    tight = {"tol": 1e-12, "max_nfev": 300}
    exact = solve(joint, PgoConfig(solver="exact", **tight))
    pre = solve(joint, PgoConfig(**tight))
    np.testing.assert_allclose(pre.t, exact.t, atol=2e-5)
    assert pre.cov_joint is not None and exact.cov_joint is not None
    np.testing.assert_allclose(pre.cov_joint, exact.cov_joint, rtol=1e-4, atol=1e-9)
    assert np.abs(pre.t - solve(g, PgoConfig(**tight)).t).max() > 1e-3


@pytest.mark.parametrize("huber", [2.0, float("inf")], ids=["huber", "linear"])
def test_warm_steps_change_the_start_not_the_minimum_or_the_covariance(huber: float) -> None:
    g = _rich_graph()
    tight = {"huber_delta": huber, "tol": 1e-12, "max_nfev": 300}
    ref = solve(g, PgoConfig(warm_steps=0, **tight))
    for steps in (1, 3, 6):
        warm = solve(g, PgoConfig(warm_steps=steps, **tight))
        np.testing.assert_allclose(warm.t, ref.t, atol=2e-5)
        assert warm.cost == pytest.approx(ref.cost, rel=1e-9)
        assert warm.cov is not None and ref.cov is not None
        np.testing.assert_allclose(warm.cov, ref.cov, rtol=1e-4, atol=1e-9)
    # at the default tolerance: no more scipy evaluations than one warm step, as close
    one = solve(g, PgoConfig(huber_delta=huber, tol=1e-3, warm_steps=1))
    three = solve(g, PgoConfig(huber_delta=huber, tol=1e-3, warm_steps=3))
    assert three.nfev <= one.nfev
    assert np.abs(three.t - ref.t).max() <= max(np.abs(one.t - ref.t).max(), 1e-4)
    with pytest.raises(ValueError, match="warm_steps"):
        PgoConfig(warm_steps=-1)
