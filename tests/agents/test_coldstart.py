"""The agent's cold start: the plan is untouched, the hooks hand back what they get, the
matcher sees the localized neighbours only, and an unknown start localizes a swarm."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from agents.coldstart import AgentColdStart, LocalizedOnly, NoColdStart, cold_start
from agents.core import AgentCore
from agents.settings import initial_state
from estimator.local import MAX_VAR_M2, MAX_VAR_RAD2, FrameInput
from estimator.matching.base import MatchInput
from estimator.matching.simple import SimpleMatcher
from swarm_runtime.report import write_report
from swarm_runtime.run.offline import run_offline
from swarm_runtime.scenario import Scenario, load_scenario, scenario_from_dict
from swarm_runtime.wire import PosesMsg


def _scenario(init: str = "plan", **kw: object) -> Scenario:
    data = {
        "name": "t",
        "duration_s": 2.0,
        "formation": {"drones": 4},
        "estimator": {"init": init},
        **kw,
    }
    return scenario_from_dict(data)


def test_the_plan_has_no_cold_start_and_its_hooks_change_nothing() -> None:
    cs = cold_start(_scenario(), 0)
    assert type(cs) is NoColdStart and cs.initializing() == 0
    m = SimpleMatcher(0.99)
    inp = FrameInput(
        np.eye(4), np.tile(np.eye(4), (4, 1, 1)), np.ones(4, bool), np.ones(4), np.zeros((0, 3))
    )
    msgs: list[PosesMsg] = []
    assert cs.matcher(m) is m and cs.frame_input(0, inp) is inp and cs.shares(msgs) is msgs
    assert cs.bearings().shape == (0, 3)
    r = np.array([1.0, 2.0])
    assert cs.ranges(np.array([1, 2]), r) is r
    assert isinstance(cold_start(_scenario("unknown"), 0), AgentColdStart)


def test_initial_states_of_the_three_modes() -> None:
    plan, v_plan, r_plan = initial_state(_scenario(), 1)
    unknown, v_u, r_u = initial_state(_scenario("unknown"), 1)
    assert (
        np.allclose(unknown, np.eye(4))
        and np.all(v_u == MAX_VAR_M2)
        and np.all(r_u == MAX_VAR_RAD2)
    )
    coarse, v_c, r_c = initial_state(_scenario("coarse"), 1)
    off = np.linalg.norm(coarse[:, :3, 3] - plan[:, :3, 3], axis=1)
    assert off[1] == 0.0 and np.all(off[[0, 2, 3]] > 0.3)  # metres off, seeded
    assert np.all(v_c[[0, 2]] == pytest.approx(4.0)) and r_c[0] == pytest.approx(MAX_VAR_RAD2)
    again, _, _ = initial_state(_scenario("coarse"), 1)
    assert np.array_equal(coarse, again)
    assert np.all(v_plan == pytest.approx(0.01)) and r_plan[0] < 1e-3


def test_the_matcher_sees_only_the_localized_neighbours() -> None:
    localized = np.array([True, True, False, True])
    inner = SimpleMatcher(0.99)
    wrapped = LocalizedOnly(inner, localized)
    prior = np.array([[4.0, 0, 0], [0, 4.0, 0], [0, 0, 4.0]])
    b = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    inp = MatchInput(prior, np.array([1, 2, 3]), np.array([4.0, 4.0, 4.0]), b, np.full(3, 0.1))
    out = wrapped.match(inp)
    assert out.assignment.tolist() == [0, -1, 2]  # drone 2 initializing: unmatched
    localized[2] = True
    assert wrapped.match(inp).assignment.tolist() == inner.match(inp).assignment.tolist()
    localized[[1, 2, 3]] = False
    assert wrapped.match(inp).assignment.tolist() == [-1, -1, -1] and wrapped.name == inner.name


def test_initializing_neighbours_send_their_ranges_and_bearings_but_the_estimator_waits() -> None:
    core = AgentCore(_scenario("unknown", formation={"drones": 3}), 0)
    from swarm_runtime.wire import SensorsMsg

    b = np.array([[1.0, 0.0, 0.0]])
    core.start(SensorsMsg(0, 0.0, 0, np.zeros(6), np.array([1, 2]), np.array([3.0, 4.0]), b))
    poses = core.share()
    assert np.allclose(poses.ranges_m, [3.0, 4.0]) and np.allclose(poses.bearings, b)
    assert core.estimator._front is not None and np.isnan(core.estimator._front.ranges_m).all()
    core.finish()
    assert core.counters.initializing == 2


@pytest.mark.slow
def test_an_unknown_start_localizes_the_demo_swarm_and_the_report_counts_it(tmp_path: Path) -> None:
    sc = load_scenario(Path("scenarios/demo.yaml"), ["duration_s=5", "estimator.init=unknown"])
    run_offline(sc, tmp_path, pgo=True)
    rows = list(csv.DictReader((tmp_path / "frames.csv").open()))
    done = {int(r["agent"]): int(r["frame"]) for r in reversed(rows) if r["initializing"] == "0"}
    assert sorted(done) == list(range(sc.n_drones)) and max(done.values()) <= 30
    assert all(int(r["initializing"]) == 0 for r in rows if int(r["frame"]) >= 30)
    write_report(tmp_path)
    m = json.loads((tmp_path / "metrics.json").read_text())
    frames = [a["initializing_frames"] for a in m["reliability"]["per_agent"].values()]
    assert all(0 < f <= 30 for f in frames)
