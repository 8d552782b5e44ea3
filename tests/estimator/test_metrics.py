"""Tests of estimator.metrics: RPE, RMSE, grouped RMSE, match precision/recall/F1."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimator.metrics import (
    MatchScores,
    grouped_rmse,
    match_scores,
    relative_position_errors,
    rmse,
)


def test_relative_position_errors_are_euclidean() -> None:
    est = np.array([[3.0, 4.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    true = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, -2.0]])
    np.testing.assert_allclose(relative_position_errors(est, true), [5.0, 0.0, 2.0])


def test_relative_position_errors_empty_and_mismatch() -> None:
    assert relative_position_errors(np.zeros((0, 3)), np.zeros((0, 3))).shape == (0,)
    with pytest.raises(ValueError, match="same shape"):
        relative_position_errors(np.zeros((2, 3)), np.zeros((3, 3)))


def test_rmse_exact_and_empty() -> None:
    assert rmse(np.array([3.0, 4.0])) == pytest.approx(math.sqrt(12.5))
    assert rmse(np.array([2.0, 2.0, 2.0])) == pytest.approx(2.0)
    assert math.isnan(rmse(np.zeros(0)))


def test_grouped_rmse_per_key() -> None:
    errors = np.array([1.0, 3.0, 2.0, 2.0, 5.0])
    keys = np.array([1, 1, 0, 0, 7])
    ids, per = grouped_rmse(errors, keys)
    np.testing.assert_array_equal(ids, [0, 1, 7])
    np.testing.assert_allclose(per, [2.0, math.sqrt(5.0), 5.0])
    ids, per = grouped_rmse(np.zeros(0), np.zeros(0, dtype=int))
    assert ids.size == 0 and per.size == 0


def test_match_scores_hand_made() -> None:
    # rows: tp, wrong match (fp + fn), missed (fn), tp, nothing, tp, fake matched (fp)
    matched = np.array([1, 1, 0, 1, 0, 1, 1], dtype=bool)
    correct = np.array([1, 0, 0, 1, 0, 1, 0], dtype=bool)
    visible = np.array([1, 1, 1, 1, 0, 1, 0], dtype=bool)
    s = match_scores(matched, correct, visible)
    assert (s.tp, s.fp, s.fn) == (3, 2, 2)
    assert s.precision == pytest.approx(0.6)
    assert s.recall == pytest.approx(0.6)
    assert s.f1 == pytest.approx(0.6)


def test_match_scores_asymmetric_f1() -> None:
    s = MatchScores(tp=3, fp=1, fn=2)
    assert s.precision == pytest.approx(0.75)
    assert s.recall == pytest.approx(0.6)
    assert s.f1 == pytest.approx(2 * 0.75 * 0.6 / 1.35)


def test_match_scores_undefined_ratios_are_nan() -> None:
    none_predicted = MatchScores(tp=0, fp=0, fn=4)
    assert math.isnan(none_predicted.precision)
    assert none_predicted.recall == 0.0
    assert math.isnan(none_predicted.f1)
    empty = match_scores(np.zeros(0), np.zeros(0), np.zeros(0))
    assert (empty.tp, empty.fp, empty.fn) == (0, 0, 0)
    assert math.isnan(empty.precision) and math.isnan(empty.recall) and math.isnan(empty.f1)


def test_match_scores_all_wrong_gives_zero_f1() -> None:
    s = MatchScores(tp=0, fp=2, fn=2)
    assert s.precision == 0.0 and s.recall == 0.0 and s.f1 == 0.0


def test_match_scores_shape_mismatch() -> None:
    with pytest.raises(ValueError, match="must agree"):
        match_scores(np.ones(2, bool), np.ones(3, bool), np.ones(2, bool))


def test_spearman_is_a_rank_correlation() -> None:
    from estimator.metrics import spearman

    x = np.arange(10.0)
    assert spearman(x, x**3) == pytest.approx(1.0)
    assert spearman(x, -np.exp(x)) == pytest.approx(-1.0)
    assert np.isnan(spearman(x[:2], x[:2]))
