"""``run_bench``: the library twin of ``swarm bench paper`` (plan, run, tables, plots).

Output folder layout::

    OUT/bench.json                      what ran: settings, weights hash, jobs, failures
    OUT/tables.md                       every table (Markdown), then one CSV per table:
    OUT/rpe.csv  match.csv  pgo_ablation.csv  robot_count.csv  runs.csv
    OUT/plots/rpe_heatmap.png  trajectories.png  rpe_vs_drones.png  match_cases.png
    OUT/runs/<scene>/<method>/<seed>/   ordinary run directories (metrics.json, CSVs, plots)
    OUT/cases/cases.json                the matching cases behind match_cases.png
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from swarm_runtime.bench import cases as case_mod
from swarm_runtime.bench import plots, tables
from swarm_runtime.bench.plan import (
    CASE_DURATION_S,
    CASE_SCENE,
    FRONT_ENDS,
    HEATMAP_SCENE,
    METHODS,
    SCENES,
    TRAJECTORY_SCENE,
    BenchConfig,
    Job,
    Method,
    Scene,
    build_jobs,
    count_model_tag,
    model_card,
    plan_scenes,
    scene_scenario,
    sha256_file,
)
from swarm_runtime.bench.runner import Task, run_job, run_tasks
from swarm_runtime.errors import SwarmError
from swarm_runtime.scenario import dump_scenario

logger = logging.getLogger(__name__)


class BenchError(SwarmError):
    """The bench cannot start (bad settings, no learned weights); exit status 2."""


@dataclass(frozen=True)
class BenchResult:
    """What one invocation did: runs executed (failed ones included) and skipped as done,
    failures (task name, error), the files written and the wall time."""

    out: Path
    ran: int
    skipped: int
    failures: tuple[tuple[str, str], ...]
    tables: tuple[Path, ...] = field(default_factory=tuple)
    plots: tuple[Path, ...] = field(default_factory=tuple)
    wall_s: float = 0.0  # [s]


# (task that just finished or "" at the start, tasks done, tasks to run, fraction of work done)
OnProgress = Callable[[str, int, int, float], None]


def weights_info() -> tuple[str, str]:
    """(sha256, training command from the model card) of the installed learned weights."""
    from estimator.matching.learned import default_weights_path

    path = default_weights_path()
    if not path.is_file():
        raise BenchError(
            f"no learned-matcher weights at {path}; train and install them first "
            "(swarm train --install)"
        )
    return sha256_file(path), str(model_card(path).get("command", "?"))


def _case_request(config: BenchConfig, sha: str) -> case_mod.CaseRequest:
    scene = next(s for s in SCENES if s.name == CASE_SCENE)
    cut = None if config.quick else CASE_DURATION_S
    sc = scene_scenario(scene, config, ("matcher=learned",), cut)
    identity = {"scenario": dump_scenario(sc), "weights_sha256": sha}
    return case_mod.CaseRequest(sc, config.out / "cases" / case_mod.CASES_FILE, identity)


def _cases_done(req: case_mod.CaseRequest) -> bool:
    if not req.path.is_file():
        return False
    try:
        return case_mod.read_cases(req.path)[0] == req.identity
    except (OSError, ValueError, KeyError):
        return False


def run_bench(config: BenchConfig, on_progress: OnProgress | None = None) -> BenchResult:
    """Run every job of the plan not already done, then write the tables and plots."""
    if config.seeds < 1 or config.jobs < 1:
        raise BenchError(f"--seeds and --jobs must be >= 1, got {config.seeds} and {config.jobs}")
    if not config.scenario_dir.is_dir():
        raise BenchError(f"scenario folder {config.scenario_dir} not found; pass --scenario-dir")
    t0 = time.perf_counter()
    sha, command = weights_info()
    jobs = build_jobs(config, sha)
    case_req = _case_request(config, sha)
    pending = [j for j in jobs if not j.is_done()]
    tasks = [Task(f"{j.scene.name}/{j.method.key}/{j.seed}", run_job, j, j.work) for j in pending]
    if not _cases_done(case_req):
        sc = case_req.scenario  # a PGO run plus three matchers per agent-frame
        tasks.append(
            Task("matching cases", case_mod.write_cases, case_req, sc.n_frames * sc.n_drones * 8.0)
        )
    total, finished, work_done = sum(t.work for t in tasks), 0, 0.0

    def on_done(task: Task, _result: object) -> None:
        nonlocal finished, work_done
        finished, work_done = finished + 1, work_done + task.work
        if on_progress is not None:
            on_progress(task.name, finished, len(tasks), work_done / total)

    if on_progress is not None:
        on_progress("", 0, len(tasks), 0.0 if tasks else 1.0)
    failures = run_tasks(tasks, config.jobs, on_done)
    config.out.mkdir(parents=True, exist_ok=True)
    scenes = plan_scenes(config)
    records = tables.load_records(jobs)
    note = _robot_note(sha, command, config.count_model)
    written = tables.write_tables(
        [
            tables.rpe_table(records, scenes),
            tables.match_table(records, scenes),
            tables.pgo_table(records, scenes),
            tables.robot_count_table(records, scenes, note),
        ],
        config.out,
        _preamble(config, sha),
    )
    written += (tables.write_runs_csv(records, config.out / "runs.csv"),)
    figures = _plots(config, jobs, scenes, case_req)
    result = BenchResult(
        config.out,
        ran=len(pending),
        skipped=len(jobs) - len(pending),
        failures=tuple(failures),
        tables=written,
        plots=figures,
        wall_s=time.perf_counter() - t0,
    )
    _write_manifest(config, result, jobs, sha, command)
    return result


def _preamble(config: BenchConfig, sha: str) -> str:
    kind = (
        "QUICK (--quick: one seed, 4 s flights, los-5 and forest-8 only)"
        if config.quick
        else "FULL"
    )
    return (
        f"# swarm bench {config.suite.value}: {kind}\n\n"
        f"Seeds per scene: {config.seeds} (the scenario's own seed, then +1, +2, ...). "
        f"Learned weights sha256 {sha[:12]}. Offline lockstep runs (same agent code as "
        "`swarm run`).\n"
    )


def _robot_note(sha: str, command: str, count_model: Path | None = None) -> str:
    from swarm_runtime.training.data import DRONE_COUNTS

    counts = ", ".join(str(n) for n in sorted(set(DRONE_COUNTS)))
    note = (
        f"`learned` is the installed model (sha256 {sha[:12]}; its card says it was "
        f"trained by `{command}`), trained on scenes with mixed drone counts ({counts}; "
        "swarm_runtime/training/data.py DRONE_COUNTS)."
    )
    if count_model is None:
        return note + " No model trained on one drone count was given (--count-model)."
    cmd = str(model_card(count_model).get("command", "?"))
    tag = count_model_tag(count_model)
    return note + (
        f" `learned-{tag}` is a model trained on one drone count (sha256 "
        f"{sha256_file(count_model)[:12]}, `{cmd}`), tested on every count: the paper's "
        "train-on-one-count study."
    )


def _runs_of(jobs: list[Job], scene: str, method: Method, seed: int | None = None) -> list[Path]:
    return [
        j.run_dir
        for j in jobs
        if j.scene.name == scene
        and j.method == method
        and (seed is None or j.seed == seed)
        and (j.run_dir / "metrics.json").is_file()
    ]


def _plots(
    config: BenchConfig, jobs: list[Job], scenes: tuple[Scene, ...], case_req: case_mod.CaseRequest
) -> tuple[Path, ...]:
    """Every figure whose runs finished; a missing input skips its figure (logged)."""
    out = config.out / "plots"
    out.mkdir(parents=True, exist_ok=True)
    first: dict[str, int] = {}  # each scene's own seed (the first of its jobs)
    for j in jobs:
        first.setdefault(j.scene.name, j.seed)
    paths = []
    names = {s.name for s in scenes}
    heat = (
        HEATMAP_SCENE if HEATMAP_SCENE in names else max(scenes, key=lambda s: s.drones or 0).name
    )
    heat_runs = {m.label: r[0] for m in METHODS if (r := _runs_of(jobs, heat, m, first[heat]))}
    if heat_runs:
        paths.append(plots.plot_heatmaps(heat_runs, heat, out / "rpe_heatmap.png"))
    traj_methods = (Method("simple@0.99", True), Method("learned", True))
    traj = {
        m.label: r[0]
        for m in traj_methods
        if (r := _runs_of(jobs, TRAJECTORY_SCENE, m, first[TRAJECTORY_SCENE]))
    }
    if len(traj) == len(traj_methods):
        scene = next(s for s in scenes if s.name == TRAJECTORY_SCENE)
        sc = scene_scenario(scene, config, (f"seed={first[TRAJECTORY_SCENE]}",))
        paths.append(plots.plot_trajectories(sc, traj, out / "trajectories.png"))
    box = {
        (s.drones, fe): plots.pair_values(_runs_of(jobs, s.name, Method(fe, True)))
        for s in scenes
        if s.drones
        for fe in FRONT_ENDS
    }
    if box:
        paths.append(plots.plot_robot_count(box, out / "rpe_vs_drones.png"))
    if case_req.path.is_file():
        _, found = case_mod.read_cases(case_req.path)
        paths.append(plots.plot_cases(found, CASE_SCENE, out / "match_cases.png"))
    expected = 4
    if len(paths) < expected:
        logger.warning("%d of %d figures drawn (runs missing)", len(paths), expected)
    return tuple(paths)


def _write_manifest(
    config: BenchConfig, result: BenchResult, jobs: list[Job], sha: str, command: str
) -> None:
    doc: dict[str, Any] = {
        "suite": config.suite.value,
        "quick": config.quick,
        "seeds": config.seeds,
        "jobs": config.jobs,
        "scenes": [s.name for s in plan_scenes(config)],
        "methods": list(dict.fromkeys(j.method.key for j in jobs)),
        "learned_weights_sha256": sha,
        "learned_model_command": command,
        "count_model": None
        if config.count_model is None
        else {"path": str(config.count_model), "sha256": sha256_file(config.count_model)},
        "runs_planned": len(jobs),
        "runs_executed": result.ran,
        "runs_skipped": result.skipped,
        "failures": [{"task": n, "error": e} for n, e in result.failures],
        "wall_s": round(result.wall_s, 1),
    }
    (config.out / "bench.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
