"""Configuration of ``swarm train`` (torch-free, so the CLI parser stays light)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

from estimator.matching.config import GnnConfig


@dataclass(frozen=True)
class TrainConfig:
    """Everything that determines a training run (recorded in the model card)."""

    train_scenes: int = 30
    val_scenes: int = 4
    finetune_scenes: int = 8
    scene_duration_s: float = 10.0
    frame_stride: int = 2  # paper-prior stage: every k-th frame of each scene
    epochs_paper: int = 5
    epochs_finetune: int = 3
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-5
    w_ml: float = 0.1
    w_pos: float = 1.0
    w_pose: float = 1.0
    seed: int = 0
    threads: int = 2
    max_steps: int = 0  # > 0: stop each stage after this many steps (smoke tests)
    drones: tuple[int, ...] = ()  # drone counts of the scenes; () = data.DRONE_COUNTS mix
    net: GnnConfig = field(default_factory=GnnConfig)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["net"] = self.net.to_dict()
        d["drones"] = list(self.drones)
        return d
