"""The rehearsal frame: synthetic sensors from the take-off plan, and a rehearsal that
leaves the agent's own estimator untouched."""

from __future__ import annotations

import numpy as np

from agents.core import AgentCore
from agents.rehearsal import planned_sensors, rehearse
from swarm_runtime.scenario import load_scenario
from swarm_runtime.scenario.formation import takeoff_poses


def test_planned_sensors_are_the_take_off_plan_seen_from_the_drone() -> None:
    sc = load_scenario("scenarios/forest-8.yaml")
    msg = planned_sensors(sc, 2, frame=3)
    T_W = takeoff_poses(sc)
    others = [j for j in range(sc.n_drones) if j != 2]
    assert msg.frame == 3 and msg.drone == 2 and np.array_equal(msg.pvo, np.zeros(6))
    assert list(msg.range_ids) == others
    planned = np.linalg.norm(T_W[others, :3, 3] - T_W[2, :3, 3], axis=1)
    np.testing.assert_allclose(msg.ranges_m, planned, rtol=1e-12)
    assert 0 < len(msg.bearings) <= sc.sensors.camera.slots
    np.testing.assert_allclose(np.linalg.norm(msg.bearings, axis=1), 1.0, rtol=1e-12)
    # the first bearing is to a nearest drone (two may tie on a circle), in 2's body frame
    nearest = [j for j, d in zip(others, planned, strict=True) if d < planned.min() + 1e-9]
    t = np.stack([(np.linalg.inv(T_W[2]) @ T_W[j])[:3, 3] for j in nearest])
    unit = t / np.linalg.norm(t, axis=1, keepdims=True)
    assert np.min(np.linalg.norm(unit - msg.bearings[0], axis=1)) < 1e-12


def test_rehearsal_runs_the_pgo_and_leaves_the_agents_core_as_it_was() -> None:
    sc = load_scenario("scenarios/forest-8.yaml")
    core, fresh = AgentCore(sc, 4), AgentCore(sc, 4)
    wall = rehearse(sc, 4, core.estimator.matcher)
    assert 0.0 < wall < 5.0
    assert core.frame == -1
    a, b = core.estimator.estimate(), fresh.estimator.estimate()
    np.testing.assert_array_equal(a.t_i_j, b.t_i_j)
    np.testing.assert_array_equal(a.var_t, b.var_t)


def test_a_lone_drone_has_nothing_to_rehearse() -> None:
    sc = load_scenario("scenarios/forest-8.yaml", ["formation.drones=1"])
    assert rehearse(sc, 0) == 0.0
