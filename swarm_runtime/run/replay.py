"""``swarm replay``: recorded sensor frames fed to fresh agents, offline or over Zenoh.

The recording (``swarm run --record``) holds the resolved scenario and every frame's
sensors and truth. Offline, the frames drive :func:`~swarm_runtime.run.offline.run_offline`
(the same :class:`~agents.core.AgentCore` path as ``swarm run --offline``). Networked,
:func:`~swarm_runtime.run.launch.run_swarm` launches the run as ``swarm run`` does, with the
world process replaced by the feeder (:func:`run_feeder`, ``swarm feed``), which
publishes the recorded frames instead of simulating them. Lockstep, same matcher and
same PGO setting: the replay's estimates equal the original run's.
"""

from __future__ import annotations

import json
import logging
import sys
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from swarm_runtime.run.offline import run_offline
from swarm_runtime.run.recorder import write_json_atomic
from swarm_runtime.run.recording import Recording
from swarm_runtime.run.result import OnProgress, RunResult
from swarm_runtime.scenario import Scenario, apply_overrides, dump_scenario, scenario_from_dict
from swarm_runtime.world.feed import FeedFrame

if TYPE_CHECKING:
    from swarm_runtime.net.transport import SessionConfig
    from swarm_runtime.world.node import WorldStats

log = logging.getLogger(__name__)


def replay_scenario(recording: Recording, overrides: list[str]) -> Scenario:
    """The recorded scenario with ``a.b=value`` overrides (``matcher=learned``, ...)."""
    data = recording.scenario.model_dump(mode="json")
    origin = f"{recording.path} (recorded scenario, with {' '.join(overrides) or 'no changes'})"
    return scenario_from_dict(apply_overrides(data, overrides, origin), origin)


def replay(
    recording: Recording,
    scenario: Scenario,
    run_dir: Path,
    offline: bool,
    on_progress: OnProgress | None = None,
) -> RunResult:
    """Re-estimate ``recording`` with ``scenario`` (see :func:`replay_scenario`).

    Writes a run directory like ``swarm run``: run_dir/scenario.yaml, estimates.csv, ...
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    scenario_file = run_dir / "scenario.yaml"
    scenario_file.write_text(dump_scenario(scenario), encoding="utf-8")
    if offline:
        pgo = scenario.pgo.enabled
        result = run_offline(scenario, run_dir, pgo, on_progress=on_progress, feed=recording.frames)
    else:
        from swarm_runtime.run.launch import run_swarm  # imports Zenoh

        feeder = [sys.executable, "-m", "swarm_runtime.cli", "feed", str(recording.path.resolve())]
        feeder += ["--scenario", str(scenario_file)]
        result = run_swarm(scenario, scenario_file, run_dir, on_progress, feeder_argv=feeder)
    note_dataset(run_dir, recording.metadata)
    return result


def note_dataset(run_dir: Path, metadata: dict[str, str]) -> None:
    """run.json's ``dataset`` (the report copies it to metrics.json): which dataset an
    imported recording (``swarm import``) came from, what it kept and what was
    synthesized; nothing for a recording of a simulated run."""
    if "dataset" not in metadata or not (run_dir / "run.json").is_file():
        return
    info = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
    info["dataset"] = {
        "name": metadata["dataset"],
        "source": metadata.get("dataset_source", ""),
        "synthesized": json.loads(metadata.get("synthesized", "[]")),
        "kept": json.loads(metadata.get("kept", "[]")),
    }
    write_json_atomic(run_dir / "run.json", info)


def run_feeder(
    scenario: Scenario, frames: Iterable[FeedFrame], session: SessionConfig, run_id: str
) -> WorldStats:
    """Publish recorded frames to the agents as the world process does, then ``end``
    (:func:`~swarm_runtime.world.node.run_world` with the frames given)."""
    from swarm_runtime.world.node import run_world  # imports Zenoh

    return run_world(scenario, session, run_id, frames)
