"""Simple Match: the paper's baseline greedy bearing association."""

from __future__ import annotations

import numpy as np

from estimator.geometry import unit
from estimator.matching.base import UNMATCHED_VARIANCE_M2, MatchInput, MatchResult, unmatched_result

MIN_VARIANCE_M2 = 0.01  # [m^2] floor of the matched-position variance
VARIANCE_PER_COS_M2 = 100.0  # [m^2] variance per unit of (1 - cosine)


def cosine_matrix(prior_t: np.ndarray, bearings: np.ndarray) -> np.ndarray:
    """Cosine between each prior direction and each detection bearing.

    prior_t: (P, 3) prior neighbour positions [m; observer body frame].
    bearings: (D, 3) detection bearings [-; observer body frame], need not be unit.
    Returns (P, D) cosines [-].
    """
    return unit(prior_t) @ unit(bearings).T


class SimpleMatcher:
    """Per prior, take the detection with the highest cosine (not mutual, not one-to-one).

    A pair is accepted iff cosine > threshold and the UWB range is finite; the position is
    then range * bearing with variance clip((1 - cos) * 100, 0.01, 10) [m^2].
    """

    def __init__(self, threshold: float) -> None:
        if not 0.0 < threshold < 1.0:
            raise ValueError(f"threshold must be in (0, 1), got {threshold}")
        self.threshold = float(threshold)
        self.name = f"simple@{threshold}"

    def match(self, inp: MatchInput) -> MatchResult:
        if inp.n_priors == 0 or inp.n_detections == 0:
            return unmatched_result(inp)
        bearings = unit(inp.bearings)
        cos = cosine_matrix(inp.prior_t, bearings)
        best = np.argmax(cos, axis=1)
        best_cos = cos[np.arange(inp.n_priors), best]
        valid = (best_cos > self.threshold) & np.isfinite(inp.ranges_m)
        ranges = np.where(valid, inp.ranges_m, 0.0)  # no inf * 0 for rejected pairs
        position = np.where(valid[:, None], ranges[:, None] * bearings[best], inp.prior_t)
        variance = np.clip(
            (1.0 - best_cos) * VARIANCE_PER_COS_M2, MIN_VARIANCE_M2, UNMATCHED_VARIANCE_M2
        )
        return MatchResult(
            assignment=np.where(valid, best, -1).astype(np.int64),
            position=position,
            variance=np.where(valid, variance, UNMATCHED_VARIANCE_M2),
            score=np.where(valid, best_cos, 0.0),
        )


class NullMatcher:
    """Matches nothing: every neighbour keeps its prior."""

    name = "none"

    def match(self, inp: MatchInput) -> MatchResult:
        return unmatched_result(inp)
