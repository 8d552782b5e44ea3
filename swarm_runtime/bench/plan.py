"""What ``swarm bench paper`` runs: methods x scenes x seeds, as a list of jobs.

A job is one offline run (:func:`swarm_runtime.run.offline.run_offline`) of one resolved
scenario with one method, written to ``OUT/runs/<scene>/<method>/<seed>/``. Its
``job.json`` holds what identifies it (the resolved scenario's hash, the PGO flag and, for
the learned matcher, the weights' hash), so an unchanged job is skipped on a rerun and a
changed one (another duration, retrained weights) is run again.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path
from typing import Any

from swarm_runtime.scenario import Scenario, dump_scenario, load_scenario

QUICK_DURATION_S = 4.0  # [s] simulated flight of every --quick run
CASE_DURATION_S = 8.0  # [s] flight searched for matching cases (full run)
JOB_FILE = "job.json"


class Suite(StrEnum):
    """Benchmark suites (``swarm bench SUITE``)."""

    PAPER = "paper"


@dataclass(frozen=True)
class Method:
    """A front end (``matcher`` spec) with or without the PGO back end.

    model: for ``learned`` only, a tag for other weights than the installed ones (the
    robot-count study's model trained on one drone count, ``--count-model``); "" = the
    installed weights.
    """

    matcher: str
    pgo: bool
    model: str = ""

    @property
    def key(self) -> str:
        """Directory and CSV name: ``simple@0.99+pgo``, ``learned``, ``learned-d8+pgo``."""
        return (
            self.matcher + (f"-{self.model}" if self.model else "") + ("+pgo" if self.pgo else "")
        )

    @property
    def label(self) -> str:
        """Table name: ``PVO``, ``simple@0.99``, ``simple@0.99 + PGO``."""
        if self.matcher == "none":
            return "PVO"
        name = self.matcher + (f" ({self.model})" if self.model else "")
        return name + (" + PGO" if self.pgo else "")


FRONT_ENDS = ("simple@0.9", "simple@0.99", "learned")
# `none` only once: without observations LocalEstimator.update skips the graph (and the
# ego variable), so PGO on or off gives the same estimates (tested in test_bench.py).
METHODS = (Method("none", False),) + tuple(Method(m, p) for m in FRONT_ENDS for p in (False, True))


@dataclass(frozen=True)
class Scene:
    """A shipped scenario file, optionally with ``--set`` style overrides.

    drones: formation size, for the robot-count study (None: not in it).
    """

    name: str
    file: str
    overrides: tuple[str, ...] = ()
    drones: int | None = None


def _forest_variant(drones: int, radius_m: float) -> Scene:
    """forest-8's world with another formation size (camera slots = drones + 4, as the
    paper's 4/8, 8/12, 12/16, 16/20)."""
    return Scene(
        f"forest-{drones}",
        "forest-8.yaml",
        (
            f"name=forest-{drones}",
            f"formation.drones={drones}",
            f"formation.radius_m={radius_m}",
            f"sensors.camera.slots={drones + 4}",
        ),
        drones,
    )


SCENES = (
    Scene("los-5", "los-5.yaml"),
    Scene("nlos-5", "nlos-5.yaml"),
    Scene("forest-8", "forest-8.yaml", drones=8),
    Scene("forest-16", "forest-16.yaml", drones=16),
    _forest_variant(4, 5.0),
    _forest_variant(12, 6.5),
)
QUICK_SCENES = ("los-5", "forest-8")
HEATMAP_SCENE = "forest-16"  # the largest scene of the plan stands in under --quick
TRAJECTORY_SCENE = "forest-8"
CASE_SCENE = "forest-8"


@dataclass(frozen=True)
class BenchConfig:
    """Settings of one ``swarm bench`` invocation.

    out: output folder. seeds: runs per (scene, method), seeds s0, s0 + 1, ... where s0
    is the scenario's own seed. jobs: worker processes. scenario_dir: the shipped
    ``scenarios/`` folder. count_model: weights (.npz of ``swarm train --drones N``) of a
    model trained on one drone count, run with the PGO on the robot-count scenes (the
    paper's train-on-one-count study); None = no such runs.
    """

    out: Path
    scenario_dir: Path
    seeds: int = 3
    quick: bool = False
    jobs: int = 2
    suite: Suite = Suite.PAPER
    count_model: Path | None = None


def model_card(weights: Path) -> dict[str, Any]:
    """The model card (``model_card.json`` beside the weights, as ``swarm train`` writes
    it); {} when there is none."""
    card = weights.parent / "model_card.json"
    if not card.is_file():
        return {}
    doc: dict[str, Any] = json.loads(card.read_text(encoding="utf-8"))
    return doc


def count_model_tag(path: Path) -> str:
    """``d8`` for a model trained on 8-drone scenes (its model card's ``drones``), else
    ``alt``."""
    try:
        drones = model_card(path)["config"]["drones"]
    except (OSError, ValueError, KeyError, TypeError):
        return "alt"
    return "d" + "-".join(str(int(n)) for n in drones) if drones else "mix"


@dataclass(frozen=True)
class Job:
    """One run of the plan: ``scenario`` (seed and duration resolved) with ``method``."""

    scene: Scene
    method: Method
    seed: int
    scenario: Scenario
    run_dir: Path
    identity: dict[str, Any]

    @property
    def work(self) -> float:
        """Relative cost for the progress bar: agent-frames, x drones when the PGO runs."""
        n = self.scenario.n_drones
        solves = self.method.pgo and self.method.matcher != "none"
        return float(self.scenario.n_frames * n * (n if solves else 2))

    def is_done(self) -> bool:
        """metrics.json exists and job.json says it was this very job."""
        path = self.run_dir / JOB_FILE
        if not (self.run_dir / "metrics.json").is_file() or not path.is_file():
            return False
        try:
            return bool(json.loads(path.read_text(encoding="utf-8")) == self.identity)
        except (OSError, ValueError):
            return False


def sha256_file(path: Path) -> str:
    """Hex SHA-256 of a file's bytes."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def scene_scenario(
    scene: Scene, config: BenchConfig, extra: tuple[str, ...] = (), duration_s: float | None = None
) -> Scenario:
    """The scene's scenario with its overrides and ``extra``, cut to ``duration_s`` [s]
    (default: QUICK_DURATION_S under --quick, else the file's duration).

    A cut flight keeps the file's speed: the path length shrinks with the duration
    (``--set duration_s`` alone would fly the whole path faster).
    """
    base = load_scenario(config.scenario_dir / scene.file, list(scene.overrides))
    cut = duration_s if duration_s is not None else QUICK_DURATION_S if config.quick else None
    sets = list(scene.overrides)
    if cut is not None:
        length = base.trajectory.length_m * cut / base.duration_s
        sets += [f"duration_s={cut}", f"trajectory.length_m={length:.6g}"]
    return load_scenario(config.scenario_dir / scene.file, sets + list(extra))


def plan_scenes(config: BenchConfig) -> tuple[Scene, ...]:
    """The scenes of this invocation (all, or the --quick pair)."""
    return tuple(s for s in SCENES if not config.quick or s.name in QUICK_SCENES)


def build_jobs(config: BenchConfig, weights_sha256: str | None) -> list[Job]:
    """Every (scene, method, seed) job; raises ScenarioError for a bad scenario file."""
    jobs = []
    count = config.count_model
    count_sha = sha256_file(count) if count is not None else None
    for scene in plan_scenes(config):
        base_seed = scene_scenario(scene, config).seed
        methods = METHODS
        if count is not None and scene.drones is not None:
            methods += (Method("learned", True, count_model_tag(count)),)
        for seed in range(base_seed, base_seed + config.seeds):
            for method in methods:
                extra: tuple[str, ...] = (f"seed={seed}", f"matcher={method.matcher}")
                sha = weights_sha256
                if method.model and count is not None:
                    extra += (f"estimator.learned_weights={count.resolve()}",)
                    sha = count_sha
                sc = scene_scenario(scene, config, extra)
                learned = method.matcher == "learned"
                identity = {
                    "scene": scene.name,
                    "method": method.key,
                    "seed": seed,
                    "pgo": method.pgo,
                    "scenario_sha256": hashlib.sha256(dump_scenario(sc).encode()).hexdigest(),
                    "weights_sha256": sha if learned else None,
                }
                run_dir = config.out / "runs" / scene.name / method.key / str(seed)
                jobs.append(Job(scene, method, seed, sc, run_dir, identity))
    return jobs
