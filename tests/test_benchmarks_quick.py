"""The benchmarks stay runnable: their --quick forms run in CI (no timing is asserted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(args: list[str]) -> str:
    """Run a benchmark script with this interpreter; its stdout (it must exit 0)."""
    res = subprocess.run(
        [sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=300, check=False
    )
    assert res.returncode == 0, res.stderr
    return res.stdout


@pytest.mark.slow
def test_frame_benchmark_quick_runs_and_prints_every_stage() -> None:
    out = _run(["benchmarks/frame.py", "--quick", "--baseline"])
    lines = [x.split() for x in out.splitlines()[1:]]
    assert {(int(x[0]), x[1], x[2]) for x in lines} == {
        (n, b, s)
        for n in (4, 8)
        for b in ("default", "baseline")
        for s in ("predict", "pgo", "codec", "total")
    }
    assert all(float(x[3]) > 0 for x in lines)


def _bench(args: list[str]) -> list[list[str]]:
    """Run a benchmark; its table rows (lines whose first field is a drone count)."""
    out = _run(args)
    return [x.split() for x in out.splitlines() if x.split() and x.split()[0].isdigit()]


@pytest.mark.slow
def test_comm_benchmark_quick_sizes_every_encoding_and_matches_its_formula(
    tmp_path: Path,
) -> None:
    plot = tmp_path / "comm.png"
    rows = _bench(["benchmarks/comm.py", "--quick", "--plot", str(plot)])
    load = {(int(r[0]), r[1]): [float(x) for x in r[2:]] for r in rows if len(r) == 10}
    assert set(load) == {(n, e) for n in (4, 8) for e in ("compact", "float32", "float64")}
    for (n, _), (pvo, poses, state, pub, formula, router, peer, _obs) in load.items():
        assert pub == pytest.approx(pvo + poses + state, abs=2)
        assert formula == pytest.approx(pub, rel=0.03)
        assert router == pytest.approx((n - 1) * pub, rel=0.01) and peer == router
    for n in (4, 8):
        assert load[(n, "compact")][3] < load[(n, "float32")][3] < load[(n, "float64")][3]
    rpe = [r for r in rows if len(r) == 5]
    assert [int(r[0]) for r in rpe] == [4, 8]
    assert all(abs(float(r[4]) - 1.0) <= 0.05 for r in rpe)  # compact within 5% of float64
    assert plot.stat().st_size > 1000


@pytest.mark.slow
@pytest.mark.multiprocess
def test_swarm_benchmark_quick_observes_a_realtime_swarm() -> None:
    out = _run(["benchmarks/swarm.py", "--quick"])
    assert out.startswith("realtime, 10 Hz")
    rows = [x.split() for x in out.splitlines() if x.split() and x.split()[0].isdigit()]
    assert len(rows) == 1 and int(rows[0][0]) == 4
    cols = (1, 2, 4, 5, 6, 9, 10, 12)
    world_fps, agent_fps, miss, late, pgo, init_s, cpu_s, rss = (float(rows[0][i]) for i in cols)
    assert world_fps > 0 and agent_fps > 0 and init_s > 0 and cpu_s > 0 and rss > 10
    assert 0 <= miss <= 100 and 0 <= late <= 100  # the agents' count and the outside view
    assert 0 <= pgo <= 100  # share of the PGO frames that ran it
    assert float(rows[0][-1]) == pytest.approx(world_fps / 10.0, abs=0.01)  # x_rt


@pytest.mark.slow
def test_matcher_benchmark_quick_times_and_calibrates() -> None:
    out = _run(["benchmarks/matcher.py", "--quick"])
    rows = {x.split()[0]: x.split()[1:] for x in out.splitlines() if x.split()}
    for name in ("learned-numpy", "learned-torch", "simple@0.99"):
        assert float(rows[name][0]) > 0
    cal = rows["los-5"]
    assert int(cal[0]) > 50 and 0 < int(cal[1]) <= int(cal[0])
    assert float(cal[2]) > 0 and -1.0 <= float(cal[5]) <= 1.0


@pytest.mark.slow
def test_pgo_benchmark_quick_sizes_graphs_and_plots(tmp_path: Path) -> None:
    plot = tmp_path / "pgo.png"
    out = _run(["benchmarks/pgo.py", "--quick", "--plot", str(plot)])
    rows = [x.split() for x in out.splitlines() if x.split() and x.split()[0].isdigit()]
    assert [int(r[0]) for r in rows] == [4, 8]
    for r in rows:
        unknowns, factors, residuals = int(r[1]), int(r[2]), int(r[3])
        assert unknowns == 6 * (int(r[0]) - 1) + 6  # the neighbours and the ego variable
        assert residuals >= unknowns and factors > 0
        assert float(r[5]) > 0 and float(r[7]) > 0
    assert int(rows[1][3]) > int(rows[0][3])  # more drones, more factors
    assert "log-log slope" in out and plot.stat().st_size > 1000


@pytest.mark.slow
@pytest.mark.multiprocess
def test_startup_benchmark_quick_starts_agents() -> None:
    out = _run(["benchmarks/startup.py", "--quick"])
    line = next(x.split() for x in out.splitlines() if x.split() and x.split()[0] == "learned")
    starts, ready, p90, rss_ready, rss = int(line[1]), *map(float, line[2:6])
    assert starts == 2 and 0 < ready <= p90 and 10 < rss_ready <= rss


@pytest.mark.slow
@pytest.mark.multiprocess
def test_view_benchmark_quick_alternates_runs_and_prints_the_overhead() -> None:
    out = _run(["benchmarks/view.py", "--quick"])
    rows = [r for r in (x.split() for x in out.splitlines()) if r and r[0].isdigit()]
    rows = [r for r in rows if len(r) > 1 and r[1] in ("no", "yes")]  # not the header line
    assert [r[1] for r in rows] == ["no", "yes"]
    assert all(float(r[2]) > 0 for r in rows) and float(rows[1][4]) > 0  # agents, viewer CPU
    assert "overhead" in out.splitlines()[-1]
