"""What every way of running a swarm returns (:class:`RunResult`), and where it goes."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from swarm_runtime.run.recorder import Recorder

OnProgress = Callable[["Recorder", int], None]
"""Called as a run goes: (the run's recorder, frames completed by every agent)."""


@dataclass(frozen=True)
class RunResult:
    """What a run produced: its directory, whether it finished, how many frames every
    agent completed, its wall time [s] and what went wrong (one line each)."""

    run_dir: Path
    finished: bool
    frames: int
    wall_s: float
    failures: tuple[str, ...] = ()


def default_run_dir(name: str, root: Path = Path("runs"), kind: str = "") -> Path:
    """``runs/<name>[-<kind>]-<time>``: where a run (or a replay) of scenario ``name`` goes."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return root / "-".join(x for x in (name, kind, stamp) if x)
