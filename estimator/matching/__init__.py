"""Detection-to-neighbour matching: spec parsing, factory and the shared types."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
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
_ACCEPTED = "'none', 'simple@T' with 0 < T < 1 (e.g. \"simple@0.9\"), or 'learned'"
_THRESHOLD = re.compile(r"0?\.\d+")  # a decimal fraction in [0, 1)
_NUMBER = re.compile(r"[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?|[-+]?(nan|inf)", re.IGNORECASE)


@dataclass(frozen=True)
class MatcherSpec:
    """Parsed matcher choice; threshold is set only for kind "simple". ``str()`` gives the
    spec as it was written (normalized: stripped, lower case), e.g. "simple@0.99"."""

    kind: MatcherKind
    threshold: float | None = None
    text: str = field(default="", compare=False)

    def __str__(self) -> str:
        return self.text or (self.kind if self.threshold is None else f"simple@{self.threshold}")


def parse_matcher_spec(spec: str) -> MatcherSpec:
    """Parse "none", "simple@T" (0 < T < 1, written "0.9" or ".9") or "learned", exactly as
    written (no spaces, lower case); raise ValueError saying what is wrong otherwise."""
    if spec in ("none", "learned"):
        return MatcherSpec(spec, text=spec)  # type: ignore[arg-type]
    head, sep, value = spec.partition("@") if isinstance(spec, str) else ("", "", "")
    if head != "simple":
        raise ValueError(f"unknown matcher spec {spec!r}; accepted: {_ACCEPTED}")
    if not value:
        raise ValueError(f"matcher spec {spec!r} lacks a threshold; accepted: {_ACCEPTED}")
    if not _THRESHOLD.fullmatch(value):
        what = "outside (0, 1)" if _NUMBER.fullmatch(value) else "not a number"
        raise ValueError(
            f"matcher spec {spec!r}: threshold {value!r} is {what}; accepted: {_ACCEPTED}"
        )
    threshold = float(value)
    if not 0.0 < threshold < 1.0:
        raise ValueError(
            f"matcher spec {spec!r}: threshold {value!r} is outside (0, 1); accepted: {_ACCEPTED}"
        )
    return MatcherSpec("simple", threshold, spec)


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
