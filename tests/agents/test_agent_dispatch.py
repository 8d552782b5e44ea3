"""The agent's frame cycle without Zenoh: when a realtime agent skips its PGO, what of a
batch it reads."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from agents.agent import REALTIME_POSES_WAIT, REALTIME_PVO_WAIT, Agent
from agents.neighbours import AMEND_FRAMES
from agents.pacing import STRIDE_MAX, STRIDE_START
from swarm_runtime.net.metering import Meter
from swarm_runtime.net.transport import Inbound
from swarm_runtime.scenario import load_scenario
from swarm_runtime.wire import PosesMsg, PvoMsg, SensorsMsg, decode, encode, keys
from swarm_runtime.wire.keys import Topic


class _Clock:
    """A monotonic clock that advances 1 ms per reading: each step of a frame takes that
    long however loaded the machine running the tests is (the lateness these tests give
    is the ``late_s`` they subtract from the sensors' arrival)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        self.now += 1e-3
        return self.now


@pytest.fixture(autouse=True)
def _steady_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("agents.agent.time.monotonic", _Clock())


class _Bus:
    """What an Agent uses of a Bus, without Zenoh: puts are recorded."""

    def __init__(self) -> None:
        self.meter = Meter()
        self.puts: list[tuple[str, bytes, str]] = []

    def put(self, key: str, payload: bytes, topic: str, metered: bool = True) -> None:
        self.puts.append((key, payload, topic))


def _sensors(frame: int, drone: int = 0) -> Inbound:
    msg = SensorsMsg(
        frame=frame,
        time_s=0.1 * frame,
        drone=drone,
        pvo=np.zeros(6),
        range_ids=np.zeros(0, dtype=np.int64),
        ranges_m=np.zeros(0),
        bearings=np.zeros((0, 3)),
    )
    return Inbound(keys.sensors("r", drone), Topic.SENSORS, encode(msg))


def _pvo(frame: int, drone: int) -> Inbound:
    msg = PvoMsg(frame=frame, drone=drone, pvo=np.full(6, 0.01))
    return Inbound(keys.swarm("r", drone, Topic.PVO), Topic.PVO, encode(msg))


class _BusWithQueue(_Bus):
    def __init__(self, pending: int) -> None:
        super().__init__()
        self.sensors_pending = pending

    def pending(self, topic: str) -> int:
        return self.sensors_pending if topic == Topic.SENSORS else 0


@pytest.mark.parametrize(
    ("mode", "skip_on", "pending", "behind", "skipped"),
    [
        ("realtime", True, 0, False, False),  # on time: the PGO runs
        ("realtime", True, 1, False, True),  # the next frame's sensors wait in the queue
        ("realtime", True, 0, True, True),  # the next frame came and cut this one short
        ("realtime", False, 1, True, False),  # switched off
        ("lockstep", True, 1, True, False),  # lockstep never skips
    ],
)
def test_the_pgo_is_skipped_only_behind_in_realtime(
    mode: str, skip_on: bool, pending: int, behind: bool, skipped: bool
) -> None:
    sets = [f"mode={mode}", f"network.realtime_skip_pgo={str(skip_on).lower()}"]
    sc = load_scenario("scenarios/forest-8.yaml", sets)
    agent = Agent(sc, 0, _BusWithQueue(pending), "r")  # type: ignore[arg-type]
    agent.pacer.stride = 1  # every frame is a PGO turn
    agent._dispatch(_sensors(1))
    agent._finish_phase(force=True)  # pvo -> poses: the front end runs
    agent._finish_phase(force=True, behind=behind)  # poses -> idle: PGO or not
    assert agent.core.phase == "idle" and agent.counters.frames == 1
    assert agent.counters.pgo_skipped == int(skipped)
    tel = [decode(p) for _, p, topic in agent.bus.puts if topic == "telemetry"]  # type: ignore[attr-defined]
    assert len(tel) == 1 and tel[0].pgo_skipped == int(skipped)  # type: ignore[union-attr]


def _one_frame(agent: Agent, late_s: float = 0.0) -> None:
    agent._dispatch(_sensors(agent.core.frame + 1, agent.drone))
    agent._t_arrived -= late_s  # as if the sensors had arrived late_s earlier
    agent._finish_phase(force=True)
    agent._finish_phase(force=True)


def test_a_pgo_predicted_to_end_past_the_period_is_skipped_and_the_prediction_decays() -> None:
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=realtime"])
    agent = Agent(sc, 0, _BusWithQueue(0), "r")  # type: ignore[arg-type]
    agent.pacer.stride = 1  # every frame is a PGO turn
    _one_frame(agent)
    assert agent.counters.pgo_skipped == 0 and agent.pacer.measured
    agent.pacer.wall_s = 10.0 * sc.dt_s  # predicted to take ten periods
    _one_frame(agent)
    assert agent.counters.pgo_skipped == 1
    assert agent.pacer.wall_s == pytest.approx(9.0 * sc.dt_s)  # lowered, to retry later
    assert agent.pacer.stride == 2  # and the agent runs its PGO on fewer frames


def test_a_late_frame_widens_the_stride_and_pgos_in_time_narrow_it() -> None:
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=realtime"])
    agent = Agent(sc, 0, _BusWithQueue(0), "r")  # type: ignore[arg-type]
    assert agent.pacer.stride == STRIDE_START
    _one_frame(agent, late_s=2.0 * sc.dt_s)  # frame 0, a PGO turn: already too late
    assert agent.counters.deadline_misses == 1 and agent.counters.pgo_skipped == 1
    assert agent.pacer.stride == STRIDE_START + 1
    agent.counters.pgo_skipped = 0
    ran = []
    while agent.pacer.stride > 1 and agent.core.frame < 40:
        before = agent.counters.pgo_skipped
        _one_frame(agent)
        ran.append(agent.counters.pgo_skipped == before)
    assert agent.pacer.stride == 1  # narrowed one step per PGO that ended in time
    assert sum(ran) == STRIDE_START  # 5 -> 4 -> 3 -> 2 -> 1
    assert agent.counters.pgo_skipped == len(ran) - STRIDE_START  # the frames between turns


def test_an_agent_always_behind_still_runs_a_pgo_every_stride_max_frames() -> None:
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=realtime"])
    agent = Agent(sc, 0, _BusWithQueue(1), "r")  # type: ignore[arg-type]  # always behind
    ran = []
    for _ in range(3 * STRIDE_MAX):
        before = agent.counters.pgo_skipped
        _one_frame(agent, late_s=2.0 * sc.dt_s)
        ran.append(agent.counters.pgo_skipped == before)
    frames = [k for k, r in enumerate(ran) if r]
    assert frames == [STRIDE_MAX - 1, 2 * STRIDE_MAX - 1, 3 * STRIDE_MAX - 1]


def test_a_coasted_frame_brings_no_share_forward(monkeypatch: pytest.MonkeyPatch) -> None:
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=realtime"])
    agent = Agent(sc, 0, _BusWithQueue(1), "r")  # type: ignore[arg-type]
    asked = []
    real = agent.core.finish.__globals__["usable_shares"]

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        asked.append(agent.core.frame)
        return real(*args, **kwargs)

    monkeypatch.setattr("agents.core.usable_shares", spy)
    agent._dispatch(_sensors(0))  # frame 0, matched
    agent._finish_phase(force=True)
    agent._finish_phase(force=True)
    agent._dispatch(_sensors(1), coast=True)  # frame 1 comes with a newer one: coasted
    assert agent.counters.coasted == 1 and agent.counters.frames == 2
    assert asked == [0]


def test_lockstep_runs_every_pgo_whatever_the_stride() -> None:
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=lockstep"])
    agent = Agent(sc, 1, _BusWithQueue(0), "r")  # type: ignore[arg-type]
    for _ in range(6):
        _one_frame(agent, late_s=2.0 * sc.dt_s)
    assert agent.counters.pgo_skipped == 0 and agent.pacer.stride == STRIDE_START


@pytest.mark.parametrize(("mode", "missed"), [("realtime", 1), ("lockstep", 0)])
def test_a_frame_finished_more_than_a_period_late_is_a_deadline_miss(
    mode: str, missed: int
) -> None:
    sc = load_scenario("scenarios/forest-8.yaml", [f"mode={mode}"])
    agent = Agent(sc, 0, _BusWithQueue(0), "r")  # type: ignore[arg-type]
    _one_frame(agent)
    assert agent.counters.deadline_misses == 0
    _one_frame(agent, late_s=2.0 * sc.dt_s)
    assert agent.counters.deadline_misses == missed


def test_realtime_waits_end_at_fractions_of_the_period_after_the_sensors_arrived() -> None:
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=realtime"])
    agent = Agent(sc, 0, _BusWithQueue(0), "r")  # type: ignore[arg-type]
    agent._dispatch(_sensors(1)._replace(arrived=100.0))
    assert agent._deadline == pytest.approx(100.0 + REALTIME_PVO_WAIT * sc.dt_s)
    agent._finish_phase(force=True)  # the front end, however long it took
    assert agent._deadline == pytest.approx(100.0 + REALTIME_POSES_WAIT * sc.dt_s)


def test_pgo_frames_are_staggered_over_the_swarm() -> None:
    """pgo.period_frames = 4: each drone's PGO every 4th frame, a quarter of the swarm's
    solves on every frame; the other frames are not counted as skipped."""
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=realtime", "pgo.period_frames=4"])
    agents = [Agent(sc, i, _BusWithQueue(0), "r") for i in range(8)]  # type: ignore[arg-type]
    for frame in range(1, 9):
        due = []
        for a in agents:
            a._dispatch(_sensors(frame, a.drone))
            due.append(a.core.pgo_due())
            a._finish_phase(force=True)
            a._finish_phase(force=True)
        assert sum(due) == 2 and [i for i, d in enumerate(due) if d] == [
            i for i in range(8) if (frame + i) % 4 == 0
        ]
    assert all(a.counters.pgo_skipped == 0 for a in agents)


def test_full_states_are_broadcast_every_10th_frame_staggered_by_drone() -> None:
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=lockstep"])
    for drone in (0, 3):
        agent = Agent(sc, drone, _BusWithQueue(0), "r")  # type: ignore[arg-type]
        frames = []
        for _ in range(25):
            _one_frame(agent)
            puts = agent.bus.puts  # type: ignore[attr-defined]
            if any(topic == Topic.STATE for _, _, topic in puts):
                frames.append(agent.core.frame)
            puts.clear()
        assert frames == [drone, drone + 10, drone + 20]


def _poses(frame: int, drone: int) -> Inbound:
    msg = PosesMsg(frame=frame, drone=drone, ids=np.array([0]), t=np.ones((1, 3)), var=np.ones(1))
    return Inbound(keys.swarm("r", drone, Topic.POSES), Topic.POSES, encode(msg))


def test_a_batch_keeps_what_can_still_be_used_and_counts_the_rest_late_unread() -> None:
    """A realtime agent behind takes a batch: of one neighbour's front ends, only the
    newest; increments within the amendments' reach; older ones are counted late without
    being decoded (a payload whose body is garbage, but whose frame is old, too)."""
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=realtime"])
    agent = Agent(sc, 0, _BusWithQueue(0), "r")  # type: ignore[arg-type]
    for _ in range(20):
        _one_frame(agent)
    now = agent.core.frame  # 19
    fields = msgpack.unpackb(_poses(now - 8, 2).payload, raw=False)
    garbage = msgpack.packb([*fields[:3], "not", "a", "message"])
    junk = Inbound(keys.swarm("r", 2, Topic.POSES), Topic.POSES, garbage)
    batch = [
        _poses(now - 2, 1),  # an older front end of drone 1: unread
        _poses(now - 1, 1),  # its newest: used
        _pvo(now - 3, 3),  # an increment the amendments reach: used
        _pvo(now - 3 - AMEND_FRAMES, 3),  # beyond their reach: unread
        junk,  # an old frame, never decoded: counted late, not rejected
    ]
    agent._take(batch)
    # all five are late; the two used ones are counted by the door, the three others unread
    assert agent.counters.late == 5 and agent.counters.rejected == 0
    share = agent.core.neighbours.table[1].share
    assert share is not None and share.frame == now - 1
    assert now - 3 in agent.core.neighbours.table[3].real
    assert now - 3 - AMEND_FRAMES not in agent.core.neighbours.table[3].real


def test_a_malformed_sensors_payload_does_not_make_the_neighbours_messages_old() -> None:
    """A payload on the sensors key whose first field says a far frame, but that does not
    decode, is rejected; the batch's age test uses only sensors that decoded (the fuzz
    test over Zenoh once lost one payload this way: counted late, unread)."""
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=realtime"])
    agent = Agent(sc, 0, _BusWithQueue(0), "r")  # type: ignore[arg-type]
    for _ in range(20):
        _one_frame(agent)
    now = agent.core.frame
    fields = msgpack.unpackb(_sensors(now + 1).payload, raw=False)
    fields[2] = 200  # a frame within the run, far ahead
    bad = Inbound(keys.sensors("r", 0), Topic.SENSORS, msgpack.packb([*fields[:4], "junk"]))
    agent._take([_pvo(now, 3), bad])
    assert agent.counters.rejected == 1 and agent.counters.late == 0  # the PVO: taken
    assert now in agent.core.neighbours.table[3].real


def test_telemetry_carries_the_process_cpu_since_the_previous_telemetry(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """A networked agent's cpu_ms: the process's CPU time between two telemetries (read
    once per frame); its first frame's is not measured (0: the solver's import and the
    rehearsal came before it)."""
    readings = iter([10.0, 10.004, 10.0105, 10.0125])  # [s]
    monkeypatch.setattr("agents.agent.time.process_time", lambda: next(readings))
    sc = load_scenario("scenarios/forest-8.yaml", ["mode=lockstep"])
    agent = Agent(sc, 2, _BusWithQueue(0), "r")  # type: ignore[arg-type]
    for _ in range(4):
        _one_frame(agent)
    puts = agent.bus.puts  # type: ignore[attr-defined]
    tel = [decode(p) for _, p, topic in puts if topic == Topic.TELEMETRY]
    assert [t.cpu_ms for t in tel] == pytest.approx([0.0, 4.0, 6.5, 2.0])  # type: ignore[union-attr]
