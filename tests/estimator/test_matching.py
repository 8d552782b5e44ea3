"""Matcher spec parsing, factory, SimpleMatcher and NullMatcher."""

from __future__ import annotations

import numpy as np
import pytest

from estimator.matching import (
    UNMATCHED_VARIANCE_M2,
    MatcherSpec,
    MatchInput,
    MatchResult,
    NullMatcher,
    SimpleMatcher,
    build_matcher,
    parse_matcher_spec,
    unmatched_result,
)
from estimator.matching.simple import MIN_VARIANCE_M2, cosine_matrix


def _bearing_at(direction: np.ndarray, cos: float) -> np.ndarray:
    """Unit vector at angle arccos(cos) from ``direction`` (3,) [-]."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    perp = np.cross(d, [0.0, 0.0, 1.0])
    if np.linalg.norm(perp) < 1e-6:
        perp = np.cross(d, [0.0, 1.0, 0.0])
    perp /= np.linalg.norm(perp)
    return cos * d + np.sqrt(1.0 - cos * cos) * perp


def _inp(
    prior_t: list[list[float]] | np.ndarray,
    ranges: list[float] | np.ndarray,
    bearings: list[list[float]] | np.ndarray,
) -> MatchInput:
    prior = np.asarray(prior_t, float).reshape(-1, 3)
    return MatchInput(
        prior_t=prior,
        prior_ids=np.arange(prior.shape[0]) + 1,
        ranges_m=np.asarray(ranges, float),
        bearings=np.asarray(bearings, float),
    )


def _assert_well_formed(res: MatchResult, p: int) -> None:
    assert res.assignment.shape == (p,) and res.assignment.dtype == np.int64
    assert res.position.shape == (p, 3)
    assert res.variance.shape == (p,) and res.score.shape == (p,)
    assert res.matched.shape == (p,) and res.matched.dtype == bool


# ---- SimpleMatcher -------------------------------------------------------------------------


def test_picks_the_argmax_cosine() -> None:
    prior = np.array([[5.0, 0.0, 0.0], [0.0, 4.0, 0.0], [0.0, 0.0, -3.0]])
    bearings = np.array(
        [
            _bearing_at(prior[1], 0.995),
            _bearing_at(prior[0], 0.999),
            _bearing_at(prior[0], 0.99),
            _bearing_at(prior[1], 0.9999),
            [-1.0, 0.0, 0.0],
        ]
    )
    res = SimpleMatcher(0.9).match(_inp(prior, [5.0, 4.0, 3.0], bearings))
    _assert_well_formed(res, 3)
    np.testing.assert_array_equal(res.assignment, [1, 3, -1])
    np.testing.assert_allclose(res.score, [0.999, 0.9999, 0.0], atol=1e-9)
    np.testing.assert_array_equal(res.matched, [True, True, False])


def test_cosine_matrix_normalizes_both_sides() -> None:
    cos = cosine_matrix(np.array([[2.0, 0, 0], [0, 0, 3.0]]), np.array([[0.5, 0.5, 0], [0, 0, 9]]))
    np.testing.assert_allclose(cos, [[np.sqrt(0.5), 0.0], [0.0, 1.0]])


def test_position_is_range_times_unit_bearing() -> None:
    b = np.array([[3.0, 4.0, 0.0]])  # not unit: the matcher normalizes it
    res = SimpleMatcher(0.5).match(_inp([[3.0, 4.2, 0.0]], [10.0], b))
    np.testing.assert_allclose(res.position, [[6.0, 8.0, 0.0]])


def test_respects_the_threshold() -> None:
    prior = np.array([[1.0, 0.0, 0.0]])
    b = _bearing_at(prior[0], 0.95)[None]
    assert SimpleMatcher(0.94).match(_inp(prior, [2.0], b)).assignment[0] == 0
    res = SimpleMatcher(0.96).match(_inp(prior, [2.0], b))
    assert res.assignment[0] == -1
    np.testing.assert_allclose(res.position, prior)
    assert res.variance[0] == UNMATCHED_VARIANCE_M2 and res.score[0] == 0.0


@pytest.mark.parametrize("rng_m", [np.nan, np.inf, -np.inf])
def test_requires_a_finite_range(rng_m: float) -> None:
    prior = np.array([[1.0, 1.0, 0.0], [0.0, 2.0, 0.0]])
    b = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 0.0]])  # exact, so cosine 1 for both
    with np.errstate(all="raise"):
        res = SimpleMatcher(0.9).match(_inp(prior, [rng_m, 2.0], b))
    np.testing.assert_array_equal(res.assignment, [-1, 1])
    np.testing.assert_allclose(res.position, [[1.0, 1.0, 0.0], [0.0, 2.0, 0.0]])
    assert np.all(np.isfinite(res.position)) and np.all(np.isfinite(res.variance))
    assert res.variance[0] == UNMATCHED_VARIANCE_M2


@pytest.mark.parametrize(
    ("cos", "expected"),
    [
        (0.95, 5.0),
        (0.99, 1.0),
        (0.999, 0.1),
        (0.99999, MIN_VARIANCE_M2),
        (1.0, MIN_VARIANCE_M2),
        (0.85, UNMATCHED_VARIANCE_M2),
        (0.81, UNMATCHED_VARIANCE_M2),
    ],
)
def test_variance_formula_and_clipping(cos: float, expected: float) -> None:
    prior = np.array([[0.0, 3.0, 1.0]])
    b = _bearing_at(prior[0], cos)[None]
    res = SimpleMatcher(0.8).match(_inp(prior, [3.0], b))
    assert res.assignment[0] == 0
    assert res.variance[0] == pytest.approx(expected, rel=1e-6)
    assert res.score[0] == pytest.approx(cos, abs=1e-12)


def test_is_not_one_to_one() -> None:
    prior = np.array([[4.0, 0.1, 0.0], [4.0, -0.1, 0.0]])
    b = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    res = SimpleMatcher(0.9).match(_inp(prior, [4.0, 4.0], b))
    np.testing.assert_array_equal(res.assignment, [0, 0])
    np.testing.assert_allclose(res.position, [[4.0, 0.0, 0.0], [4.0, 0.0, 0.0]])


def test_zero_detections() -> None:
    prior = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    res = SimpleMatcher(0.9).match(_inp(prior, [1.0, 2.0], np.zeros((0, 3))))
    _assert_well_formed(res, 2)
    np.testing.assert_array_equal(res.assignment, [-1, -1])
    np.testing.assert_allclose(res.position, prior)
    np.testing.assert_allclose(res.variance, UNMATCHED_VARIANCE_M2)
    np.testing.assert_allclose(res.score, 0.0)


def test_zero_priors() -> None:
    res = SimpleMatcher(0.9).match(_inp(np.zeros((0, 3)), [], [[1.0, 0.0, 0.0]]))
    _assert_well_formed(res, 0)


def test_zero_bearing_or_zero_prior_never_match() -> None:
    prior = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    b = np.array([[0.0, 0.0, 0.0]])
    with np.errstate(all="raise"):
        res = SimpleMatcher(0.1).match(_inp(prior, [1.0, 1.0], b))
    np.testing.assert_array_equal(res.assignment, [-1, -1])


def test_result_does_not_alias_the_input() -> None:
    inp = _inp([[1.0, 0.0, 0.0]], [np.nan], np.zeros((0, 3)))
    res = SimpleMatcher(0.9).match(inp)
    res.position[0, 0] = 99.0
    assert inp.prior_t[0, 0] == 1.0


@pytest.mark.parametrize("threshold", [0.0, 1.0, -0.5, 1.5, np.nan])
def test_simple_matcher_rejects_bad_threshold(threshold: float) -> None:
    with pytest.raises(ValueError, match="threshold"):
        SimpleMatcher(threshold)


def test_match_input_validates_shapes() -> None:
    with pytest.raises(ValueError, match="prior_ids"):
        MatchInput(np.zeros((2, 3)), np.arange(3), np.zeros(2), np.zeros((0, 3)))
    with pytest.raises(ValueError, match="ranges_m"):
        MatchInput(np.zeros((2, 3)), np.arange(2), np.zeros(1), np.zeros((0, 3)))
    inp = MatchInput([1.0, 2.0, 3.0], [7], [2.0], [])
    assert inp.n_priors == 1 and inp.n_detections == 0
    assert inp.prior_ids.dtype == np.int64 and inp.bearings.shape == (0, 3)


# ---- NullMatcher ---------------------------------------------------------------------------


def test_null_matcher_matches_nothing() -> None:
    prior = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    inp = _inp(prior, [1.0, 1.0], prior)
    res = NullMatcher().match(inp)
    _assert_well_formed(res, 2)
    assert NullMatcher.name == "none"
    np.testing.assert_array_equal(res.assignment, [-1, -1])
    np.testing.assert_allclose(res.position, prior)
    np.testing.assert_allclose(res.variance, UNMATCHED_VARIANCE_M2)
    res0 = unmatched_result(_inp(np.zeros((0, 3)), [], np.zeros((0, 3))))
    _assert_well_formed(res0, 0)


# ---- spec parsing and factory --------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("none", MatcherSpec("none")),
        ("learned", MatcherSpec("learned")),
        ("simple@0.9", MatcherSpec("simple", 0.9)),
        ("simple@.99", MatcherSpec("simple", 0.99)),
    ],
)
def test_parse_accepted(text: str, spec: MatcherSpec) -> None:
    assert parse_matcher_spec(text) == spec


@pytest.mark.parametrize(
    ("text", "hint"),
    [
        ("simple", "lacks a threshold"),
        ("simple@", "lacks a threshold"),
        ("simple@abc", "not a number"),
        ("simple@0", "outside (0, 1)"),
        ("simple@1", "outside (0, 1)"),
        ("simple@1.5", "outside (0, 1)"),
        ("simple@-0.2", "outside (0, 1)"),
        ("simple@nan", "outside (0, 1)"),
        ("greedy", "unknown matcher spec"),
        ("", "unknown matcher spec"),
        ("learned@0.5", "unknown matcher spec"),
        (" simple@0.5", "unknown matcher spec"),  # exactly as written: no spaces,
        ("NONE", "unknown matcher spec"),  # lower case
    ],
)
def test_parse_rejected_with_helpful_message(text: str, hint: str) -> None:
    with pytest.raises(ValueError) as info:
        parse_matcher_spec(text)
    msg = str(info.value)
    assert hint in msg
    assert repr(text) in msg  # names what was given
    assert '"simple@0.9"' in msg  # and shows an accepted example


def test_build_matcher() -> None:
    assert isinstance(build_matcher(parse_matcher_spec("none")), NullMatcher)
    m = build_matcher(parse_matcher_spec("simple@0.8"))
    assert isinstance(m, SimpleMatcher) and m.threshold == 0.8 and m.name == "simple@0.8"
    with pytest.raises(ValueError, match="threshold"):
        build_matcher(MatcherSpec("simple"))


def test_build_learned_matcher_loads_the_shipped_weights() -> None:
    from estimator.matching.learned import LearnedMatcher, default_weights_path

    m = build_matcher(parse_matcher_spec("learned"))
    assert isinstance(m, LearnedMatcher) and m.name == "learned"
    assert m.weights_path == default_weights_path() and m.weights_path.is_file()
