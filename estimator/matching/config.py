"""Hyper-parameters of the learned matcher's network (no torch needed to read them)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any


@dataclass(frozen=True)
class GnnConfig:
    """Hyper-parameters of the matcher network (defaults: the paper's)."""

    feature_dim: int = 64
    heads: int = 4
    layers: int = 4  # each one self + one cross attention block
    encoder: tuple[int, ...] = (32, 64, 64)
    sinkhorn_iters: int = 100
    match_threshold: float = 0.6
    bin_init: float = 1.0

    def __post_init__(self) -> None:
        if self.feature_dim % self.heads:
            raise ValueError(f"feature_dim {self.feature_dim} not divisible by {self.heads}")
        if not 0.0 < self.match_threshold < 1.0:
            raise ValueError(f"match_threshold must be in (0, 1), got {self.match_threshold}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GnnConfig:
        d = dict(d)
        d["encoder"] = tuple(d.get("encoder", cls.encoder))
        return cls(**d)
