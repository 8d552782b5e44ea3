"""Running the plan's jobs in worker processes, resumably.

Workers are started with the ``spawn`` method (a fresh interpreter; never ``fork``, which
hangs a child that inherited an open Zenoh session; see docs/architecture.md). The bench
itself opens no session, but callers of :func:`run_jobs` may have one. Each worker runs
:func:`run_job`: the offline driver, then :func:`swarm_runtime.report.write_report`, so a
bench run directory is an ordinary run directory (``swarm report`` rebuilds it).
"""

from __future__ import annotations

import json
import logging
import multiprocessing
import shutil
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from swarm_runtime.bench.plan import JOB_FILE, Job
from swarm_runtime.process import one_blas_thread
from swarm_runtime.report import write_report
from swarm_runtime.run.offline import run_offline
from swarm_runtime.scenario import dump_scenario

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class JobOutcome:
    """What a finished job reports back: its RPE RMSE [m] and wall time [s]."""

    run_dir: str
    rpe_rmse_m: float | None
    wall_s: float


def run_job(job: Job) -> JobOutcome:
    """Run one job into a fresh ``job.run_dir`` (worker process entry point)."""
    if job.run_dir.exists():
        shutil.rmtree(job.run_dir)  # a half-written run of an interrupted bench, or stale
    job.run_dir.mkdir(parents=True)
    (job.run_dir / JOB_FILE).write_text(json.dumps(job.identity, indent=2) + "\n", "utf-8")
    (job.run_dir / "scenario.yaml").write_text(dump_scenario(job.scenario), encoding="utf-8")
    result = run_offline(job.scenario, job.run_dir, job.method.pgo)
    report = write_report(job.run_dir)
    return JobOutcome(str(job.run_dir), report.metrics.rpe_rmse_m, result.wall_s)


@dataclass(frozen=True)
class Task:
    """A unit of work for the pool: ``fn(arg)``, weighted ``work`` on the progress bar."""

    name: str
    fn: Callable[..., object]
    arg: object
    work: float


def run_tasks(
    tasks: list[Task], workers: int, on_done: Callable[[Task, object | None], None]
) -> list[tuple[str, str]]:
    """Run tasks on ``workers`` spawned processes, biggest first.

    on_done(task, result) is called in this process as each task ends (result None if it
    failed). Returns (task name, error) of every failed task; a failure does not stop the
    others. BLAS is limited to one thread per worker (set before the workers import numpy).
    """
    one_blas_thread()  # the spawned workers inherit it
    failures: list[tuple[str, str]] = []
    if not tasks:
        return failures
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        futures: dict[Future[object], Task] = {}
        try:
            for task in sorted(tasks, key=lambda t: -t.work):
                futures[pool.submit(task.fn, task.arg)] = task
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    result: object | None = fut.result()
                except Exception as exc:  # a worker's error is reported, the rest go on
                    logger.error("%s failed: %s: %s", task.name, type(exc).__name__, exc)
                    failures.append((task.name, f"{type(exc).__name__}: {exc}"))
                    result = None
                on_done(task, result)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return failures
