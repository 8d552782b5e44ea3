"""Evaluation metrics: relative position error (RPE) in local frames, match precision/recall/F1.

Pure numpy; one row is one (frame, observer, target) triple. Positions are t_i_j, the
position of target j in observer i's body frame, so RPE needs no frame alignment.

Undefined ratios are ``nan``, never 0: an RMSE over no rows, a precision with no
predictions, a recall with no positives. Callers that serialise them map nan to null.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def relative_position_errors(est: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Euclidean error of each estimated relative position.

    est: (M, 3) estimated positions [m; observer body frame].
    true: (M, 3) true positions [m; same observer body frame, row by row].
    Returns (M,) errors [m].
    """
    est = np.asarray(est, dtype=float).reshape(-1, 3)
    true = np.asarray(true, dtype=float).reshape(-1, 3)
    if est.shape != true.shape:
        raise ValueError(f"est {est.shape} and true {true.shape} must have the same shape")
    return np.linalg.norm(est - true, axis=1)


def rmse(errors: np.ndarray) -> float:
    """Root mean square of errors.

    errors: (M,) errors [any unit]. Returns the RMSE [same unit]; nan when M == 0.
    """
    e = np.asarray(errors, dtype=float).reshape(-1)
    if e.size == 0:
        return float("nan")
    return float(np.sqrt(np.mean(e * e)))


def grouped_rmse(errors: np.ndarray, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RMSE of errors per distinct key (e.g. per observer, per frame).

    errors: (M,) errors [any unit].
    keys: (M,) int group key of each row.
    Returns (K,) sorted distinct keys and (K,) RMSE per key [same unit]; both empty if M == 0.
    """
    e = np.asarray(errors, dtype=float).reshape(-1)
    k = np.asarray(keys).reshape(-1)
    if e.shape != k.shape:
        raise ValueError(f"errors {e.shape} and keys {k.shape} must have the same shape")
    uniq, inverse = np.unique(k, return_inverse=True)
    if uniq.size == 0:
        return uniq, np.zeros(0)
    counts = np.bincount(inverse, minlength=uniq.size)
    sums = np.bincount(inverse, weights=e * e, minlength=uniq.size)
    return uniq, np.sqrt(sums / counts)


def _ratio(num: int, den: int) -> float:
    return float("nan") if den == 0 else num / den


@dataclass(frozen=True)
class MatchScores:
    """Counts of a matcher's decisions over (frame, observer, target) rows.

    tp: matched to the right detection. fp: matched to a wrong (or fake) detection.
    fn: truly visible but not matched correctly (a wrong match is both an fp and an fn).

    precision = tp / (tp + fp), nan with no predictions; recall = tp / (tp + fn), nan with
    no positives; f1 = 2 p r / (p + r), nan if p or r is nan, 0 if p + r == 0.
    """

    tp: int
    fp: int
    fn: int

    @property
    def precision(self) -> float:
        return _ratio(self.tp, self.tp + self.fp)

    @property
    def recall(self) -> float:
        return _ratio(self.tp, self.tp + self.fn)

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        if np.isnan(p) or np.isnan(r):
            return float("nan")
        return 0.0 if p + r == 0.0 else 2.0 * p * r / (p + r)


def match_scores(matched: np.ndarray, correct: np.ndarray, visible: np.ndarray) -> MatchScores:
    """Score a matcher over rows.

    matched: (M,) bool, the matcher assigned some detection to the target.
    correct: (M,) bool, the assigned detection is the target's true one.
    visible: (M,) bool, the target truly appears among the observer's detections.
    """
    m = np.asarray(matched, dtype=bool).reshape(-1)
    c = np.asarray(correct, dtype=bool).reshape(-1)
    v = np.asarray(visible, dtype=bool).reshape(-1)
    if not m.shape == c.shape == v.shape:
        raise ValueError(f"matched {m.shape}, correct {c.shape}, visible {v.shape} must agree")
    good = m & c
    return MatchScores(
        tp=int(np.count_nonzero(good)),
        fp=int(np.count_nonzero(m & ~c)),
        fn=int(np.count_nonzero(v & ~good)),
    )


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    """Spearman rank correlation of two (n,) arrays (ties broken by order); nan for n < 3."""
    a, b = np.asarray(a, dtype=float).reshape(-1), np.asarray(b, dtype=float).reshape(-1)
    if a.size < 3:
        return float("nan")
    ra = np.argsort(np.argsort(a)).astype(float)
    rb = np.argsort(np.argsort(b)).astype(float)
    return float(np.corrcoef(ra, rb)[0, 1])
