"""Matcher interface: associating anonymous detection bearings with known neighbours."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

UNMATCHED_VARIANCE_M2 = 10.0  # [m^2] variance reported for a neighbour left unmatched


@dataclass(frozen=True)
class MatchInput:
    """One observer frame's matching problem.

    prior_t: (P, 3) prior position of each neighbour [m; observer body frame].
    prior_ids: (P,) int drone ids of the neighbours.
    ranges_m: (P,) UWB range to each neighbour [m]; nan where no range this frame.
    bearings: (D, 3) anonymous unit detection bearings [-; observer body frame].
    prior_var: (P,) isotropic prior position variance [m^2], or None when unknown (the
        learned matcher uses it to widen its bearing gate; Simple Match ignores it).
    """

    prior_t: np.ndarray
    prior_ids: np.ndarray
    ranges_m: np.ndarray
    bearings: np.ndarray
    prior_var: np.ndarray | None = None

    def __post_init__(self) -> None:
        prior_t = np.asarray(self.prior_t, dtype=float).reshape(-1, 3)
        p = prior_t.shape[0]
        prior_ids = np.asarray(self.prior_ids, dtype=np.int64).reshape(-1)
        ranges = np.asarray(self.ranges_m, dtype=float).reshape(-1)
        bearings = np.asarray(self.bearings, dtype=float).reshape(-1, 3)
        if prior_ids.shape != (p,) or ranges.shape != (p,):
            raise ValueError(
                f"prior_ids {prior_ids.shape} and ranges_m {ranges.shape} must both be ({p},) "
                f"to match prior_t {prior_t.shape}"
            )
        object.__setattr__(self, "prior_t", prior_t)
        object.__setattr__(self, "prior_ids", prior_ids)
        object.__setattr__(self, "ranges_m", ranges)
        object.__setattr__(self, "bearings", bearings)
        if self.prior_var is not None:
            var = np.asarray(self.prior_var, dtype=float).reshape(-1)
            if var.shape != (p,):
                raise ValueError(f"prior_var {var.shape} must be ({p},) to match prior_t")
            object.__setattr__(self, "prior_var", var)

    @property
    def n_priors(self) -> int:
        return int(self.prior_t.shape[0])

    @property
    def n_detections(self) -> int:
        return int(self.bearings.shape[0])


@dataclass(frozen=True)
class MatchResult:
    """Matcher output, one row per prior neighbour.

    assignment: (P,) int index into bearings, -1 = unmatched.
    position: (P, 3) estimated relative position [m; observer body frame]; prior where unmatched.
    variance: (P,) isotropic variance of position [m^2].
    score: (P,) match score of the chosen detection (cosine for simple, probability for
        learned) [-]; 0 where unmatched.
    """

    assignment: np.ndarray
    position: np.ndarray
    variance: np.ndarray
    score: np.ndarray

    @property
    def matched(self) -> np.ndarray:
        """(P,) bool, True where a detection was assigned."""
        return np.asarray(self.assignment) >= 0


class Matcher(Protocol):
    """Anything that turns a :class:`MatchInput` into a :class:`MatchResult`."""

    name: str

    def match(self, inp: MatchInput) -> MatchResult: ...


def unmatched_result(inp: MatchInput) -> MatchResult:
    """Result with every neighbour unmatched: prior positions, variance 10 m^2, assignment -1."""
    p = inp.n_priors
    return MatchResult(
        assignment=np.full(p, -1, dtype=np.int64),
        position=inp.prior_t.copy(),
        variance=np.full(p, UNMATCHED_VARIANCE_M2),
        score=np.zeros(p),
    )
