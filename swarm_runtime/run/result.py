"""What every way of running a swarm returns (:class:`RunResult`), and where it goes."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from swarm_runtime.run.recorder import Recorder

OnProgress = Callable[["Recorder", int], None]
"""Called as a run goes: (the run's recorder, frames completed by every agent)."""


class ExitCode(IntEnum):
    """The exit status of ``swarm run``, ``replay`` and ``record`` (and of the CLI)."""

    OK = 0  # every agent finished every frame
    INCOMPLETE = 1  # the run ended, but not every agent finished every frame
    BAD_INPUT = 2  # a scenario, argument, run directory, recording or certificate is wrong
    NETWORK = 3  # the swarm could not be started or joined
    INTERRUPTED = 130  # Ctrl-C or SIGTERM


@dataclass(frozen=True)
class RunResult:
    """What a run produced: its directory, whether every agent finished every frame, how
    many frames every agent that should have finished (:meth:`Recorder.finished_frames`),
    its wall time [s], what went wrong (one line each) and the one-line reason it did
    not finish."""

    run_dir: Path
    finished: bool
    frames: int
    wall_s: float
    failures: tuple[str, ...] = ()
    reason: str = ""
    interrupted: bool = False

    @property
    def code(self) -> ExitCode:
        if self.finished:
            return ExitCode.OK
        return ExitCode.INTERRUPTED if self.interrupted else ExitCode.INCOMPLETE

    def run_json(self) -> dict[str, object]:
        """run.json's record of how the run ended."""
        return {
            "frames_finished": self.frames,
            "outcome": {"code": int(self.code), "reason": self.reason or "finished"},
        }


def outcome(rec: Recorder, planned: int, failures: list[str], ended: bool) -> tuple[bool, str]:
    """(finished, the one-line reason if not) of a run the recorder ``rec`` saw:
    ``planned`` frames, its ``failures`` so far, ``ended``: the frames' source ended
    normally (the world's end, a finished feed)."""
    missing = rec.unfinished(planned)
    if failures:
        return False, failures[0]
    if missing:
        drone = min(missing, key=lambda d: min(missing[d]))
        frames = missing[drone]
        return False, (
            f"agent {drone} did not report {len(frames)} of its frames, from frame "
            f"{min(frames)}" + ("" if ended else "; the run ended early")
        )
    if not ended or rec.finished_frames() < planned:
        return False, f"the run ended after {rec.finished_frames()} of {planned} frames"
    return True, ""


def default_run_dir(name: str, root: Path = Path("runs"), kind: str = "") -> Path:
    """``runs/<name>[-<kind>]-<time>``: where a run (or a replay) of scenario ``name`` goes."""
    stamp = time.strftime("%Y%m%d-%H%M%S")
    return root / "-".join(x for x in (name, kind, stamp) if x)
