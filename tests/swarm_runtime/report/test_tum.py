"""TUM export: our RPE cross-checked by an independent computation on the exported files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from estimator.metrics import grouped_rmse
from swarm_runtime.cli import main
from swarm_runtime.report import estimate_errors, load_run, write_report
from swarm_runtime.report.tum import export_tum
from swarm_runtime.run.offline import run_offline
from swarm_runtime.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[3]
N = 5


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """An offline demo run (2 s), reported, its pairs exported to run_dir/tum."""
    out = tmp_path_factory.mktemp("tum") / "run"
    sc = load_scenario(ROOT / "scenarios/demo.yaml", ["duration_s=2"])
    run_offline(sc, out, pgo=True)
    write_report(out)
    assert main(["export-tum", str(out)]) == 0
    return out


def _read_tum(path: Path) -> dict[float, np.ndarray]:
    """Timestamp [s] -> (3,) position [m] of one TUM file, checking every line's layout."""
    out: dict[float, np.ndarray] = {}
    for line in path.read_text().splitlines():
        if line.startswith("#"):
            continue
        cols = [float(c) for c in line.split()]
        assert len(cols) == 8 and cols[4:] == [0.0, 0.0, 0.0, 1.0], line
        out[cols[0]] = np.array(cols[1:4])
    return out


def _squared_errors(tum: Path, i: int, j: int) -> list[float]:
    """Per-timestamp squared position error of pair (i, j), associated by exact time."""
    est, gt = _read_tum(tum / f"est_{i}_{j}.txt"), _read_tum(tum / f"gt_{i}_{j}.txt")
    assert est.keys() == gt.keys()
    return [float(np.sum((est[t] - gt[t]) ** 2)) for t in sorted(est)]


def test_reference_rpe_on_exported_files_equals_ours(run_dir: Path) -> None:
    """RPE from its definition: RMSE over every (frame, i, j) of ||t_est - t_true||."""
    metrics = write_report(run_dir).document
    tum = run_dir / "tum"
    pairs = [(i, j) for i in range(N) for j in range(N) if i != j]
    assert sorted(p.name for p in tum.iterdir()) == sorted(
        f"{k}_{i}_{j}.txt" for i, j in pairs for k in ("est", "gt")
    )
    sq = {p: _squared_errors(tum, *p) for p in pairs}
    everything = [e for p in pairs for e in sq[p]]
    assert len(everything) == metrics["frames"] * len(pairs)
    assert math.sqrt(np.mean(everything)) == pytest.approx(metrics["rpe_rmse_m"], rel=1e-12)
    for i in range(N):
        mine = [e for (a, _), errs in sq.items() if a == i for e in errs]
        ours = metrics["rpe_rmse_m_per_drone"][str(i)]
        assert math.sqrt(np.mean(mine)) == pytest.approx(ours, rel=1e-12)
    est = load_run(run_dir).estimates
    keys, per_pair = grouped_rmse(estimate_errors(est), est["observer"] * N + est["target"])
    for key, ours in zip(keys.astype(int), per_pair, strict=True):
        i, j = divmod(key, N)
        assert math.sqrt(np.mean(sq[(i, j)])) == pytest.approx(ours, rel=1e-12)


def test_evo_ape_on_exported_files_equals_our_per_pair_rpe(run_dir: Path) -> None:
    """evo's APE of the translation part, without alignment, is our per-pair RPE."""
    pytest.importorskip("evo")
    from evo.core import metrics as evo_metrics
    from evo.core import sync
    from evo.main_ape import ape
    from evo.tools import file_interface

    est = load_run(run_dir).estimates
    keys, per_pair = grouped_rmse(estimate_errors(est), est["observer"] * N + est["target"])
    tum = run_dir / "tum"
    for key, ours in zip(keys.astype(int), per_pair, strict=True):
        i, j = divmod(key, N)
        ref = file_interface.read_tum_trajectory_file(tum / f"gt_{i}_{j}.txt")
        traj = file_interface.read_tum_trajectory_file(tum / f"est_{i}_{j}.txt")
        ref, traj = sync.associate_trajectories(ref, traj, max_diff=1e-6)
        result = ape(ref, traj, evo_metrics.PoseRelation.translation_part, align=False)
        assert result.stats["rmse"] == pytest.approx(ours, rel=1e-9)


def test_export_tum_to_another_folder_and_bad_run_dir(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    res = export_tum(run_dir, tmp_path / "out")
    assert len(res.pairs) == N * (N - 1) and (tmp_path / "out" / "gt_4_3.txt").is_file()
    capsys.readouterr()
    assert main(["export-tum", str(tmp_path / "nothing")]) == 2
    err = capsys.readouterr().err.strip()
    assert "run.json not found" in err and "Traceback" not in err
