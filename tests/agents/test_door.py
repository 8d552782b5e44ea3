"""The door and the radio range: a neighbour's message is taken only from a drone the
latest sensors say is heard (``SensorsMsg.heard_ids``), the others are counted
``out_of_range``; no heard set (no radio range, older recordings) is everyone heard."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from agents.core import AgentCore
from agents.door import Event
from swarm_runtime.report import write_report
from swarm_runtime.run.offline import run_offline
from swarm_runtime.scenario import Scenario, scenario_from_dict
from swarm_runtime.wire import PosesMsg, PvoMsg, SensorsMsg, StateMsg, decode, encode, keys
from swarm_runtime.wire.keys import Topic

RUN = "t"


def _core(n: int = 4) -> AgentCore:
    return AgentCore(
        scenario_from_dict({"name": RUN, "duration_s": 2.0, "formation": {"drones": n}}), 0
    )


def _sensors(frame: int, heard: list[int] | None) -> SensorsMsg:
    extra = {} if heard is None else {"heard_ids": np.array(heard, dtype=np.int64)}
    return SensorsMsg(
        frame=frame, time_s=0.1 * frame, drone=0, pvo=np.zeros(6), range_ids=np.array([1, 2, 3]),
        ranges_m=np.array([4.0, 5.0, 6.0]), bearings=np.zeros((0, 3)), **extra,
    )  # fmt: skip


def _start(core: AgentCore, msg: SensorsMsg) -> None:
    assert core.receive(keys.sensors(RUN, 0), msg, 100) is Event.SENSORS
    core.start(msg)


def _pvo(frame: int, src: int) -> tuple[str, PvoMsg]:
    pvo = np.array([0.0, 0.0, 0.01, 0.2, 0.0, 0.0])
    return keys.swarm(RUN, src, Topic.PVO), PvoMsg(frame=frame, drone=src, pvo=pvo)


def _poses(frame: int, src: int) -> tuple[str, PosesMsg]:
    ids = np.array([j for j in range(4) if j != src])
    msg = PosesMsg(frame=frame, drone=src, ids=ids, t=np.ones((3, 3)), var=np.ones(3))
    return keys.swarm(RUN, src, Topic.POSES), msg


def _state(frame: int, src: int) -> tuple[str, StateMsg]:
    ids = np.array([j for j in range(4) if j != src])
    msg = StateMsg(frame, src, ids, np.zeros((3, 3)), np.ones((3, 3)), np.ones(3))
    return keys.swarm(RUN, src, Topic.STATE), msg


def _fresh(core: AgentCore, frame: int) -> list[int]:
    return [int(j) for j in np.flatnonzero(core.neighbours.increments(frame)[1]) if j != 0]


def test_messages_from_drones_out_of_radio_range_are_dropped_and_counted() -> None:
    core = _core()
    _start(core, _sensors(0, [0, 1, 3]))  # drone 2 out of range
    for src in (1, 2, 3):
        for make in (_pvo, _poses, _state):
            core.receive(*make(0, src), 40)
    assert core.counters.out_of_range == 3  # drone 2's pvo, poses and state
    assert _fresh(core, 0) == [1, 3]
    assert sorted(core.states) == [1, 3]
    assert core.arrived() == {1, 2, 3}  # dropped, but nobody waits for it
    assert core.counters.dropped == core.counters.late == core.counters.rejected == 0


def test_the_latest_sensors_decide_and_early_messages_wait_for_their_frame() -> None:
    core = _core()
    _start(core, _sensors(0, [0, 1, 3]))
    core.receive(*_pvo(1, 2), 40)  # a frame not started: kept, not judged yet
    assert core.counters.out_of_range == 0
    core.share()
    core.finish()
    _start(core, _sensors(1, [0, 1, 2, 3]))  # drone 2 back in range
    assert core.counters.out_of_range == 0 and 2 in _fresh(core, 1)
    core.receive(*_pvo(1, 3), 40)
    core.receive(*_pvo(0, 2), 40)  # late, and heard now: taken (an amendment)
    assert core.counters.out_of_range == 0 and core.counters.late == 1
    core.share()
    core.finish()
    _start(core, _sensors(2, [0]))  # nobody in range
    for src in (1, 2, 3):
        core.receive(*_pvo(2, src), 40)
    assert core.counters.out_of_range == 3 and _fresh(core, 2) == []


def test_no_heard_set_is_everyone_heard_also_from_an_older_payload() -> None:
    for sensors in (_sensors(0, None), decode(encode(_sensors(0, None)))):
        assert isinstance(sensors, SensorsMsg) and sensors.heard_ids.size == 0
        core = _core()
        _start(core, sensors)
        for src in (1, 2, 3):
            core.receive(*_pvo(0, src), 40)
        assert core.counters.out_of_range == 0 and _fresh(core, 0) == [1, 2, 3]
        assert core.hears(2)


def test_heard_ids_beyond_the_swarm_are_ignored() -> None:
    core = _core()
    _start(core, _sensors(0, [0, 1, 100]))
    assert core.hears(1) and not core.hears(2) and not core.hears(3)


def _square(**network: object) -> Scenario:
    """Four drones on a 10 m square (diagonals 14.1 m), 2 s."""
    return scenario_from_dict(
        {
            "name": "radio",
            "duration_s": 2.0,
            "formation": {"drones": 4, "layout": "lattice", "spacing_m": 10.0},
            "network": network,
        }
    )


def test_an_offline_run_drops_what_its_radio_does_not_carry(tmp_path: Path) -> None:
    far = run_offline(_square(radio_range_m=12.0), tmp_path / "far", pgo=True)
    near = run_offline(_square(), tmp_path / "near", pgo=True)
    got = {}
    for name, rec in (("far", far), ("near", near)):
        metrics = write_report(rec.run_dir).metrics
        assert metrics.rpe_rmse_m is not None and np.isfinite(metrics.rpe_rmse_m)
        frames = np.genfromtxt(rec.run_dir / "frames.csv", delimiter=",", names=True)
        last = frames[frames["frame"] == frames["frame"].max()]
        got[name] = last["out_of_range"]
    assert (got["near"] == 0).all()
    # each agent's diagonal neighbour: its pvo and poses of 20 frames, and its states
    assert (got["far"] >= 2 * 19).all() and len(got["far"]) == 4
