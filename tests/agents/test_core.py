"""The agent's per-frame logic and the offline driver, without Zenoh."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from agents.core import AgentCore
from agents.neighbours import NeighbourTable
from agents.settings import estimator_config, initial_state, max_nfev
from swarm_runtime.report import write_report
from swarm_runtime.run.offline import run_offline
from swarm_runtime.scenario import load_scenario, scenario_from_dict
from swarm_runtime.wire import PosesMsg, PvoMsg, SensorsMsg


def _scenario(**kw: object) -> object:
    data = {"name": "t", "duration_s": 2.0, "formation": {"drones": 4}, **kw}
    return scenario_from_dict(data)


def test_initial_state_is_the_plan_with_seeded_noise() -> None:
    sc = _scenario()
    T1, v1, _ = initial_state(sc, 1)
    T2, _, _ = initial_state(sc, 1)
    assert np.array_equal(T1, T2)
    assert np.allclose(T1[1], np.eye(4))
    assert v1.shape == (4,) and np.all(v1 > 0)


def test_neighbour_table_holds_the_last_increment_when_lost() -> None:
    nt = NeighbourTable(3, 0)
    pvo = np.array([0, 0, 0.1, 0.2, 0, 0], dtype=np.float32)
    nt.on_pvo(PvoMsg(frame=4, drone=1, pvo=pvo))
    dT, fresh = nt.increments(5)
    assert not fresh[1] and not fresh[2] and fresh[0]
    assert dT[1, 0, 3] == np.float32(0.2)
    assert np.allclose(dT[2], np.eye(4))
    assert nt.stale_count(5, after=3) == 1  # drone 2 never heard, drone 1 one frame old


def test_agent_core_frame_cycle_shapes() -> None:
    sc = _scenario()
    core = AgentCore(sc, 0)
    msg = SensorsMsg(
        frame=0,
        time_s=0.0,
        drone=0,
        pvo=np.zeros(6),
        range_ids=np.array([1, 2]),
        ranges_m=np.array([4.0, 5.0]),
        bearings=np.zeros((0, 3)),
    )
    pvo = core.start(msg)
    assert pvo.frame == 0 and pvo.drone == 0
    poses = core.share()
    assert isinstance(poses, PosesMsg) and list(poses.ids) == [1, 2, 3]
    assert not poses.observed.any()  # no detections: nothing observed
    est = core.finish().estimate
    assert est.T_i_j.shape == (4, 4, 4) and est.assignment[0] == -1


def test_offline_run_is_deterministic(tmp_path: Path) -> None:
    sc = _scenario(world={"forest": {"count": 20}})
    for name in ("a", "b"):
        run_offline(sc, tmp_path / name, pgo=True)
        write_report(tmp_path / name)
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    assert a["rpe_rmse_m"] == b["rpe_rmse_m"] and a["match"] == b["match"]
    assert a["frames"] == 20


def test_matcher_none_is_pure_propagation(tmp_path: Path) -> None:
    sc = _scenario(matcher="none")
    rec = run_offline(sc, tmp_path / "n", pgo=True)
    m = write_report(rec.run_dir).metrics
    assert m.match is None and m.rpe_rmse_m is not None and m.rpe_rmse_m > 0


def test_recorder_rows_match_their_header(tmp_path: Path) -> None:
    """Every CSV the recorder writes has as many fields per row as its header."""
    sc = _scenario()
    run_offline(sc, tmp_path / "r", pgo=True)
    for name in ("estimates.csv", "comm.csv", "frames.csv"):
        lines = (tmp_path / "r" / name).read_text().splitlines()
        width = len(lines[0].split(","))
        assert len(lines) > 1 and all(len(x.split(",")) == width for x in lines[1:]), name


def test_realtime_caps_the_pgo_evaluations_and_other_modes_do_not() -> None:
    def cap(*sets: str) -> int:
        sc = load_scenario("scenarios/forest-8.yaml", list(sets))
        assert estimator_config(sc, 0).pgo.max_nfev == max_nfev(sc)
        return max_nfev(sc)

    assert cap("mode=lockstep") == 20
    assert cap("mode=realtime") == 3
    assert cap("mode=realtime", "pgo.realtime_max_nfev=7") == 7
    assert cap("mode=realtime", "pgo.realtime_max_nfev=7", "pgo.max_nfev=5") == 5
    assert cap("mode=realtime", "pgo.realtime_max_nfev=null") == 20
