"""Tests of ``swarm bench``: the plan, the tables from synthetic metrics, the matching-case
selection, bad arguments, and the quick bench end to end (then resumed)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm_runtime.bench import cases, tables
from swarm_runtime.bench.plan import (
    METHODS,
    QUICK_DURATION_S,
    SCENES,
    BenchConfig,
    build_jobs,
    scene_scenario,
)
from swarm_runtime.cli import main
from swarm_runtime.run.offline import run_offline
from swarm_runtime.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
TABLES = ("rpe", "match", "pgo_ablation", "robot_count", "runs")
PLOTS = ("rpe_heatmap", "trajectories", "rpe_vs_drones", "match_cases")


def _config(out: Path, quick: bool = False, seeds: int = 3) -> BenchConfig:
    return BenchConfig(out, SCENARIOS, seeds=seeds, quick=quick)


# --------------------------------------------------------------------------- plan


def test_full_plan_is_every_method_scene_and_seed(tmp_path: Path) -> None:
    jobs = build_jobs(_config(tmp_path), "w" * 64)
    assert len(jobs) == len(SCENES) * len(METHODS) * 3 == 126
    assert sum(1 for m in METHODS if m.matcher == "none") == 1
    f4 = [j for j in jobs if j.scene.name == "forest-4"]
    sc = f4[0].scenario
    assert (sc.name, sc.n_drones, sc.sensors.camera.slots) == ("forest-4", 4, 8)
    assert sc.world.forest.count == load_scenario(SCENARIOS / "forest-8.yaml").world.forest.count
    los = sorted({j.seed for j in jobs if j.scene.name == "los-5"})
    assert los == [2, 3, 4]  # the file's seed, +1, +2
    assert all(j.scenario.seed == j.seed for j in jobs)
    assert {j.run_dir.relative_to(tmp_path).parts[:2] for j in jobs} == {
        ("runs", s.name) for s in SCENES
    }


def test_quick_plan_keeps_the_speed_and_two_scenes(tmp_path: Path) -> None:
    jobs = build_jobs(_config(tmp_path, quick=True, seeds=1), None)
    assert {j.scene.name for j in jobs} == {"los-5", "forest-8"} and len(jobs) == 14
    full = load_scenario(SCENARIOS / "forest-8.yaml")
    quick = scene_scenario(
        next(s for s in SCENES if s.name == "forest-8"), _config(tmp_path, quick=True)
    )
    assert quick.duration_s == QUICK_DURATION_S
    speed = full.trajectory.length_m / full.duration_s
    assert quick.trajectory.length_m / quick.duration_s == pytest.approx(speed)


def test_a_job_is_done_only_with_its_own_identity(tmp_path: Path) -> None:
    job = next(
        j
        for j in build_jobs(_config(tmp_path, quick=True, seeds=1), "a" * 64)
        if j.method.matcher == "learned"
    )
    job.run_dir.mkdir(parents=True)
    (job.run_dir / "metrics.json").write_text("{}")
    assert not job.is_done()  # no job.json
    (job.run_dir / "job.json").write_text(json.dumps(job.identity))
    assert job.is_done()
    other = next(
        j
        for j in build_jobs(_config(tmp_path, quick=True, seeds=1), "b" * 64)
        if j.run_dir == job.run_dir
    )
    assert not other.is_done()  # retrained weights: the learned run is redone


def test_pvo_is_the_same_with_and_without_pgo(tmp_path: Path) -> None:
    """Why the plan runs `none` once: without observations the PGO is skipped."""
    sc = load_scenario(SCENARIOS / "los-5.yaml", ["matcher=none", "duration_s=1"])
    run_offline(sc, tmp_path / "on", True)
    run_offline(sc, tmp_path / "off", False)
    assert (tmp_path / "on" / "estimates.csv").read_text() == (
        tmp_path / "off" / "estimates.csv"
    ).read_text()


# --------------------------------------------------------------------------- tables


def _record(
    scene: str, method: str, seed: int, rpe: float, f1: float | None = None
) -> tables.RunRecord:
    return tables.RunRecord(scene, 8, method, seed, rpe, f1, f1, f1, 1.0)


def test_tables_from_synthetic_metrics(tmp_path: Path) -> None:
    config = _config(tmp_path, quick=True, seeds=2)
    jobs = build_jobs(config, "a" * 64)
    rpe = {"none": 3.0, "simple@0.9": 2.0, "simple@0.9+pgo": 1.0, "learned+pgo": 0.5}
    for job in jobs:
        if job.method.key not in rpe:
            continue
        job.run_dir.mkdir(parents=True)
        f1 = (
            None if job.method.matcher == "none" else 0.9 + 0.05 * (job.method.matcher == "learned")
        )
        match = None if f1 is None else {"precision": f1, "recall": f1, "f1": f1}
        value = rpe[job.method.key] + 0.1 * (job.seed % 2)
        metrics = {
            "drones": job.scenario.n_drones,
            "rpe_rmse_m": value,
            "match": match,
            "wall_s": 2.0,
        }
        (job.run_dir / "metrics.json").write_text(json.dumps(metrics))
    records = tables.load_records(jobs)
    assert len(records) == 2 * 2 * len(rpe)
    scenes = tuple(s for s in SCENES if s.name in ("los-5", "forest-8"))
    t = tables.rpe_table(records, scenes)
    md = t.markdown()
    row = next(r for r in t.rows if r[0] == "PVO")
    assert row[1] == "3.050 ± 0.071"  # seeds 2 and 3: 3.1 and 3.0; sample std
    assert next(r for r in t.rows if r[0] == "simple@0.99")[1:] == ("n/a", "n/a")
    assert "| method | los-5 | forest-8 |" in md
    m = tables.match_table(records, scenes)
    assert ("los-5", "learned", "0.950 ± 0.000", "0.950 ± 0.000", "**0.950 ± 0.000**") in m.rows
    p = tables.pgo_table(records, scenes)
    red = next(r for r in p.rows if r[:2] == ("simple@0.9", "los-5"))
    assert red[4] == f"{100 * (1 - 1.05 / 2.05):.1f}%"
    assert next(r for r in p.rows if r[:2] == ("learned", "los-5"))[4] == "n/a"
    rc = tables.robot_count_table(records, scenes, "a note")
    assert [r[0] for r in rc.rows] == ["8"] and rc.note == "a note"
    written = tables.write_tables([t, m, p, rc], tmp_path, "# preamble\n")
    assert (tmp_path / "tables.md").read_text().startswith("# preamble")
    header = (tmp_path / "pgo_ablation.csv").read_text().splitlines()[0].split(",")
    assert len(header) == len(set(header)) and header[-1] == "reduction"
    assert len(written) == 5


def test_stat_and_reduction_edge_cases() -> None:
    assert tables.stat([]).text() == "n/a"
    assert tables.stat([None, float("nan"), 2.0]).text() == "2.000"
    assert np.isnan(tables.reduction(tables.stat([]), tables.stat([1.0])))
    assert tables.reduction(tables.stat([2.0]), tables.stat([0.5])) == pytest.approx(0.75)


# --------------------------------------------------------------------------- cases


def _case(labels: list[int], assign: dict[str, list[int]], frame: int) -> cases.MatchCase:
    p, d = 3, len(labels)
    return cases.MatchCase(
        "", frame, 0, np.arange(1, p + 1), np.eye(3) * 5.0, np.ones(p), np.eye(3)[:d],
        np.array(labels), np.eye(3) * 5.0,
        {k: np.array(v) for k, v in assign.items()}, {k: np.ones(p) for k in assign},
    )  # fmt: skip


def test_match_errors_and_case_selection(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # prior 0 right, prior 1 matched to prior 0's detection, prior 2 visible but unmatched
    assert cases.errors(np.array([0, 0, -1]), np.array([0, 2])) == (1, 1)
    assert cases.errors(np.array([-1, -1]), np.zeros(0, dtype=np.int64)) == (0, 0)
    right = [0, 1, -1]
    a = _case([0, 1], {"simple@0.9": right, "simple@0.99": [0, -1, -1], "learned": right}, 1)
    b = _case([0, -1], {"simple@0.9": [0, 1, 1], "simple@0.99": right, "learned": [0, -1, -1]}, 2)
    c = _case([0, 1], {"simple@0.9": right, "simple@0.99": right, "learned": [1, -1, -1]}, 3)
    chosen = cases.select_cases([a, b, c])
    assert [x.frame for x in chosen] == [1, 2, 3]
    assert chosen[0].title.startswith("A") and chosen[2].title.startswith("C")
    monkeypatch.setattr(cases, "find_cases", lambda _sc: chosen)
    req = cases.CaseRequest(load_scenario(SCENARIOS / "los-5.yaml"), tmp_path / "c.json", {"k": 1})
    identity, back = cases.read_cases(cases.write_cases(req))
    assert identity == {"k": 1} and [x.title for x in back] == [x.title for x in chosen]
    assert np.array_equal(back[0].assignment["learned"], a.assignment["learned"])
    assert np.array_equal(back[1].bearings, b.bearings) and back[1].labels.dtype == np.int64


# --------------------------------------------------------------------------- CLI


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["bench", "tables"], "unknown suite 'tables'"),
        (["bench", "paper", "--seeds", "0"], "--seeds must be >= 1"),
        (["bench", "paper", "--jobs", "two"], "--jobs must be a whole number"),
        (["bench", "paper", "--scenario-dir", "/nonexistent"], "scenario folder"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(
    argv: list[str], needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main([*argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_out_that_is_a_file_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "f").write_text("")
    assert main(["bench", "paper", "--out", str(tmp_path / "f")]) == 2
    assert "not a folder" in capsys.readouterr().err


def test_missing_weights_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import estimator.matching.learned as learned

    monkeypatch.setattr(learned, "default_weights_path", lambda: tmp_path / "none.npz")
    assert main(["bench", "paper", "--quick", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "swarm train --install" in err[0]


# --------------------------------------------------------------------------- end to end


def _bench(out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarm_runtime.cli", "bench", "paper", "--quick", "--out", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=280,
        check=False,
    )


@pytest.fixture(scope="module")
def quick_bench(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bench") / "paper"
    res = _bench(out)
    assert res.returncode == 0, res.stderr + res.stdout
    assert "14 runs executed, 0 already done, 0 failed" in res.stdout
    return out


@pytest.mark.slow
def test_quick_bench_writes_every_table_and_plot(quick_bench: Path) -> None:
    for name in TABLES:
        lines = (quick_bench / f"{name}.csv").read_text().splitlines()
        assert len(lines) >= 2, name
    md = (quick_bench / "tables.md").read_text()
    assert "QUICK" in md and md.count("### ") == 4 and "n/a" not in md
    for name in PLOTS:
        data = (quick_bench / "plots" / f"{name}.png").read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 10_000, name
    runs = sorted(quick_bench.glob("runs/*/*/*/metrics.json"))
    assert len(runs) == 14
    m = json.loads(runs[0].read_text())
    assert m["frames"] == 40 and m["finished"] is True
    manifest = json.loads((quick_bench / "bench.json").read_text())
    assert manifest["runs_executed"] == 14 and manifest["failures"] == []
    assert json.loads((quick_bench / "cases" / "cases.json").read_text())["cases"]


@pytest.mark.slow
def test_second_invocation_runs_nothing_new(quick_bench: Path) -> None:
    before = {p: p.stat().st_mtime_ns for p in quick_bench.glob("runs/*/*/*/metrics.json")}
    cases_before = (quick_bench / "cases" / "cases.json").stat().st_mtime_ns
    res = _bench(quick_bench)
    assert res.returncode == 0, res.stderr
    assert "0 runs executed, 14 already done, 0 failed" in res.stdout
    assert {p: p.stat().st_mtime_ns for p in before} == before
    assert (quick_bench / "cases" / "cases.json").stat().st_mtime_ns == cases_before


def test_count_model_adds_runs_on_the_robot_count_scenes_only(tmp_path: Path) -> None:
    model_dir = tmp_path / "train-d8"
    model_dir.mkdir()
    weights = model_dir / "learned-v1.npz"
    weights.write_bytes(b"not really weights")  # only hashed here
    card = {"command": "swarm train --drones 8", "config": {"drones": [8]}}
    (model_dir / "model_card.json").write_text(json.dumps(card))
    config = BenchConfig(tmp_path / "out", SCENARIOS, seeds=2, count_model=weights)
    jobs = build_jobs(config, "w" * 64)
    extra = [j for j in jobs if j.method.model]
    assert len(jobs) == 6 * 7 * 2 + len(extra)
    assert {j.scene.name for j in extra} == {"forest-4", "forest-8", "forest-12", "forest-16"}
    assert {j.method.key for j in extra} == {"learned-d8+pgo"} and len(extra) == 4 * 2
    assert all(j.scenario.estimator.learned_weights == str(weights.resolve()) for j in extra)
    assert all(j.identity["weights_sha256"] != "w" * 64 for j in extra)
    assert extra[0].method.label == "learned (d8) + PGO"
    records = [
        tables.RunRecord(
            j.scene.name, j.scenario.n_drones, j.method.key, j.seed, 0.1, 0.9, 0.9, 0.9, 1.0
        )
        for j in jobs
        if j.method.pgo
    ]
    rc = tables.robot_count_table(records, SCENES, "note")
    assert "RPE learned-d8" in rc.header and "F1 learned-d8" in rc.header
    assert [r[0] for r in rc.rows] == ["4", "8", "12", "16"]


def test_missing_count_model_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["bench", "paper", "--out", str(tmp_path / "o"), "--count-model", "nope.npz"])
    assert rc == 2 and "--count-model" in capsys.readouterr().err


def test_unreadable_count_model_exits_2_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "learned-v1.npz"
    bad.write_bytes(b"not an npz")
    out = tmp_path / "o"
    rc = main(["bench", "paper", "--out", str(out), "--count-model", str(bad)])
    err = capsys.readouterr().err
    assert rc == 2 and "--count-model" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()  # nothing ran, nothing written
