"""Detection-to-neighbour matching: spec parsing, factory and the shared types."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from estimator.matching.base import (
    UNMATCHED_VARIANCE_M2,
    Matcher,
    MatchInput,
    MatchResult,
    unmatched_result,
)
from estimator.matching.simple import NullMatcher, SimpleMatcher

__all__ = [
    "UNMATCHED_VARIANCE_M2",
    "MatchInput",
    "MatchResult",
    "Matcher",
    "MatcherSpec",
    "NullMatcher",
    "SimpleMatcher",
    "build_matcher",
    "parse_matcher_spec",
    "unmatched_result",
]

MatcherKind = Literal["none", "simple", "learned"]
_ACCEPTED = '"none", "simple@T" with 0 < T < 1 (e.g. "simple@0.9"), or "learned"'


@dataclass(frozen=True)
class MatcherSpec:
    """Parsed matcher choice; threshold is set only for kind "simple"."""

    kind: MatcherKind
    threshold: float | None = None


def parse_matcher_spec(spec: str) -> MatcherSpec:
    """Parse "none", "simple@T" (0 < T < 1) or "learned"; raise ValueError otherwise."""
    text = spec.strip().lower()
    if text == "none":
        return MatcherSpec("none")
    if text == "learned":
        return MatcherSpec("learned")
    head, sep, value = text.partition("@")
    if head == "simple":
        if not sep or not value:
            raise ValueError(f"matcher spec {spec!r} lacks a threshold; accepted: {_ACCEPTED}")
        try:
            threshold = float(value)
        except ValueError:
            raise ValueError(
                f"matcher spec {spec!r}: threshold {value!r} is not a number; accepted: {_ACCEPTED}"
            ) from None
        if not 0.0 < threshold < 1.0:
            raise ValueError(
                f"matcher spec {spec!r}: threshold {threshold} is outside (0, 1); "
                f"accepted: {_ACCEPTED}"
            )
        return MatcherSpec("simple", threshold)
    raise ValueError(f"unknown matcher spec {spec!r}; accepted: {_ACCEPTED}")


def build_matcher(spec: MatcherSpec, weights: str | None = None) -> Matcher:
    """Instantiate the matcher described by ``spec``; ``weights``: a weights file for
    "learned" (default: the shipped weights)."""
    if spec.kind == "none":
        return NullMatcher()
    if spec.kind == "simple":
        if spec.threshold is None:
            raise ValueError("simple matcher spec needs a threshold")
        return SimpleMatcher(spec.threshold)
    if spec.kind == "learned":
        from estimator.matching.learned import LearnedMatcher  # numpy only, no torch

        return LearnedMatcher(Path(weights) if weights else None)
    raise ValueError(f"unknown matcher kind {spec.kind!r}")
